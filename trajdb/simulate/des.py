"""Algorithm 3 of the reference thesis: discrete-event simulation of saltation (§3.2.2, §5.4).

The number of grains N changes only at events:

* an *impact event* at the end of each grain's flight (its time is the
  launch time plus ``t_impact`` from the trajectory model): the impact model
  gives N_ej leaving grains (the rebound included), so N -> N + N_ej - 1;
* a *fluid-entrainment event*: one grain lifted by the wind (Eq. 3.8),
  N -> N + 1, and the next fluid event is scheduled 1 / f_wind(N) later,
  f_wind(N) = f0 exp(-N / N_inf) (Eq. 3.7).

Pending events sit in a priority queue keyed on their absolute times (and a
sequence number), so nothing is updated at every event (the thesis's lines
14 and 18 decrement every lifetime; keying on absolute times is the same
schedule).

Speed: batches instead of one call per event
--------------------------------------------
The fate of a grain, its flight and the grains its impact ejects, depends
on its own ejection state and the random draws only, never on N or on the
other grains; only the fluid entrainment depends on N.  So the descendants
of every *root* grain (the N0 initial grains and each fluid-entrained grain)
form an independent subtree that can be drawn before it is needed.  Roots
are drawn in batches (a *pool*, up to ``des.pool_roots`` of them) and their
subtrees are grown in time relative to each root, a slab (up to 1 s) ahead
of the clock, with one vectorised call of the trajectory model and one of
the impact model per generation for the whole pool.  Each subtree's impact
events, sorted by time, are a ready-made stream; the queue holds the next
event of every active subtree plus the pending fluid event and pops them in
time order; a pool grows further when the clock reaches the end of what is
known.  A subtree is never grown past T_final, and a root not yet launched
only as far as its earliest possible launch allows (the next fluid event,
then one 1/f0 per root, since f_wind <= f0).  The slab halves when a growth
needs more than 1e5 flights, so runaway cases grow only what the clock
needs; ``des.pool_budget`` bounds the flights of one growth (memory).

Compiled: the event loop, the queue (a binary heap in arrays), the streams
(linked lists in one flat store), a growth's bookkeeping and, for an impact
model with compiled kernels (its ``kernel_spec()``, e.g. the thesis's), each
generation's landing and impacts run in numba (:mod:`trajdb.simulate.des_kernels`,
composing the impact model's own kernels, :mod:`trajdb.impact.kernels`), and
so do the event log's columns, N(t) and the sums of Table 5.4
(:mod:`trajdb.simulate.des_events`).  When every grain has one diameter the
lookup is asked at the run's one (d, u*, z0) (``TrajectoryLookup.fixed``); with
such a lookup and compiled impact kernels a pool's whole growth (window,
generations, end) is one call, the lookup's own kernel flying each generation
(:func:`~trajdb.simulate.des_growth.grow_pool`; a launch outside its grid goes
back to the lookup's ``outside`` policy in Python), else one trajectory-model
call per generation.  Python keeps the schedule (when to grow which pool, when
to draw the next pool, :mod:`trajdb.simulate.des_pool`) and any other impact
model's calls.  What a run of one (setup, model) shares with the others (the
entrainment model and its lifetimes, the lookup at the run's (d, u*, z0), the
impact model's kernels, the coverage check: :mod:`trajdb.simulate.des_plan`)
and the N(t) coordinate are made once.  Where the time goes (Table 5.3, 3 s,
one core, CPU time of the process, 300 seeds, on 2 shared cores at load ~9):
a run ~3.2 ms, of which the growths 1.9 ms (about half the lookup's kernel,
~0.1 us a flight; the impacts ~0.05 us each; the sort and streams of the
ends ~0.03 us an event), the event loop 0.47 ms (~0.06 us an event), the
output Dataset 0.3 ms, the fluid grains' draws 0.17 ms and the rest of the
Python ~0.35 ms.  Interleaved in one process with the engine before the plan
(400-600 runs a side, load 9-12, medians): 3.6-4.0 ms against 4.5-5.2 ms of
CPU a 3 s run (2.0-2.25e6 against 1.6-1.8e6 events per CPU second); a 30 s
run unchanged within the noise (47.4 against 46.7 ms).  The wall-clock rows are ``make bench``'s
(``benchmarks/results.md``).  The runs are the ones of the pure-Python loop
the engine replaced, bit for bit
(``tests/test_des.py``).

Each pool draws from the run's Generator in a fixed order, so the same seed
gives the same run; the pool size is part of the setup (``des`` section)
because the stream depends on it.  :func:`simulate_des_reference` is the
plain one-event-at-a-time algorithm (one model call per impact), kept as the
reference the batched version is tested against and as the benchmark's
baseline.

Runaway cases stop at the particle cap (``des.max_particles``) or the event
cap (``des.max_events``), with ``steady_state = 0`` and the reason in
``stop_reason``.

Summary (Table 5.4, Eq. 5.1), over [t_transient, t_end]:
``f_in``: input events (a fluid event, or an impact that ejects at least one
grain besides the rebound) per second; ``N_in``: grains entering per input
event; ``f_out``: output events (an impact with no grain leaving) per second;
``mean_N``: time average of N(t).  The bookkeeping identity
N_in f_in - f_out = (N(t_end) - N(t_transient)) / (t_end - t_transient) holds
exactly; the run is in steady state if it reached T_final and
|N_in f_in - f_out| <= steady_tolerance f_out.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Mapping

import numpy as np
import xarray as xr

from trajdb.checks import check_rng
from trajdb.setup import DESConfig
from trajdb.setup.common import bind_run_rng
from trajdb.simulate import des_kernels as K
from trajdb.simulate.common import DEFAULT_ROOT_SEED, prepare_run, run_provenance, run_seeds, seed_sequences
from trajdb.simulate.des_events import combine_des, des_dataset, lifetimes
from trajdb.simulate.des_plan import _FLIGHT_FIELDS, Plan, plan_of
from trajdb.simulate.des_pool import FIRST_SLAB, Pool
from trajdb.simulate.des_reference import simulate_des_reference

__all__ = ["simulate_des", "run_des"]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------
# Pools of subtrees
# --------------------------------------------------------------------------

# --------------------------------------------------------------------------
# The engine: arrays of the event loop, pools, growth
# --------------------------------------------------------------------------

#: grain flights aimed at per growth of a pool (sets the adaptive time slab)
_GROW_TARGET = 100_000


#: first room of the engine's arrays (they grow as needed): roots, pools, stream store, event log, one growth
_ROOM = (1024, 16, 16384, 16384, 4096)


def _wider(a, n, fill):
    """``a`` (1-D or rows x columns) with room for ``n`` entries (columns), the new ones ``fill``."""
    out = np.empty(a.shape[:-1] + (n,), dtype=a.dtype)
    out[..., :a.shape[-1]] = a
    out[..., a.shape[-1]:] = fill
    return out


def _longer(a, n, fill):
    """``a`` (entries x fields) with room for ``n`` entries (rows), the new ones ``fill``."""
    out = np.empty((n,) + a.shape[1:], dtype=a.dtype)
    out[:a.shape[0]] = a
    out[a.shape[0]:] = fill
    return out


class _Engine:
    """The state of one run: the event loop's arrays (see :mod:`trajdb.simulate.des_kernels`), the pools
    not yet fully grown, and what growing them needs."""

    def __init__(self, setup, trajectory_model, rng, plan, life):
        p = setup.des
        self.setup, self.model, self.rng = setup, trajectory_model, rng
        self.T, self.cap, self.max_events = p.t_final, p.max_particles, p.max_events
        self.pool_roots = p.pool_roots
        self.us, self.z0 = setup.flow.ustar, setup.flow.z0
        self.impact = setup.impact
        self.fused = plan.fused
        self.rng_ptr = K.rng_pointers(rng) if self.fused is not None else None
        self.ent = plan.ent
        self.f0, self.n_inf = setup.entrainment.f0, setup.entrainment.n_inf
        self.min_life = 1.0 / float(self.f0)
        self.budget = p.pool_budget
        self.target = min(_GROW_TARGET, self.budget)
        self.fixed = plan.fixed
        self.compiled = plan.compiled
        self.life = life
        self.si = np.zeros(K.N_I, np.int64)
        self.si[K.I_POOL] = -1
        self.sf = np.zeros(K.N_F)
        self.sf[K.F_CHECK] = math.inf
        self.sf[K.F_TEND] = self.T
        n, n_pools, n_store, n_log, n_growth = _ROOM
        self.rf = np.zeros((2, n))
        self.rf[0] = np.nan
        self.ri = np.full((5, n), -1, np.int64)
        self.ri[3] = 0
        self.pi = np.zeros((4, n_pools), np.int64)
        self.h_t = np.empty(n + 1)
        self.h_i = np.empty((n + 1, 3), np.int64)
        self.s_t = np.empty(n_store)
        self.s_i = np.empty((n_store, 2), np.int64)
        self.rec_t = np.empty(n_log)
        self.rec_c = np.empty(n_log, np.int64)
        self.ev_r = np.empty(n_growth, np.int64)  # the events of one growth
        self.ev_t = np.empty(n_growth)
        self.ev_n = np.empty(n_growth, np.int64)
        self.n_roots = 0
        self.n_pools = 0
        self.pools: list[Pool] = []  # pools not yet fully grown
        self.flights_done = 0

    # -- growth of the arrays
    def _room_roots(self, k):
        need = self.n_roots + k
        if need > self.rf.shape[1]:
            n = max(need, 2 * self.rf.shape[1])
            self.rf = _wider(self.rf, n, 0.0)
            self.rf[0, self.n_roots:] = np.nan
            self.ri = _wider(self.ri, n, -1)
            self.ri[3, self.n_roots:] = 0
        if need + 1 > self.h_t.size:
            self.h_t = _wider(self.h_t, self.rf.shape[1] + 1, 0.0)
            self.h_i = _longer(self.h_i, self.rf.shape[1] + 1, 0)
        if self.n_pools >= self.pi.shape[1]:
            self.pi = _wider(self.pi, 2 * self.pi.shape[1], 0)

    def room_events(self, count, n):
        """Room for ``n`` events of one growth, the first ``count`` kept."""
        if n > self.ev_t.size:
            m = max(n, 2 * self.ev_t.size)
            self.ev_r = _wider(self.ev_r[:count], m, 0)
            self.ev_t = _wider(self.ev_t[:count], m, 0.0)
            self.ev_n = _wider(self.ev_n[:count], m, 0)

    def put_events(self, count, r, t, n):
        """Write events (pool-local root, relative time, N_ej) of a growth from ``count`` on; returns the new
        count."""
        end = count + r.size
        self.room_events(count, end)
        self.ev_r[count:end] = r
        self.ev_t[count:end] = t
        self.ev_n[count:end] = n
        return end

    def finish(self, g0, k, count, bound, horizon, ui, utl, pi_, pf):
        """The end of a growth (:func:`~trajdb.simulate.des_kernels.finish_growth`): its events within the
        grown times to the streams, queueing the roots that waited for them; returns (events kept back,
        grains still in flight)."""
        need = int(self.si[K.I_STORE]) + count
        if need > self.s_t.size:
            m = max(need, 2 * self.s_t.size)
            self.s_t = _wider(self.s_t, m, 0.0)
            self.s_i = _longer(self.s_i, m, -1)
        return K.finish_growth(self.si, g0, k, self.ev_r, self.ev_t, self.ev_n, count, bound, horizon, ui, utl,
                               pi_, pf, self.rf, self.ri, self.s_t, self.s_i, self.h_t, self.h_i)

    # -- what the event loop asks for
    def flights(self, uf):
        """(e0, theta0, phi0, t_impact, status) of the launches ``uf`` (rows: launch time, e1, theta1, phi1,
        d), from the trajectory model."""
        e1, th1, ph1, d = uf[1], uf[2], uf[3], uf[4]
        if self.fixed is not None:
            res = self.fixed.impact_arrays(e1, th1, ph1, fields=_FLIGHT_FIELDS)
        else:
            res = self.model.impact_arrays(e1, th1, ph1, d, self.us, self.z0, fields=_FLIGHT_FIELDS)
        return (np.asarray(res["e0"], float).ravel(), np.asarray(res["theta0"], float).ravel(),
                np.asarray(res["phi0"], float).ravel(), np.asarray(res["t_impact"], float).ravel(),
                np.asarray(res["status"]).ravel())

    def new_pool(self, t_now, n_now, n_simultaneous):
        """Draw the next pool of roots; the event loop starts them one by one."""
        T = self.T
        # how many roots the rest of the run may need (expected fluid events, with margin)
        rate = self.f0 * math.exp(-n_now / self.n_inf)
        k = int(min(self.pool_roots, max(16, n_simultaneous, math.ceil(1.25 * rate * max(T - t_now, 0.0)) + 2)))
        lifted = self.ent.entrain(self.rng, k)
        self._room_roots(k)
        pid, g0 = self.n_pools, self.n_roots
        self.pi[:, pid] = (0, 0, g0, k)
        self.ri[4, g0:g0 + k] = pid
        self.n_roots += k
        self.n_pools += 1
        pool = Pool(pid, g0, lifted.e1, lifted.theta1, lifted.phi1, lifted.d, T, FIRST_SLAB)
        if pool.done:
            self.pi[0, pid] = 1
        self.si[K.I_POOL], self.si[K.I_NEXT] = pid, 0
        self.pools.append(pool)

    def grow_until(self, t, t_next):
        """One growth step (a slab past its current horizon) of every pool not complete up to t; the loop
        then handles the events that became known before growing further.  Returns the new check time."""
        for pool in list(self.pools):
            v = K.valid_until(self.rf, self.pi, pool.pid)
            if v < t:
                pool.grow(self, v, t_next)
            if pool.done:
                self.pools.remove(pool)
                self.flights_done += pool.flights
        return min((K.valid_until(self.rf, self.pi, q.pid) for q in self.pools), default=math.inf)

    def start_initial(self, n0):
        """The initial grains: roots at t = 0, drawn by the fluid rule (3.8)."""
        left = n0
        while left > 0:
            pid = int(self.si[K.I_POOL])
            if pid < 0 or self.si[K.I_NEXT] >= self.pi[3, pid]:
                self.new_pool(0.0, n0, left)
            left -= K.start_roots(self.si, self.sf, 0.0, left, self.rf, self.ri, self.pi, self.s_t, self.h_t,
                                  self.h_i)

    def run(self):
        """The event loop, with Python called in for growth, pools and room; returns (times, codes, stop)."""
        while True:
            code = K.run_events(self.si, self.sf, self.life, float(self.T), int(self.cap), int(self.max_events),
                                self.rf, self.ri, self.pi, self.s_t, self.s_i, self.h_t, self.h_i, self.rec_t,
                                self.rec_c)
            if code == K.DONE:
                break
            if code == K.NEED_GROW:
                self.sf[K.F_CHECK] = self.grow_until(min(float(self.h_t[0]), self.T), float(self.sf[K.F_FLUID]))
            elif code == K.NEED_POOL:
                self.new_pool(float(self.h_t[0]), int(self.si[K.I_N]) + 1, 1)
            elif code == K.NEED_LIFE:
                n_new = int(self.si[K.I_N]) + 1
                cap = self.cap
                self.life = np.concatenate([self.life, lifetimes(self.ent, self.us, self.life.size,
                                                                 min(cap + 2, 2 * n_new))])
            elif code == K.NEED_SPACE:
                m = 2 * self.rec_t.size
                self.rec_t = _wider(self.rec_t, m, 0.0)
                self.rec_c = _wider(self.rec_c, m, 0)
            else:  # pragma: no cover
                raise RuntimeError(f"des: unknown event-loop code {code}")
        n = int(self.si[K.I_NREC])
        return self.rec_t[:n].copy(), self.rec_c[:n].copy(), _STOP_REASONS[int(self.si[K.I_STOP])]

    @property
    def flights_total(self) -> int:
        return self.flights_done + sum(q.flights for q in self.pools)


_STOP_REASONS = {K.STOP_T_FINAL: "t_final", K.STOP_PARTICLE_CAP: "particle_cap", K.STOP_EVENT_CAP: "event_cap"}


# --------------------------------------------------------------------------
# The event loop
# --------------------------------------------------------------------------

def simulate_des(setup: DESConfig, trajectory_model, rng: np.random.Generator, *,
                 record_events: bool = True) -> xr.Dataset:
    """One discrete-event simulation, Algorithm 3 of the reference thesis.

    Parameters
    ----------
    setup : DESConfig
        The setup (Table 5.3 in ``pipelines/table53.toml``).
    trajectory_model : TrajectoryModel
        Maps ejections to impacts and flight times (lookup or direct
        integration); its coverage of the setup is checked first.
    rng : numpy.random.Generator
        The only source of randomness.
    record_events : bool
        Keep the event log (dimension ``event``: time, kind, n_in, n_out, N).

    Returns
    -------
    xarray.Dataset
        ``N`` over ``time`` (0, record_dt, ..., T_final; N after the events at
        or before each time; NaN after an early stop), the event log, and the
        summary (:func:`des_summary`) as global attributes ``mean_N``, ``N_in``,
        ``f_in`` [Hz], ``f_out`` [Hz], ``balance`` [Hz], ``imbalance``,
        ``steady_state`` (1 or 0), with ``stop_reason`` ("t_final",
        "particle_cap" or "event_cap"), ``t_end`` [s], ``n_events``,
        ``n_impacts``, ``n_fluid``, ``N_final`` and ``flights`` (grain flights
        drawn, used or not).
    """
    check_rng(rng)
    if not isinstance(setup, DESConfig):
        raise TypeError(f"setup must be a DESConfig (see load_des_config), got {type(setup).__name__}")
    plan = plan_of(setup, trajectory_model)
    bound = bind_run_rng(trajectory_model, rng)  # a stochastic model draws from the run's Generator
    if bound is not trajectory_model:  # a copy of this run's: the plan's lookup is not the one it flies
        plan = Plan(setup, bound, plan.ent, plan.life)
    p = setup.des
    T, n0 = p.t_final, p.n0
    life = plan.life
    if n0 >= life.size:
        life = np.concatenate([life, lifetimes(plan.ent, setup.flow.ustar, life.size, n0 + 1)])
    eng = _Engine(setup, bound, rng, plan, life)
    eng.si[K.I_N] = n0
    eng.start_initial(n0)
    # the fluid event: the one queue entry with no root
    eng.sf[K.F_FLUID] = life[n0]
    K.heap_push(eng.h_t, eng.h_i, eng.si, life[n0], -1, 0)
    times, codes, stop_reason = eng.run()
    t_end = T if stop_reason == "t_final" else float(eng.sf[K.F_TEND])
    if stop_reason != "t_final":
        logger.warning("des %s: stopped at t = %.4g s (%s, N = %d): no steady state", setup.name, t_end,
                       stop_reason, int(eng.si[K.I_N]))
    return des_dataset(setup, times, codes, stop_reason, t_end, eng.flights_total, record_events)


def run_des(config, seeds: int = 1, out=None, trajectory_model=None, database=None, workers: int = 1,
            root_seed=DEFAULT_ROOT_SEED, overrides: Mapping[str, Any] | None = None,
            record_events: bool | None = None, engine: str = "batched") -> xr.Dataset:
    """Run Algorithm 3 for ``seeds`` independent runs and optionally write NetCDF.

    Parameters
    ----------
    config : path, mapping or DESConfig
        The setup, e.g. ``"pipelines/table53.toml"``.
    seeds : int
        Independent runs, >= 1.
    out : path, optional
        NetCDF file to write, with provenance (setup TOML, root seed,
        trajectory model, database path) and the global attributes
        ``mean_N``, ``N_in``, ``f_in`` [Hz], ``f_out`` [Hz], ``steady_state``.
    trajectory_model : TrajectoryModel, optional
        Default: the one the setup's ``[trajectory]`` names.
    database : path, optional
        Database for the default lookup.
    workers : int
        Parallel processes over seeds; results do not depend on it.
    root_seed : int or numpy.random.SeedSequence
        Run i uses ``SeedSequence(root_seed).spawn(seeds)[i]``.
    overrides : mapping, optional
        Dotted-key overrides of the setup.
    record_events : bool, optional
        Keep the event log (default: only when ``seeds <= 20``).
    engine : {"batched", "reference"}
        :func:`simulate_des` (default) or :func:`simulate_des_reference`.

    Returns
    -------
    xarray.Dataset
        As :func:`simulate_des`; with several seeds see :func:`combine_des`.
    """
    if engine not in ("batched", "reference"):
        raise ValueError(f"engine = {engine!r} is not known; allowed: ['batched', 'reference']")
    setup, model, spec = prepare_run(config, overrides, trajectory_model, database, "des")
    if record_events is None:
        record_events = int(seeds) <= 20
    seqs = seed_sequences(root_seed, seeds)
    fn = simulate_des if engine == "batched" else simulate_des_reference
    logger.info("des %s: %d seed(s), %s, %d worker(s)", setup.name, len(seqs), type(model).__name__, workers)
    runs = run_seeds(fn, setup, model, seqs, workers=workers, model_spec=spec,
                     kwargs={"record_events": bool(record_events)})
    ds = combine_des(runs)
    ds.attrs.update(run_provenance(setup, model, root_seed, len(seqs)))
    ds.attrs["des_engine"] = engine
    if out is not None:
        from trajdb.io import write_netcdf

        write_netcdf(ds, out, title=f"trajdb discrete-event simulation (Algorithm 3): {setup.name}",
                     encoding={k: {"zlib": True, "complevel": 4} for k in ds.data_vars
                               if ds[k].dims and ds[k].dims[-1] == "event"})
        logger.info("wrote %s", out)
    return ds
