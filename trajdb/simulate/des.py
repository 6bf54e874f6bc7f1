"""Algorithm 3 of the reference thesis: discrete-event simulation of saltation (§3.2.2, §5.4).

The number of grains N changes only at events:

* an *impact event* at the end of each grain's flight (its time is the
  launch time plus ``t_impact`` from the trajectory model): the impact model
  gives N_ej leaving grains (the rebound included), so N -> N + N_ej - 1;
* a *fluid-entrainment event*: one grain lifted by the wind (Eq. 3.8),
  N -> N + 1, and the next fluid event is scheduled 1 / f_wind(N) later,
  f_wind(N) = f0 exp(-N / N_inf) (Eq. 3.7).

Pending events sit in a priority queue (``heapq``) keyed on their absolute
times, so nothing is updated at every event (the thesis's lines 14 and 18
decrement every lifetime; keying on absolute times is the same schedule).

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
known.  The event loop itself costs about a microsecond of Python per
event.  A subtree is never grown past T_final, and a root not yet launched
only as far as its earliest possible launch allows (the next fluid event,
then one 1/f0 per root, since f_wind <= f0).  The slab halves when a growth
needs more than 1e5 flights, so runaway cases grow only what the clock
needs; ``des.pool_budget`` bounds the flights of one growth (memory).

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

import heapq
import logging
import math
from typing import Any, Mapping

import numpy as np
import xarray as xr

from trajdb.checks import check_rng
from trajdb.setup import DESConfig, check_coverage
from trajdb.simulate.common import (DEFAULT_ROOT_SEED, prepare_run, run_provenance, run_seeds, seed_sequences,
                                    trajectory_flights)
from trajdb.simulate.des_events import combine_des, des_dataset, lifetimes
from trajdb.simulate.des_reference import simulate_des_reference

__all__ = ["simulate_des", "run_des"]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------
# Pools of subtrees
# --------------------------------------------------------------------------

class _Pool:
    """The subtrees of ``k`` root grains, grown by vectorised batches in time relative to each root.

    Root j's impact events (times relative to its launch, and N_ej) are in
    ``times[j]`` and ``nej[j]``, sorted, and complete up to the relative time
    ``grown[j]``: every grain of the subtree that impacts before it has been
    flown and impacted.  :meth:`grow` extends them.  A root's start time
    ``t0[j]`` is set when the event loop launches it; before that, growth
    uses a lower bound of it (the next fluid event, then one 1/f0 per root),
    and nothing is grown past T_final.
    """

    def __init__(self, e1, th1, ph1, d, t_final, slab):
        k = e1.size
        self.k = k
        self.t_final = t_final
        self.t0 = np.full(k, np.nan)
        self.grown = np.zeros(k)
        self.times = [[] for _ in range(k)]
        self.nej = [[] for _ in range(k)]
        self.idle: dict[int, tuple[float, int]] = {}  # started roots with no known next event: (t0, next index)
        # grains launched but not flown: root, launch time, ejection state (times relative to the root)
        self.u = (np.arange(k), np.zeros(k), e1, th1, ph1, d)
        # grains flown, not yet impacted: root, impact time, impact state, diameter
        self.p = (np.empty(0, np.int64), np.empty(0), np.empty(0), np.empty(0), np.empty(0), np.empty(0))
        # impacts computed beyond their root's grown time (kept back so that the streams stay sorted)
        self.staged = (np.empty(0, np.int64), np.empty(0), np.empty(0, np.int64))
        self.done = k == 0
        self.flights = 0
        self.slab = slab
        self.n_started = 0

    def start(self, j: int, t0: float) -> float:
        """Launch root j at the absolute time t0; returns the time up to which its stream is complete."""
        self.t0[j] = t0
        self.n_started = j + 1
        return math.inf if self.done else t0 + self.grown[j]

    @property
    def valid_until(self) -> float:
        """Absolute time up to which every started root's stream is complete [s]."""
        if self.done or self.n_started == 0:
            return math.inf
        s = self.n_started
        return float(np.min(self.t0[:s] + self.grown[:s]))

    def grow(self, need, t_next, min_life, model, impact, ustar, z0, rng, budget, target):
        """Extend the started roots' streams a slab past the absolute time ``need`` [s].

        ``t_next`` is the time of the pending fluid event (the earliest start
        of the next root), ``min_life`` = 1/f0 the shortest fluid lifetime.
        """
        k, s = self.k, self.n_started
        start = self.t0.copy()
        j = np.arange(s, k)
        start[s:] = t_next + (j - s) * min_life  # lower bounds of the starts to come
        horizon = np.maximum(self.t_final - start, 0.0)
        bound = np.minimum(horizon, np.maximum(self.grown, need - start + self.slab))
        ev_r, ev_t, ev_n = [self.staged[0]], [self.staged[1]], [self.staged[2]]
        root, tl, e1, th1, ph1, d = self.u
        p_root, p_t, p_e0, p_th0, p_ph0, p_d = self.p
        calls = 0
        while True:
            if root.size:
                if calls and calls + root.size > budget:
                    logger.debug("des: pool growth stopped at pool_budget = %d flights", budget)
                    break
                fl = trajectory_flights(model, e1, th1, ph1, d, ustar, z0)
                calls += root.size
                t_imp = tl + fl["t_impact"]
                keep = fl["landed"] & (t_imp <= horizon[root])  # a grain that never lands stays airborne
                p_root = np.concatenate([p_root, root[keep]])
                p_t = np.concatenate([p_t, t_imp[keep]])
                p_e0 = np.concatenate([p_e0, fl["e0"][keep]])
                p_th0 = np.concatenate([p_th0, fl["theta0"][keep]])
                p_ph0 = np.concatenate([p_ph0, fl["phi0"][keep]])
                p_d = np.concatenate([p_d, d[keep]])
                root = root[:0]
            sel = p_t <= bound[p_root]
            if not sel.any():
                break
            res = impact.impact(p_e0[sel], p_th0[sel], p_ph0[sel], rng, d0=p_d[sel])
            r_hit, t_hit = p_root[sel], p_t[sel]
            ev_r.append(r_hit)
            ev_t.append(t_hit)
            ev_n.append(res.n_ejected)
            root, tl = r_hit[res.parent], t_hit[res.parent]
            e1, th1, ph1, d = res.e1, res.theta1, res.phi1, res.d
            rest = ~sel
            p_root, p_t, p_e0, p_th0, p_ph0, p_d = (p_root[rest], p_t[rest], p_e0[rest], p_th0[rest],
                                                    p_ph0[rest], p_d[rest])
        grown = bound
        if root.size:  # stopped by the budget: a stream is complete up to its first unflown launch
            np.minimum.at(grown, root, tl)
        # what is left beyond a root's horizon is never needed: drop it
        keep = p_t <= horizon[p_root]
        self.p = tuple(a[keep] for a in (p_root, p_t, p_e0, p_th0, p_ph0, p_d))
        self.u = (root, tl, e1, th1, ph1, d)
        r = np.concatenate(ev_r)
        t = np.concatenate(ev_t)
        n = np.concatenate(ev_n)
        now = t <= grown[r]
        self.staged = (r[~now], t[~now], n[~now])
        r, t, n = r[now], t[now], n[now]
        order = np.lexsort((t, r))
        r, t, n = r[order], t[order], n[order]
        touched = []
        if r.size:
            cuts = np.flatnonzero(np.diff(r)) + 1
            starts = np.concatenate([[0], cuts])
            ends = np.concatenate([cuts, [r.size]])
            t_list, n_list = t.tolist(), n.tolist()
            for a, b, jj in zip(starts.tolist(), ends.tolist(), r[starts].tolist()):
                self.times[jj].extend(t_list[a:b])
                self.nej[jj].extend(n_list[a:b])
                touched.append(jj)
        self.grown = grown
        self.flights += calls
        if not root.size and not self.p[0].size and not self.staged[0].size:
            self.done = True
        if calls < target // 4:
            self.slab = min(2.0 * self.slab, _MAX_SLAB)
        elif calls > target:
            self.slab *= 0.5
        return touched


# --------------------------------------------------------------------------
# The event loop
# --------------------------------------------------------------------------

#: grain flights aimed at per growth of a pool (sets the adaptive time slab)
_GROW_TARGET = 100_000
#: first and largest time slab of a pool's growth [s]: how far ahead of the clock subtrees are grown
_FIRST_SLAB = 1.0
_MAX_SLAB = 1.0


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
    check_coverage(setup, trajectory_model)
    p = setup.des
    T = p.t_final
    cap = p.max_particles
    us, z0 = setup.flow.ustar, setup.flow.z0
    impact = setup.impact
    ent = setup.entrainment_model()
    # lifetimes 1/f_wind(N) of Eq. (3.7), tabulated as far as N goes
    life = lifetimes(ent, us, 0, min(cap + 2, 1024))
    f0 = setup.entrainment.f0
    min_life = 1.0 / f0
    budget = p.pool_budget
    grow_args = (min_life, trajectory_model, impact, us, z0, rng, budget, min(_GROW_TARGET, budget))

    times: list[float] = []
    codes: list[int] = []  # N_ej of an impact, -1 for a fluid event
    append_t = times.append
    append_c = codes.append
    heap: list = []
    push, replace, pop = heapq.heappush, heapq.heapreplace, heapq.heappop
    seq = 0
    pools: list[_Pool] = []  # pools not yet fully grown
    cur = {"pool": None, "next": 0, "flights": 0}

    def new_pool(t_now, n_now, n_simultaneous):
        # how many roots the rest of the run may need (expected fluid events, with margin)
        rate = f0 * math.exp(-n_now / setup.entrainment.n_inf)
        k = int(min(p.pool_roots, max(16, n_simultaneous, math.ceil(1.25 * rate * max(T - t_now, 0.0)) + 2)))
        lifted = ent.entrain(rng, k)
        pool = _Pool(lifted.e1, lifted.theta1, lifted.phi1, lifted.d, T, _FIRST_SLAB)
        cur["pool"], cur["next"] = pool, 0
        pools.append(pool)
        return pool

    def start_root(t0, n_now, n_simultaneous):
        # launch the next root grain at t0; returns the time up to which its stream is known
        nonlocal seq
        pool = cur["pool"]
        if pool is None or cur["next"] >= pool.k:
            pool = new_pool(t0, n_now, n_simultaneous)
        j = cur["next"]
        cur["next"] = j + 1
        valid = pool.start(j, t0)
        ts = pool.times[j]
        if ts:
            push(heap, [t0 + ts[0], seq, t0, ts, pool.nej[j], 0, pool, j])
            seq += 1
        elif not pool.done:
            pool.idle[j] = (t0, 0)
        return valid

    def grow_until(t, t_next):
        # one growth step (a slab past its current horizon) of every pool not complete up to t;
        # the loop then handles the events that became known before growing further
        nonlocal seq
        for pool in list(pools):
            v = pool.valid_until
            if v < t:
                touched = pool.grow(v, t_next, *grow_args)
                for j in touched:
                    if j in pool.idle:
                        t0, i = pool.idle.pop(j)
                        push(heap, [t0 + pool.times[j][i], seq, t0, pool.times[j], pool.nej[j], i, pool, j])
                        seq += 1
            if pool.done:
                pools.remove(pool)
                cur["flights"] += pool.flights
        return min((q.valid_until for q in pools), default=math.inf)

    N = p.n0
    t_fluid = life[N]
    check = math.inf
    # initial grains: roots at t = 0, drawn by the fluid rule (3.8)
    for i in range(p.n0):
        check = min(check, start_root(0.0, N, p.n0 - i))
    # queue entries, keyed on (absolute time, sequence number), mutated in place when re-queued:
    # impact: [t, seq, t0 of its root, the root's event times, its N_ej, index, pool, root]
    # fluid:  [t, seq, 0.0, None, None, 0, None, 0]
    push(heap, [t_fluid, seq, 0.0, None, None, 0, None, 0])
    seq += 1
    stop_reason = "t_final"
    max_events = p.max_events
    n_events = 0
    t_end = T
    while True:
        ev = heap[0]
        t = ev[0]
        if t > check:
            check = grow_until(min(t, T), t_fluid)
            continue
        if t > T:
            break
        ts = ev[3]
        if ts is not None:  # an impact
            i = ev[5]
            k = ev[4][i]
            N += k - 1
            append_t(t)
            append_c(k)
            i += 1
            if i < len(ts):
                ev[0] = ev[2] + ts[i]
                ev[1] = seq
                ev[5] = i
                seq += 1
                replace(heap, ev)
            else:
                pop(heap)
                pool = ev[6]
                if not pool.done:
                    pool.idle[ev[7]] = (ev[2], i)
        else:
            N += 1
            append_t(t)
            append_c(-1)
            if N >= len(life):
                life += lifetimes(ent, us, len(life), min(cap + 2, 2 * N))
            t_fluid = t + life[N]
            ev[0] = t_fluid
            ev[1] = seq
            seq += 1
            replace(heap, ev)
            v = start_root(t, N, 1)
            if v < check:
                check = v
        n_events += 1
        if N >= cap:
            stop_reason = "particle_cap"
            t_end = t
            break
        if n_events >= max_events:
            stop_reason = "event_cap"
            t_end = t
            break
    flights = cur["flights"] + sum(q.flights for q in pools)
    if stop_reason != "t_final":
        logger.warning("des %s: stopped at t = %.4g s (%s, N = %d): no steady state", setup.name, t_end,
                       stop_reason, N)
    return des_dataset(setup, np.asarray(times, float), np.asarray(codes, np.int64), stop_reason, t_end,
                        flights, record_events)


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
