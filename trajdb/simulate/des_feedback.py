"""Algorithm 3 with wind feedback: discrete events on a trajectory lookup whose wind follows the grains.

The fast path of saltation with two-way coupling (issue 12, item 4).  As in
Algorithm 3 the state is the set of airborne grains, each known only by its
next impact (time, impact state, hop length) from the trajectory model; no
trajectory is integrated.  What the wind feedback adds:

* the grain-borne stress at the bed, tau_p(0): every impact delivers m vx of
  the impactor, every launch (rebound, ejection, lifting) takes m vx, per bed
  area A = lx ly and time -- the same count Algorithm 1 makes at its lowest
  level (:mod:`trajdb.simulate.saltation.feedback`);
* its exponential average over ``feedback.relax_time`` sets the surface
  friction velocity u*_s = sqrt(max(rho u*^2 - tau_p(0), 0) / rho), and the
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
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import xarray as xr

from trajdb.checks import check_rng
from trajdb.physics import particle_mass
from trajdb.setup import DESConfig, check_coverage

__all__ = ["simulate_des_feedback"]

logger = logging.getLogger(__name__)


def _horizontal_speed(e, theta, phi, m):
    """Velocity along the wind [m s-1] of a grain of energy e [J], angles theta (from the vertical), phi [degree]."""
    v = np.sqrt(2.0 * e / m)
    return v * np.sin(np.radians(theta)) * np.cos(np.radians(phi))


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


def simulate_des_feedback(setup: DESConfig, trajectory_model, rng: np.random.Generator) -> xr.Dataset:
    """One discrete-event simulation with wind feedback (see the module docstring).

    Parameters
    ----------
    setup : DESConfig
        With ``flow.feedback = "kok2009"`` and its ``[feedback]`` section.
    trajectory_model : TrajectoryModel with ``set_wind_state``
        E.g. :class:`trajdb.family.FamilyLookup` of the setup's (d, u*, z0).
    rng : numpy.random.Generator

    Returns
    -------
    xarray.Dataset
        ``N`` [1], ``ustar_surface`` [m s-1] and ``tau_p_surface`` [Pa] over
        ``time`` (the slab ends); attributes ``Q`` [kg m-1 s-1], ``mean_N``,
        ``ustar_surface`` and ``tau_p_surface`` over [t_transient, t_end],
        ``steady_state``, ``stop_reason``, ``n_impacts``, ``wall_time_s``.
    """
    check_rng(rng)
    if setup.flow.feedback == "none":
        raise ValueError("simulate_des_feedback needs flow.feedback = 'kok2009'")
    if not callable(getattr(trajectory_model, "set_wind_state", None)):
        raise TypeError(f"the trajectory model must follow a wind state (set_wind_state), e.g. a "
                        f"trajdb.family.FamilyLookup; got {type(trajectory_model).__name__}")
    check_coverage(setup, trajectory_model)
    t_wall = time.perf_counter()
    fb, p, flow = setup.feedback, setup.des, setup.flow
    phys = getattr(trajectory_model, "family", None)
    phys = phys.physics if phys is not None else getattr(setup.impact, "physics", None)
    from trajdb.physics import DEFAULT_PHYSICS

    phys = phys or DEFAULT_PHYSICS
    rho = phys.rho_air
    tau = rho * flow.ustar ** 2
    area = fb.lx * fb.ly
    dt = fb.slab_dt
    n_slabs = int(math.ceil(p.t_final / dt - 1e-9))
    w_relax = 1.0 if fb.relax_time == 0.0 else -math.expm1(-dt / fb.relax_time)
    ent = setup.entrainment_model()
    onset = ent.onset
    d_onset = None
    if onset is not None:
        lo, hi = setup.impact.diameters.bounds()
        d_onset = onset.d if onset.d is not None else 0.5 * (lo + hi)
        u_ft = onset.threshold(d_onset)
    else:
        u_ft = 0.0
    us, z0 = flow.ustar, flow.z0
    air = _Airborne()
    state = {"flux": 0.0, "settled": 0}

    r = trajectory_model.ranges()
    e1_floor = r.get("e1", (0.0, math.inf))[0]
    theta_floor = r.get("theta1", (0.0, 90.0))[0]

    def launch(t0, e1, th1, ph1, d):
        if e1.size == 0:
            return
        m = particle_mass(d, phys)
        state["flux"] -= float(np.sum(m * _horizontal_speed(e1, th1, ph1, m)))
        # a grain below the model's energy range (for a 0.25 mm grain: under 1 mm/s) hops less than
        # its own size and settles: it is not flown
        fly = e1 >= e1_floor
        if not fly.all():
            state["settled"] += int((~fly).sum())
            t0, e1, th1, ph1, d, m = (np.broadcast_to(t0, e1.shape)[fly], e1[fly], th1[fly], ph1[fly], d[fly],
                                      m[fly])
        # a grain launched closer to the vertical than the model's grid is flown at its edge (for a grid
        # edge of 0.25 degree: its horizontal launch speed changes by under 0.5 % of its speed)
        th1 = np.maximum(th1, theta_floor)
        res = trajectory_model.impact_arrays(e1, th1, ph1, d, us, z0)
        ok = (np.asarray(res["status"]) == 0) & np.isfinite(res["e0"]) & np.isfinite(res["t_impact"])
        e0 = np.asarray(res["e0"])[ok]
        th0 = np.clip(np.asarray(res["theta0"])[ok], 0.0, 90.0)
        ph0 = np.asarray(res["phi0"])[ok]
        mm = m[ok]
        air.add(np.asarray(t0)[ok] + np.asarray(res["t_impact"])[ok], e0, th0, ph0, d[ok],
                mm * np.asarray(res["x_impact"])[ok], mm * _horizontal_speed(e0, th0, ph0, mm))

    u_s = flow.ustar  # no grains yet: the air carries all the stress
    tau_p0 = 0.0
    trajectory_model.set_wind_state(u_s)
    if p.n0:
        g = ent.entrain(rng, p.n0)
        launch(np.zeros(p.n0), g.e1, g.theta1, g.phi1, g.d)
    t_fluid = 0.0
    times = np.arange(1, n_slabs + 1) * dt
    rec_N = np.full(n_slabs, np.nan)
    rec_us = np.full(n_slabs, np.nan)
    rec_tau = np.full(n_slabs, np.nan)
    win_flux = win_q = win_t = 0.0
    n_impacts = n_fluid = 0
    stop_reason, t_end = "t_final", p.t_final
    for k in range(n_slabs):
        t0, t1 = k * dt, (k + 1) * dt
        in_window = t0 >= p.t_transient - 1e-12
        # fluid entrainment, Eq. (3.7), gated by the surface stress
        if u_s >= u_ft:
            f0 = ent.f0
            while t_fluid < t1:
                f = f0 * math.exp(-len(air) / ent.n_inf)
                if f <= 0:
                    t_fluid = math.inf
                    break
                g = ent.entrain(rng, 1)
                launch(np.array([max(t_fluid, t0)]), g.e1, g.theta1, g.phi1, g.d)
                n_fluid += 1
                t_fluid += 1.0 / f
        else:
            t_fluid = max(t_fluid, t1)
        # impacts of the slab, and of the grains they launch that land within it
        while True:
            ti, e0, th0, ph0, d0, mx, pimp = air.pop_before(t1)
            if ti.size == 0:
                break
            n_impacts += ti.size
            state["flux"] += float(pimp.sum())
            if in_window:
                win_q += float(mx.sum())
            res = setup.impact.impact(e0, th0, ph0, rng, d0=d0)
            if len(res):
                launch(ti[res.parent], res.e1, res.theta1, res.phi1, res.d)
        # the wind follows the stress
        inst = state["flux"] / (area * dt)
        if in_window:
            win_flux += state["flux"]
            win_t += dt
        state["flux"] = 0.0
        tau_p0 += w_relax * (inst - tau_p0)
        u_s = math.sqrt(max(tau - tau_p0, 0.0) / rho)
        trajectory_model.set_wind_state(u_s)
        rec_N[k], rec_us[k], rec_tau[k] = len(air), u_s, tau_p0
        if len(air) > p.max_particles:
            stop_reason, t_end = "particle_cap", t1
            logger.warning("des feedback %s: %d grains at t = %.4g s exceed des.max_particles", setup.name,
                           len(air), t1)
            break
        if n_impacts > p.max_events:
            stop_reason, t_end = "event_cap", t1
            break
    win = times >= p.t_transient - 1e-12
    win &= np.isfinite(rec_N)
    Nw = rec_N[win]
    steady = 0
    if stop_reason == "t_final" and Nw.size >= 4:
        a, b = np.array_split(Nw, 2)
        ref = max(0.5 * (a.mean() + b.mean()), 1.0)
        steady = int(abs(a.mean() - b.mean()) / ref <= fb.steady_tolerance and b.mean() > 0)
    tau_win = win_flux / (area * win_t) if win_t > 0 else float("nan")
    summary = {  # attribute name -> (value, 0-d variable name, units, long_name)
        "Q": (win_q / (area * win_t) if win_t > 0 else float("nan"), "Q", "kg m-1 s-1",
              "total horizontal mass flux Q over the sampling window"),
        "mean_N": (float(Nw.mean()) if Nw.size else float("nan"), "mean_N", "1",
                   "time-averaged number of airborne grains after the transient"),
        "tau_p_surface": (tau_win, "tau_p_surface_mean", "Pa", "grain-borne shear stress at the bed over the "
                          "sampling window"),
        "ustar_surface": (math.sqrt(max(tau - tau_win, 0.0) / rho) if np.isfinite(tau_win) else float("nan"),
                          "ustar_surface_mean", "m s-1", "surface friction velocity u*_s over the sampling window"),
    }
    ds = xr.Dataset(
        {"N": ("time", rec_N, {"units": "1", "long_name": "airborne grains at the slab end"}),
         "ustar_surface": ("time", rec_us, {"units": "m s-1", "long_name": "surface friction velocity u*_s "
                                            "(running average)"}),
         "tau_p_surface": ("time", rec_tau, {"units": "Pa", "long_name": "grain-borne stress at the bed "
                                             "(running average)"}),
         # the summary as 0-d variables with units (CF); the same numbers are global attributes below
         **{name: ((), np.float64(v), {"units": u, "long_name": ln}) for v, name, u, ln in summary.values()}},
        coords={"time": ("time", times, {"units": "s", "long_name": "time of the slab end"})})
    ds.attrs.update({
        "algorithm": "discrete-event simulation with wind feedback (Algorithm 3 + Kok & Renno 2009)",
        **{k: v[0] for k, v in summary.items()},
        "steady_state": steady, "stop_reason": stop_reason, "t_end": t_end,
        "t_transient": p.t_transient, "n_impacts": int(n_impacts), "n_fluid": int(n_fluid),
        "n_settled_below_energy_range": int(state["settled"]),
        "bed_area_m2": area, "slab_dt_s": dt, "relax_time_s": fb.relax_time,
        "wall_time_s": time.perf_counter() - t_wall})
    return ds
