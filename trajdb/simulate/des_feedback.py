"""Algorithm 3 with wind feedback: discrete events on a trajectory lookup whose wind follows the grains.

The fast path of saltation with two-way coupling.  As in
Algorithm 3 the state is the set of airborne grains, each known only by its
next impact (time, impact state, hop length) from the trajectory model; no
trajectory is integrated.  What the wind feedback adds:

* the grain-borne stress at the bed, tau_p(0): every impact delivers m vx of
  the impactor, every launch (rebound, ejection, lifting) takes m vx, per bed
  area A = lx ly and time -- the same count Algorithm 1 makes at its lowest
  level (:mod:`trajdb.simulate.saltation.feedback`);
* its exponential average over ``feedback.relax_time`` sets the surface
  friction velocity u*_s = sqrt(max(rho u*^2 - tau_p(0), 0) / rho) (both rules
  are :mod:`trajdb.simulate.feedback`'s, shared with Algorithm 1), and the
  trajectory model flies every new grain in the wind of that state
  (:meth:`trajdb.family.FamilyLookup.set_wind_state`);
* fluid entrainment (Eq. 3.7, f_wind(N) = f0 exp(-N / N_inf)) only while u*_s
  is at or above the fluid threshold of ``entrainment.onset``;
* the flux Q = sum of m x_hop over the hops landing in the window, per A and time.

Batching: events are handled in slabs of ``feedback.slab_dt`` (5 ms): the
impacts of a slab go through the impact model in one vectorised call, their
new grains through the trajectory model in one call (grains that land again
within the slab are handled in further passes), and the wind state moves
between slabs.  N(t) is exact at the slab ends; the state lags the stress by
at most one slab, far below the relaxation time.

Compiled: for the Kok & Renno splash on a bed of one diameter and a wind family's lookup, deterministic
(:class:`~trajdb.family.FamilyLookup`) or stochastic (:class:`~trajdb.stochastic_family.StochasticFamilyLookup`,
its draws by :mod:`trajdb.stochastic_kernels` from the run's Generator), the whole slab loop runs in numba
(``engine="compiled"``, the default where it applies; :mod:`trajdb.simulate.des_feedback_kernels`), with the
same batches and draws as this module's Python loop (``engine="reference"``): the same run to the bit.
Measured: ``benchmarks/results.md`` (against Algorithm 1 with feedback, with and without turbulence).
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import xarray as xr

from trajdb.checks import check_rng
from trajdb.physics import DEFAULT_PHYSICS, particle_mass
from trajdb.setup import DESConfig, check_coverage
from trajdb.setup.common import bind_run_rng
from trajdb.signals import deferred_signals
from trajdb.simulate import des_feedback_kernels as FK
from trajdb.simulate.feedback import GrainStress, air_ustar, relax_weight, steady_by_halves

__all__ = ["simulate_des_feedback", "FeedbackEventLoop", "combine_des_feedback", "SUMMARY_UNITS", "ENGINES"]

logger = logging.getLogger(__name__)

#: ``engine`` of :class:`FeedbackEventLoop`: "auto" (compiled where it applies), "compiled", "reference"
ENGINES = ("auto", "compiled", "reference")
#: the outputs of the trajectory model a launch uses, in the order of the compiled engine's ``which``
_FLIGHT_FIELDS = ("e0", "theta0", "phi0", "t_impact", "x_impact")
_AIR_ROOM = 4096  # first room for grains in flight (it grows as needed)

#: Summary numbers of a run (global attributes) that runs over seeds average: units, long name.
SUMMARY_UNITS = {"Q": ("kg m-1 s-1", "total horizontal mass flux Q over the sampling window"),
                 "mean_N": ("1", "time-averaged number of airborne grains after the transient"),
                 "tau_p_surface": ("Pa", "grain-borne shear stress at the bed over the sampling window"),
                 "ustar_surface": ("m s-1", "surface friction velocity u*_s over the sampling window"),
                 "steady_state": ("1", "1 if the run reached a steady state")}


def _horizontal_speed(e, theta, phi, m):
    """Velocity along the wind [m s-1] (:func:`trajdb.simulate.des_feedback_kernels.horizontal_speeds`)."""
    c = np.ascontiguousarray
    return FK.horizontal_speeds(c(e, float), c(theta, float), c(phi, float), c(m, float))


class _Airborne:
    """Grains in flight: the time of their next impact and what the impact model needs of it."""

    def __init__(self):
        e = np.empty(0)
        self.t, self.e0, self.th0, self.ph0, self.d, self.mx, self.pimp = e, e, e, e, e, e, e

    def __len__(self):
        return int(self.t.size)

    def add(self, t, e0, th0, ph0, d, mx, pimp):
        cat = np.concatenate
        self.t, self.e0, self.th0, self.ph0 = cat([self.t, t]), cat([self.e0, e0]), cat([self.th0, th0]), \
            cat([self.ph0, ph0])
        self.d, self.mx, self.pimp = cat([self.d, d]), cat([self.mx, mx]), cat([self.pimp, pimp])

    def pop_before(self, t_end):
        sel = self.t < t_end
        out = tuple(a[sel] for a in (self.t, self.e0, self.th0, self.ph0, self.d, self.mx, self.pimp))
        keep = ~sel
        self.t, self.e0, self.th0, self.ph0, self.d, self.mx, self.pimp = (
            a[keep] for a in (self.t, self.e0, self.th0, self.ph0, self.d, self.mx, self.pimp))
        return out


class FeedbackEventLoop:
    """The state of one discrete-event run with wind feedback; :meth:`run` it, then take its :meth:`dataset`.

    Parameters
    ----------
    setup : DESConfig
        With ``flow.feedback = "kok2009"`` and its ``[feedback]`` section.
    trajectory_model : TrajectoryModel with ``set_wind_state``
        E.g. :class:`trajdb.family.FamilyLookup` of the setup's (d, u*, z0).
    rng : numpy.random.Generator
        The only source of randomness.
    engine : {"auto", "compiled", "reference"}
        "compiled": the numba slab loop (module docstring), for the Kok & Renno splash on a bed of one
        diameter (lifted grains of that diameter) and a model with ``kernel_grid`` (a family's lookup);
        "reference": this class's Python loop; "auto": compiled where it applies.  The same run to the bit.
    record_launches : bool
        Keep the (e1, theta1, phi1, d) of every grain flown from a launch in the sampling window, in launch
        order (:meth:`launches`); both engines keep the same.
    """

    def __init__(self, setup: DESConfig, trajectory_model, rng: np.random.Generator, engine: str = "auto",
                 record_launches: bool = False):
        check_rng(rng)
        if engine not in ENGINES:
            raise ValueError(f"engine = {engine!r} is not known; allowed: {list(ENGINES)}")
        if setup.flow.feedback == "none":
            raise ValueError("simulate_des_feedback needs flow.feedback = 'kok2009'")
        if not callable(getattr(trajectory_model, "set_wind_state", None)):
            raise TypeError(f"the trajectory model must follow a wind state (set_wind_state), e.g. a "
                            f"trajdb.family.FamilyLookup; got {type(trajectory_model).__name__}")
        check_coverage(setup, trajectory_model)
        self.t_wall = time.perf_counter()
        self.setup, self.model, self.rng = setup, bind_run_rng(trajectory_model, rng), rng
        fb, flow = setup.feedback, setup.flow
        self.phys = getattr(setup, "physics", None) or DEFAULT_PHYSICS  # the family's too (check_coverage)
        self.rho = self.phys.rho_air
        self.tau = self.rho * flow.ustar ** 2  # the whole shear stress [Pa]
        self.dt = fb.slab_dt
        self.n_slabs = int(math.ceil(setup.des.t_final / self.dt - 1e-9))
        self.stress = GrainStress(1, fb.lx * fb.ly, fb.relax_time)  # at the bed only
        self.ent = setup.entrainment_model()
        onset = self.ent.onset
        if onset is not None:
            lo, hi = setup.impact.diameters.bounds()
            self.u_ft = onset.threshold(onset.d if onset.d is not None else 0.5 * (lo + hi))
        else:
            self.u_ft = 0.0
        r = trajectory_model.ranges()
        self.e1_floor = r.get("e1", (0.0, math.inf))[0]
        self.theta_floor = r.get("theta1", (0.0, 90.0))[0]
        self.air = _Airborne()
        self.u_s = flow.ustar  # no grains yet: the air carries all the stress
        self.t_fluid = 0.0  # time of the next fluid entrainment
        self.settled = self.no_impact = 0  # not flown: below the model's energy range; given no impact by it
        self.win_q = 0.0  # m x_hop of the hops landing in the window [kg m]
        self.n_impacts = self.n_fluid = 0
        self.times = np.arange(1, self.n_slabs + 1) * self.dt
        self.rec_N = np.full(self.n_slabs, np.nan)
        self.rec_us = np.full(self.n_slabs, np.nan)
        self.rec_tau = np.full(self.n_slabs, np.nan)
        self.stop_reason, self.t_end = "t_final", setup.des.t_final
        self.record, self._rec, self._slab = bool(record_launches), [], 0
        self.kernel = self._kernel_setup() if engine != "reference" else None
        if engine == "compiled" and self.kernel is None:
            raise ValueError("engine = 'compiled' needs the kok_renno_2009 splash on a bed of one diameter (lifted "
                             "grains of that diameter) and a trajectory model with kernel_grid (a family's lookup)")
        self.engine = "compiled" if self.kernel is not None else "reference"

    def _kernel_setup(self):
        """The compiled engine's arrays and constants (see :mod:`trajdb.simulate.des_feedback_kernels`), or
        None where it does not apply."""
        from trajdb.beds import DiracDiameter

        pack_of = getattr(self.setup.impact, "dirac_pack", None)
        grid_of = getattr(self.model, "kernel_grid", None)
        pack = pack_of() if callable(pack_of) else None
        beds = (getattr(self.setup.impact, "diameters", None), self.ent.diameters)
        flow, fb, p = self.setup.flow, self.setup.feedback, self.setup.des
        grid = grid_of(flow.ustar) if callable(grid_of) else None
        if pack is None or grid is None or not all(type(b) is DiracDiameter for b in beds) \
                or beds[0].d != beds[1].d:
            return None
        from trajdb.lookup_args import _field_rows
        from trajdb.stochastic_kernels import OUTPUTS

        mirror, ip, fp, axis, bins, table, act, fixed_min, s_lo, s_hi = grid
        sto = getattr(self.model, "stochastic_kernel_tables", None)  # a stochastic family: the grid is its center
        rows, names = _field_rows(None if sto else _FLIGHT_FIELDS)
        which = np.array([names.index(k) for k in (OUTPUTS if sto else _FLIGHT_FIELDS)], np.int64)
        d = float(beds[0].d)
        ej = self.ent.ejection
        pf = np.zeros(FK.N_P)
        pf[[FK.P_F0, FK.P_NINF, FK.P_E1LO, FK.P_E1HI, FK.P_THLO, FK.P_THHI, FK.P_PHLO, FK.P_PHHI]] = (
            self.ent.f0, self.ent.n_inf, *ej.e1, *ej.theta, *ej.phi)
        pf[FK.P_D], pf[FK.P_G] = d, self.phys.g
        pf[FK.P_M] = pf[FK.P_M0] = float(particle_mass(np.array([d]), self.phys)[0])
        pf[FK.P_E1FLOOR], pf[FK.P_THFLOOR], pf[FK.P_Z0], pf[FK.P_FIXEDMIN] = (self.e1_floor, self.theta_floor,
                                                                              flow.z0, fixed_min)
        pf[FK.P_DT], pf[FK.P_TTRANS], pf[FK.P_TAU], pf[FK.P_RHO] = self.dt, p.t_transient, self.tau, self.rho
        pf[FK.P_UFT], pf[FK.P_AREA], pf[FK.P_W] = self.u_ft, self.stress.area, relax_weight(self.dt, fb.relax_time)
        pf[FK.P_SLO], pf[FK.P_SHI], pf[FK.P_MAXP], pf[FK.P_MAXE] = s_lo, s_hi, p.max_particles, p.max_events
        tables, pf[FK.P_THTOP] = sto() if sto else (FK.no_stochastic_tables(), 90.0)
        pf[FK.P_STOCH] = 1.0 if sto else 0.0
        si = np.zeros(FK.N_I, np.int64)
        si[FK.I_NFREE], si[FK.I_REC] = _AIR_ROOM, int(self.record)
        air, ln, bk = FK.new_store(_AIR_ROOM, self.n_slabs)
        return {"pf": pf, "pack": pack, "si": si, "sf": np.zeros(FK.N_F), "air": air, "ln": ln, "bk": bk,
                "rec": np.full((3, self.n_slabs), np.nan), "lrec": np.empty((4, _AIR_ROOM if self.record else 0)),
                "grid": (mirror, ip, fp, axis, bins, table, rows, which, act), "sto": tables}

    # -- events --------------------------------------------------------------
    def launch(self, t0, e1, th1, ph1, d) -> None:
        """New grains leave the bed at t0: their momentum leaves the count, the model gives their next impact."""
        if e1.size == 0:
            return
        m = particle_mass(d, self.phys)
        self.stress.flux[0] -= float(np.sum(m * _horizontal_speed(e1, th1, ph1, m)))
        # a grain below the model's energy range (for a 0.25 mm grain: under 1 mm/s) hops less than
        # its own size and settles: it is not flown
        fly = e1 >= self.e1_floor
        if not fly.all():
            self.settled += int((~fly).sum())
            t0, e1, th1, ph1, d, m = (np.broadcast_to(t0, e1.shape)[fly], e1[fly], th1[fly], ph1[fly], d[fly],
                                      m[fly])
        # a grain launched closer to the vertical than the model's grid is flown at its edge (for a grid
        # edge of 0.25 degree: its horizontal launch speed changes by under 0.5 % of its speed)
        th1 = np.maximum(th1, self.theta_floor)
        self._record(self._slab, e1, th1, ph1, d)
        flow = self.setup.flow
        res = self.model.impact_arrays(e1, th1, ph1, d, flow.ustar, flow.z0)
        ok = (np.asarray(res["status"]) == 0) & np.isfinite(res["e0"]) & np.isfinite(res["t_impact"])
        self.no_impact += int(ok.size - np.count_nonzero(ok))
        e0 = np.asarray(res["e0"])[ok]
        th0 = np.clip(np.asarray(res["theta0"])[ok], 0.0, 90.0)
        ph0 = np.asarray(res["phi0"])[ok]
        mm = m[ok]
        self.air.add(np.asarray(t0)[ok] + np.asarray(res["t_impact"])[ok], e0, th0, ph0, d[ok],
                     mm * np.asarray(res["x_impact"])[ok], mm * _horizontal_speed(e0, th0, ph0, mm))

    def _record(self, k: int, e1, th1, ph1, d) -> None:
        """Keep the grains flown from a launch in slab k when recording and k is in the sampling window."""
        if self.record and e1.size and k * self.dt >= self.setup.des.t_transient - 1e-12:
            self._rec.append(np.array([np.broadcast_to(np.asarray(v, float), e1.shape) for v in (e1, th1, ph1, d)]))

    def launches(self) -> tuple[np.ndarray, ...]:
        """(e1 [J], theta1, phi1 [degree], d [m]) of every grain flown from a launch in the sampling window
        (``record_launches``), in launch order."""
        if not self.record:
            raise RuntimeError("FeedbackEventLoop: launches were not recorded (record_launches=False)")
        rec = np.concatenate(self._rec, axis=1) if self._rec else np.empty((4, 0))
        return tuple(np.ascontiguousarray(rec[i]) for i in range(4))

    def _drain(self) -> None:
        """The kernel's launch record into this object's, in order (the kernel's room is free again)."""
        kr = self.kernel
        n = int(kr["si"][FK.I_NREC])
        if n:
            self._rec.append(kr["lrec"][:, :n].copy())
            kr["si"][FK.I_NREC] = 0

    def _fluid(self, t0: float, t1: float) -> None:
        """Fluid entrainment in [t0, t1), Eq. (3.7), while the surface stress is at or above the threshold."""
        if self.u_s < self.u_ft:
            self.t_fluid = max(self.t_fluid, t1)
            return
        ent = self.ent
        while self.t_fluid < t1:
            f = ent.f0 * math.exp(-len(self.air) / ent.n_inf)
            if f <= 0:
                self.t_fluid = math.inf
                break
            g = ent.entrain(self.rng, 1)
            self.launch(np.array([max(self.t_fluid, t0)]), g.e1, g.theta1, g.phi1, g.d)
            self.n_fluid += 1
            self.t_fluid += 1.0 / f

    def _impacts(self, t1: float, in_window: bool) -> None:
        """The impacts before t1, and those of the grains they launch that land before it too."""
        while True:
            ti, e0, th0, ph0, d0, mx, pimp = self.air.pop_before(t1)
            if ti.size == 0:
                break
            self.n_impacts += ti.size
            self.stress.flux[0] += float(pimp.sum())
            if in_window:
                self.win_q += float(mx.sum())
            res = self.setup.impact.impact(e0, th0, ph0, self.rng, d0=d0)
            if len(res):
                self.launch(ti[res.parent], res.e1, res.theta1, res.phi1, res.d)

    def _end_slab(self, k: int, in_window: bool) -> None:
        """The wind follows the stress: fold the slab's count into the average, set the new wind state."""
        self.stress.end_interval(self.dt, in_window)
        self.u_s = air_ustar(self.tau, float(self.stress.tau_p[0]), self.rho)
        self.model.set_wind_state(self.u_s)
        self.rec_N[k], self.rec_us[k], self.rec_tau[k] = len(self.air), self.u_s, self.stress.tau_p[0]

    # -- the compiled engine -----------------------------------------------------
    def _fly(self, pend) -> None:
        """A launch the kernel left to Python (rows t0, e1, theta1, phi1, d): the trajectory model flies it at
        the current state, the landing grains join those in flight."""
        kr = self.kernel
        flow = self.setup.flow
        if self.record:  # the kernel's record first, then this launch: launch order; room for twice as many
            cap = max(kr["lrec"].shape[1] * (1 + (2 * kr["si"][FK.I_NREC] > kr["lrec"].shape[1])), 2 * pend.shape[1])
            self._drain()
            self._record(int(kr["si"][FK.I_SLAB]), pend[1], pend[2], pend[3], pend[4])
            kr["lrec"] = np.empty((4, cap)) if cap > kr["lrec"].shape[1] else kr["lrec"]
        self.model.set_wind_state(float(kr["sf"][FK.F_US]))
        res = self.model.impact_arrays(pend[1], pend[2], pend[3], pend[4], flow.ustar, flow.z0)
        if int(kr["si"][FK.I_NFREE]) < pend.shape[1]:
            cap = kr["air"].shape[1]
            kr["air"], kr["ln"] = FK.grow_store(kr["si"], kr["air"], kr["ln"], max(cap + pend.shape[1], 2 * cap))
        f = lambda k: np.ascontiguousarray(res[k], float).ravel()  # noqa: E731
        FK.append_flights(kr["si"], kr["air"], kr["ln"], kr["bk"], kr["pf"], np.ascontiguousarray(pend[0]),
                          f("e0"), f("theta0"), f("phi0"), f("t_impact"), f("x_impact"),
                          np.asarray(res["status"]).astype(np.int64), np.ascontiguousarray(pend[4]),
                          float(kr["pf"][FK.P_M]))

    def _run_compiled(self) -> None:
        with deferred_signals():  # the kernels take the Generator: no signal handler inside them
            self._run_kernels()
        self._collect()

    def _run_kernels(self) -> None:
        kr = self.kernel
        p = self.setup.des
        si, sf, pf, st = kr["si"], kr["sf"], kr["pf"], self.stress
        sf[FK.F_US] = self.u_s
        self.model.set_wind_state(self.u_s)
        sf[FK.F_STATE] = self.model.ustar_surface
        if p.n0:
            g = self.ent.entrain(self.rng, p.n0)
            pend = FK.launch_grains(si, sf, kr["air"], kr["ln"], kr["bk"], np.zeros(p.n0), g.e1, g.theta1, g.phi1,
                                    g.d, pf, st.flux, *kr["grid"], kr["lrec"], self.rng, kr["sto"])
            if pend.shape[1]:
                self._fly(pend)
        while True:
            code, pend = FK.run_slabs(si, sf, kr["air"], kr["ln"], kr["bk"], kr["rec"], self.n_slabs, pf, kr["pack"],
                                      self.rng, st.flux, st.tau_p, st.window_sum, *kr["grid"], kr["lrec"], kr["sto"])
            if code == FK.SLABS_DONE:
                self._drain()
                break
            self._fly(pend)

    def _collect(self) -> None:
        """The compiled run's state into this object's (as the Python loop leaves it)."""
        kr, st = self.kernel, self.stress
        si, sf = kr["si"], kr["sf"]
        st.window_time = float(sf[FK.F_WTIME])
        self.rec_N, self.rec_us, self.rec_tau = kr["rec"]
        self.n_impacts, self.n_fluid, self.settled, self.no_impact = (
            int(si[k]) for k in (FK.I_NIMP, FK.I_NFLUID, FK.I_SETTLED, FK.I_NOIMPACT))
        self.win_q, self.t_fluid, self.u_s = float(sf[FK.F_WINQ]), float(sf[FK.F_TFLUID]), float(sf[FK.F_US])
        self.model.set_wind_state(self.u_s)
        if hasattr(self.model, "n_flattened"):
            self.model.n_flattened += int(si[FK.I_NFLAT])
        if int(si[FK.I_STOP]) != FK.STOP_T_FINAL:
            self.stop_reason = "particle_cap" if int(si[FK.I_STOP]) == FK.STOP_PARTICLE_CAP else "event_cap"
            self.t_end = float(sf[FK.F_TEND])
            if self.stop_reason == "particle_cap":
                logger.warning("des feedback %s: %d grains at t = %.4g s exceed des.max_particles",
                               self.setup.name, int(si[FK.I_NAIR]), self.t_end)

    def run(self) -> None:
        """Slab after slab to t_final, or to the particle or event cap."""
        if self.kernel is not None:
            self._run_compiled()
            return
        p = self.setup.des
        self.model.set_wind_state(self.u_s)
        if p.n0:
            g = self.ent.entrain(self.rng, p.n0)
            self.launch(np.zeros(p.n0), g.e1, g.theta1, g.phi1, g.d)
        for k in range(self.n_slabs):
            t0, t1, self._slab = k * self.dt, (k + 1) * self.dt, k
            in_window = t0 >= p.t_transient - 1e-12
            self._fluid(t0, t1)
            self._impacts(t1, in_window)
            self._end_slab(k, in_window)
            if len(self.air) > p.max_particles:
                self.stop_reason, self.t_end = "particle_cap", t1
                logger.warning("des feedback %s: %d grains at t = %.4g s exceed des.max_particles",
                               self.setup.name, len(self.air), t1)
                break
            if self.n_impacts > p.max_events:
                self.stop_reason, self.t_end = "event_cap", t1
                break

    # -- output --------------------------------------------------------------
    def window_N(self) -> np.ndarray:
        """N at the slab ends of the sampling window."""
        win = (self.times >= self.setup.des.t_transient - 1e-12) & np.isfinite(self.rec_N)
        return self.rec_N[win]

    def is_steady(self) -> bool:
        """Reached t_final, and the mean N of the window's halves within ``feedback.steady_tolerance``."""
        tol = self.setup.feedback.steady_tolerance
        return self.stop_reason == "t_final" and steady_by_halves(self.window_N(), tol)

    def summary(self) -> dict[str, tuple]:
        """Attribute name -> (value, 0-d variable name, units, long_name) over the sampling window."""
        st = self.stress
        Nw = self.window_N()
        area, win_t = st.area, st.window_time
        tau_win = float(st.window_mean()[0]) if win_t > 0 else float("nan")
        return {
            "Q": (self.win_q / (area * win_t) if win_t > 0 else float("nan"), "Q", "kg m-1 s-1",
                  "total horizontal mass flux Q over the sampling window"),
            "mean_N": (float(Nw.mean()) if Nw.size else float("nan"), "mean_N", "1",
                       "time-averaged number of airborne grains after the transient"),
            "tau_p_surface": (tau_win, "tau_p_surface_mean", "Pa", "grain-borne shear stress at the bed over the "
                              "sampling window"),
            "ustar_surface": (air_ustar(self.tau, tau_win, self.rho) if np.isfinite(tau_win) else float("nan"),
                              "ustar_surface_mean", "m s-1", "surface friction velocity u*_s over the sampling "
                              "window"),
        }

    def dataset(self) -> xr.Dataset:
        """The run as a Dataset (see :func:`simulate_des_feedback`)."""
        summary = self.summary()
        p, st = self.setup.des, self.stress
        ds = xr.Dataset(
            {"N": ("time", self.rec_N, {"units": "1", "long_name": "airborne grains at the slab end"}),
             "ustar_surface": ("time", self.rec_us, {"units": "m s-1", "long_name": "surface friction velocity "
                                                     "u*_s (running average)"}),
             "tau_p_surface": ("time", self.rec_tau, {"units": "Pa", "long_name": "grain-borne stress at the bed "
                                                      "(running average)"}),
             # the summary as 0-d variables with units (CF); the same numbers are global attributes below
             **{name: ((), np.float64(v), {"units": u, "long_name": ln}) for v, name, u, ln in summary.values()}},
            coords={"time": ("time", self.times, {"units": "s", "long_name": "time of the slab end"})})
        ds.attrs.update({
            "algorithm": "discrete-event simulation with wind feedback (Algorithm 3 + Kok & Renno 2009)",
            **{k: v[0] for k, v in summary.items()},
            "steady_state": int(self.is_steady()), "stop_reason": self.stop_reason, "t_end": self.t_end,
            "t_transient": p.t_transient, "n_impacts": int(self.n_impacts), "n_fluid": int(self.n_fluid),
            "n_settled_below_energy_range": int(self.settled), "n_without_impact": int(self.no_impact),
            "des_feedback_engine": self.engine, "bed_area_m2": st.area, "slab_dt_s": self.dt,
            "relax_time_s": st.relax_time, "wall_time_s": time.perf_counter() - self.t_wall})
        return ds


def simulate_des_feedback(setup: DESConfig, trajectory_model, rng: np.random.Generator,
                          engine: str = "auto") -> xr.Dataset:
    """One discrete-event simulation with wind feedback (see the module docstring and :class:`FeedbackEventLoop`).

    Parameters
    ----------
    setup : DESConfig
        With ``flow.feedback = "kok2009"`` and its ``[feedback]`` section.
    trajectory_model : TrajectoryModel with ``set_wind_state``
        E.g. :class:`trajdb.family.FamilyLookup` of the setup's (d, u*, z0).
    rng : numpy.random.Generator
    engine : {"auto", "compiled", "reference"}
        See :class:`FeedbackEventLoop` (the same run to the bit).

    Returns
    -------
    xarray.Dataset
        ``N`` [1], ``ustar_surface`` [m s-1] and ``tau_p_surface`` [Pa] over
        ``time`` (the slab ends); attributes ``Q`` [kg m-1 s-1], ``mean_N``,
        ``ustar_surface`` and ``tau_p_surface`` over [t_transient, t_end],
        ``steady_state``, ``stop_reason``, ``n_impacts``, ``wall_time_s``.
    """
    loop = FeedbackEventLoop(setup, trajectory_model, rng, engine)
    loop.run()
    return loop.dataset()


def combine_des_feedback(runs) -> xr.Dataset:
    """Stack single-seed runs (same setup) along ``seed``: the time series over (seed, time), the summary
    numbers per seed as variables; global attributes are their means over seeds with standard errors
    (``Q_se``, ...), ``steady_state`` = 1 only if every seed is steady, ``n_steady`` and ``n_seeds``."""
    runs = list(runs)
    if len(runs) == 1:
        return runs[0]
    data = {k: (("seed", "time"), np.stack([r[k].values for r in runs]), dict(runs[0][k].attrs))
            for k in ("N", "ustar_surface", "tau_p_surface")}
    per_seed = {}
    for k, (u, ln) in SUMMARY_UNITS.items():
        name = "steady_state" if k == "steady_state" else f"{k}_per_seed"
        per_seed[k] = np.array([r.attrs[k] for r in runs], float)
        data[name] = ("seed", per_seed[k], {"units": u, "long_name": f"{ln}, per seed"})
    data["stop_reason"] = ("seed", np.array([r.attrs["stop_reason"] for r in runs]),
                           {"long_name": "why the run stopped"})
    ds = xr.Dataset(data, coords={"time": runs[0].time,
                                  "seed": ("seed", np.arange(len(runs)), {"units": "1", "long_name": "seed index"})})
    ds.attrs.update({k: runs[0].attrs[k] for k in ("algorithm", "t_transient", "bed_area_m2", "slab_dt_s",
                                                    "relax_time_s")})
    for k in ("Q", "mean_N", "tau_p_surface", "ustar_surface"):
        v = per_seed[k]
        n = int(np.isfinite(v).sum())
        ds.attrs[k] = float(np.nanmean(v)) if n else float("nan")
        ds.attrs[f"{k}_se"] = float(np.nanstd(v, ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    ds.attrs["steady_state"] = int(all(r.attrs["steady_state"] == 1 for r in runs))
    ds.attrs["n_steady"] = int(sum(r.attrs["steady_state"] == 1 for r in runs))
    ds.attrs["n_seeds"] = len(runs)
    ds.attrs["n_impacts"] = int(sum(r.attrs["n_impacts"] for r in runs))
    return ds
