"""The event log of Algorithm 3 (discrete events) and what is computed from it.

Each event is an impact (its N_ej leaving grains, the rebound included) or a
fluid entrainment; from the log come N(t), the statistics of Table 5.4 and
the balance of Eq. (5.1) (:func:`des_summary`), the output Dataset
(:func:`des_dataset`) and the stack of several seeds (:func:`combine_des`).
Shared by the batched engine (:mod:`trajdb.simulate.des`) and the
one-event-at-a-time reference (:mod:`trajdb.simulate.des_reference`).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import xarray as xr

from trajdb._jit import jit

__all__ = ["EVENT_IMPACT", "EVENT_FLUID", "lifetimes", "event_columns", "des_summary", "des_dataset",
           "combine_des"]

#: event kinds in the event log
EVENT_IMPACT = 0
EVENT_FLUID = 1

_SUMMARY_KEYS = ("mean_N", "N_in", "f_in", "f_out", "balance", "imbalance", "steady_state")
_SUMMARY_ATTRS = {
    "mean_N": ("1", "time-averaged number of grains after the transient"),
    "N_in": ("1", "mean number of grains entering per input event"),
    "f_in": ("Hz", "frequency of input events (fluid entrainment or impact ejecting >= 1 new grain)"),
    "f_out": ("Hz", "frequency of output events (impact with no grain leaving)"),
    "balance": ("Hz", "N_in * f_in, the input side of Eq. (5.1)"),
    "imbalance": ("1", "(N_in f_in - f_out) / f_out"),
    "steady_state": ("1", "1 if the run reached T_final and Eq. (5.1) holds within steady_tolerance"),
}


def lifetimes(ent, ustar, lo, hi) -> list:
    """1 / f_wind(N) [s] of Eq. (3.7) for N = lo .. hi - 1 (inf where f_wind underflows or is 0)."""
    with np.errstate(over="ignore"):
        return ent.lifetime(np.arange(lo, hi, dtype=float), ustar=ustar).tolist()


@jit
def _columns(codes, n0):
    """(kind, n_in, n_out, N just after each event, number of fluid events) of the event codes (-1: a fluid
    event, else the impact's N_ej), N starting at n0."""
    m = codes.size
    kind = np.empty(m, np.int8)
    n_in = np.empty(m, np.int64)
    n_out = np.empty(m, np.int64)
    n_after = np.empty(m, np.int64)
    n = n0
    n_fluid = 0
    for i in range(m):
        c = codes[i]
        if c < 0:
            kind[i] = EVENT_FLUID
            a = 1
            b = 0
            n_fluid += 1
        else:
            kind[i] = EVENT_IMPACT
            a = c - 1 if c > 1 else 0
            b = 1 if c == 0 else 0
        n_in[i] = a
        n_out[i] = b
        n += a - b
        n_after[i] = n
    return kind, n_in, n_out, n_after, n_fluid


@jit
def _sampled_n(times, n_after, n0, tgrid, t_end):
    """N after the last event at or before each time of ``tgrid`` (``times`` non-decreasing; n0 before the
    first), NaN past t_end."""
    out = np.empty(tgrid.size)
    j = 0
    m = times.size
    for g in range(tgrid.size):
        tg = tgrid[g]
        while j < m and times[j] <= tg:
            j += 1
        out[g] = float(n_after[j - 1]) if j > 0 else float(n0)
        if tg > t_end:
            out[g] = np.nan
    return out


@jit
def _window(times, n_in, n_out, n_after, n0, t_transient, t_end):
    """Over the events in [t_transient, t_end] (``times`` non-decreasing): (input events, grains they bring,
    output events, the terms N dt of the time average of N(t) from t_transient to t_end, in order)."""
    i0 = np.searchsorted(times, t_transient)
    n_start = float(n_after[i0 - 1]) if i0 > 0 else float(n0)
    m = times.size
    n_sel = 0
    for i in range(m):
        if times[i] >= t_transient and times[i] <= t_end:
            n_sel += 1
    terms = np.empty(n_sel + 1)
    n_inputs = 0
    grains = 0
    outputs = 0
    level = n_start
    last = t_transient
    k = 0
    for i in range(m):
        t = times[i]
        if t >= t_transient and t <= t_end:
            if n_in[i] > 0:
                n_inputs += 1
                grains += n_in[i]
            outputs += n_out[i]
            terms[k] = level * (t - last)
            k += 1
            level = float(n_after[i])
            last = t
    terms[k] = level * (t_end - last)
    return n_inputs, grains, outputs, terms


def event_columns(codes):
    """(kind, n_in, n_out) of the event codes (-1: a fluid event, else the impact's N_ej)."""
    kind, n_in, n_out, _, _ = _columns(np.asarray(codes, np.int64), 0)
    return kind, n_in, n_out


def des_summary(times, kind, n_in, n_out, N_after, n0: int, t_transient: float, t_end: float,
                reached_t_final: bool, tolerance: float) -> dict[str, float]:
    """Statistics of Table 5.4 and the balance of Eq. (5.1) over [t_transient, t_end].

    Parameters
    ----------
    times : array [s]
        Event times, non-decreasing.
    kind, n_in, n_out : arrays [1]
        Event kind (:data:`EVENT_IMPACT`, :data:`EVENT_FLUID`), grains in, grains out.
    N_after : array [1]
        N just after each event.
    n0 : int
        N before the first event.
    t_transient, t_end : float [s]
        The window.
    reached_t_final : bool
        False after an early stop (particle or event cap): never steady.
    tolerance : float [1]
        Relative tolerance of the balance for the steady-state verdict.

    Returns
    -------
    dict
        mean_N, N_in, f_in [Hz], f_out [Hz], balance = N_in f_in [Hz],
        imbalance = (N_in f_in - f_out) / f_out, steady_state (1 or 0).

    Notes
    -----
    The reading of §5.4: an *input event* is an event that brings "at least a
    new particle" into the system -- a fluid entrainment (one grain, "fixed to
    one") or an impact whose ejecta (the rebound not counted: it was already
    in the system) are at least one; N_in is the mean number of grains such an
    event brings.  A measurement compared the alternatives for the standard row of
    Table 5.4 (60 seeds, lookup): trajdb 1.783 +- 0.004 against the thesis's
    single run 1.838.  The thesis's own integrator (Newmark, dt = 5e-4 s,
    stop at the first z <= 0) moves N_in by +0.007 at most; counting
    rebounds, or every impact, or dropping fluid grains breaks the balance of
    Eq. (5.1) by 10-90 %; the Ejection Model 2 variants the text allows leave
    N_in unchanged or lower it; the statistics window and N0 change it by
    <= 0.003.  N_in is a property of one fluid grain's family tree (it does
    not depend on f0, N_inf or the flight times): the seven thesis rows that
    share the standard tree give 1.792-1.861, 1.819 +- 0.007 weighted, so the
    offset is about +0.035 (2 %), and two of those rows agree with trajdb to
    0.3 %.  Only readings outside the text (nu_air = 3e-5, kappa = 0.38,
    fluid angles from the horizontal) reach the thesis's N_in, and they move
    f_in and f_out by 7-20 %.  trajdb keeps the text's reading; the tests pin
    it (``tests/test_des.py``: fluid events bring one grain, impacts their
    ejecta without the rebound).
    """
    width = t_end - t_transient
    nan = float("nan")
    if not width > 0:
        return {"mean_N": nan, "N_in": nan, "f_in": nan, "f_out": nan, "balance": nan, "imbalance": nan,
                "steady_state": 0}
    n_inputs, grains, outputs, terms = _window(np.asarray(times, float), np.asarray(n_in, np.int64),
                                               np.asarray(n_out, np.int64), np.asarray(N_after, np.int64),
                                               int(n0), float(t_transient), float(t_end))
    f_in = n_inputs / width
    N_in = float(np.int64(grains) / n_inputs) if n_inputs else nan
    f_out = float(outputs) / width
    # time average of the piecewise-constant N(t): numpy's sum of its terms N dt
    mean_N = float(np.sum(terms) / width)
    balance = N_in * f_in if n_inputs else 0.0
    imbalance = (balance - f_out) / f_out if f_out > 0 else nan
    steady = int(bool(reached_t_final) and f_out > 0 and abs(imbalance) <= tolerance)
    return {"mean_N": mean_N, "N_in": N_in, "f_in": f_in, "f_out": f_out, "balance": balance,
            "imbalance": imbalance, "steady_state": steady}


def _dataset(data, dim, coord, coord_attrs) -> xr.Dataset:
    """``xr.Dataset(data, coords={dim: (dim, coord, coord_attrs)})``, the variables (``data``: name -> (dims,
    values, attrs)) and the coordinate's index made as that makes them, put together directly (xarray's
    ``Dataset._construct_direct``, without the merge and alignment of variables that cannot conflict: a
    quarter of the time, most of a short run's fixed cost); the constructor where that is missing."""
    direct = getattr(xr.Dataset, "_construct_direct", None)
    if direct is None:  # pragma: no cover - an xarray without it
        return xr.Dataset(data, coords={dim: (dim, coord, coord_attrs)})
    return _direct(direct, data, *_coordinate(dim, coord, coord_attrs))


def _coordinate(dim, coord, coord_attrs):
    """The index coordinate ``dim`` of ``coord`` (its variable, its index), as ``xr.Dataset`` makes them."""
    from xarray.indexes import PandasIndex

    c = xr.Variable(dim, coord, coord_attrs)
    index = PandasIndex.from_variables({dim: c}, options={})
    return dim, index.create_variables({dim: c})[dim], index


def _direct(direct, data, dim, cvar, index) -> xr.Dataset:
    """The Dataset of ``data`` (name -> (dims, numpy array or scalar, attrs)) on the index coordinate ``dim``
    (its variable ``cvar`` and ``index``, shared as a shallow copy shares them: the pandas index, read
    only; the variable's attributes are this Dataset's own)."""
    variables = {k: xr.Variable(d, np.asarray(v), dict(a), fastpath=True) for k, (d, v, a) in data.items()}
    variables[dim] = cvar.copy(deep=False)
    return direct(variables, {dim}, None, None, {dim: index._copy(deep=False)})


@functools.lru_cache(maxsize=8)
def _time_coordinate(n_grid, record_dt):
    """The ``time`` coordinate of N(t) (0, record_dt, ..., (n_grid - 1) record_dt), made once per grid."""
    return _coordinate("time", np.arange(n_grid) * record_dt, _TIME_ATTRS)


_TIME_ATTRS = {"units": "s", "long_name": "time"}


def des_dataset(setup, times, codes, stop_reason, t_end, flights, record_events) -> xr.Dataset:
    p = setup.des
    kind, n_in, n_out, N_after, n_fluid = _columns(np.asarray(codes, np.int64), int(p.n0))
    n_grid = int(math.floor(p.t_final / p.record_dt + 1e-9)) + 1
    tgrid = np.arange(n_grid) * p.record_dt
    N_grid = _sampled_n(times, N_after, int(p.n0), tgrid, float(t_end))
    summ = des_summary(times, kind, n_in, n_out, N_after, p.n0, p.t_transient, t_end,
                       stop_reason == "t_final", p.steady_tolerance)
    data = {"N": ("time", N_grid, {"units": "1", "long_name": "number of grains N(t)"})}
    if record_events:
        data.update({
            "event_time": ("event", times, {"units": "s", "long_name": "time of the event"}),
            "event_kind": ("event", kind, {"units": "1", "long_name": "kind of event",
                                           "flag_values": np.array([EVENT_IMPACT, EVENT_FLUID], np.int8),
                                           "flag_meanings": "impact fluid_entrainment"}),
            "event_n_in": ("event", n_in.astype(np.int32),
                           {"units": "1", "long_name": "grains entering the system at the event"}),
            "event_n_out": ("event", n_out.astype(np.int8),
                            {"units": "1", "long_name": "grains leaving the system at the event"}),
            "event_N": ("event", N_after.astype(np.int64), {"units": "1", "long_name": "N just after the event"}),
        })
    for k in _SUMMARY_KEYS:  # the summary as 0-d variables with units (CF), and as global attributes
        u, ln = _SUMMARY_ATTRS[k]
        data[k] = ((), np.int32(summ[k]) if k == "steady_state" else np.float64(summ[k]),
                   {"units": u, "long_name": ln})
    direct = getattr(xr.Dataset, "_construct_direct", None)
    if direct is None:  # pragma: no cover - an xarray without it
        ds = _dataset(data, "time", tgrid, _TIME_ATTRS)
    else:
        ds = _direct(direct, data, *_time_coordinate(n_grid, float(p.record_dt)))
    ds.attrs.update({"algorithm": "discrete-event simulation (Algorithm 3 of the reference thesis)",
                     **summ, "stop_reason": stop_reason, "t_end": float(t_end), "t_transient": p.t_transient,
                     "n_events": int(times.size), "n_impacts": int(times.size - n_fluid),
                     "n_fluid": int(n_fluid),
                     "N_final": int(N_after[-1]) if N_after.size else p.n0, "flights": int(flights)})
    return ds


def combine_des(runs) -> xr.Dataset:
    """Stack single-seed runs: ``N`` over (seed, time), the summary per seed as variables, the
    event logs concatenated with ``event_seed``; global summary attributes are means over seeds
    (``steady_state`` = 1 only if every seed is steady)."""
    runs = list(runs)
    if len(runs) == 1:
        return runs[0]
    data = {"N": (("seed", "time"), np.stack([r.N.values for r in runs]), dict(runs[0].N.attrs))}
    for k in _SUMMARY_KEYS:
        u, ln = _SUMMARY_ATTRS[k]
        data[k] = ("seed", np.array([r.attrs[k] for r in runs], float), {"units": u, "long_name": ln})
    data["stop_reason"] = ("seed", np.array([r.attrs["stop_reason"] for r in runs]),
                           {"long_name": "why the run stopped"})
    data["t_end"] = ("seed", np.array([r.attrs["t_end"] for r in runs]), {"units": "s", "long_name": "end time"})
    ev_vars = [k for k in runs[0].data_vars if runs[0][k].dims == ("event",)]
    for k in ev_vars:
        data[k] = ("event", np.concatenate([r[k].values for r in runs]), dict(runs[0][k].attrs))
    if ev_vars:
        data["event_seed"] = ("event", np.concatenate([np.full(r.sizes["event"], i, np.int32)
                                                       for i, r in enumerate(runs)]),
                              {"units": "1", "long_name": "index of the seed of the event"})
    ds = xr.Dataset(data, coords={"time": runs[0].time,
                                  "seed": ("seed", np.arange(len(runs)), {"units": "1", "long_name": "seed index"})})
    ds.attrs["algorithm"] = runs[0].attrs["algorithm"]
    for k in ("mean_N", "N_in", "f_in", "f_out", "balance", "imbalance"):
        v = ds[k].values
        ds.attrs[k] = float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
        ds.attrs[f"{k}_se"] = (float(np.nanstd(v, ddof=1) / math.sqrt(np.isfinite(v).sum()))
                               if np.isfinite(v).sum() > 1 else float("nan"))
    ds.attrs["steady_state"] = int(all(r.attrs["steady_state"] == 1 for r in runs))
    ds.attrs["n_steady"] = int(sum(r.attrs["steady_state"] == 1 for r in runs))
    ds.attrs["t_transient"] = runs[0].attrs["t_transient"]
    for k in ("n_events", "flights"):
        ds.attrs[k] = int(sum(r.attrs[k] for r in runs))
    return ds
