"""The event log of Algorithm 3 (discrete events) and what is computed from it.

Each event is an impact (its N_ej leaving grains, the rebound included) or a
fluid entrainment; from the log come N(t), the statistics of Table 5.4 and
the balance of Eq. (5.1) (:func:`des_summary`), the output Dataset
(:func:`des_dataset`) and the stack of several seeds (:func:`combine_des`).
Shared by the batched engine (:mod:`trajdb.simulate.des`) and the
one-event-at-a-time reference (:mod:`trajdb.simulate.des_reference`).
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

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


def event_columns(codes):
    fluid = codes < 0
    n_in = np.where(fluid, 1, np.maximum(codes - 1, 0))
    n_out = np.where(fluid, 0, (codes == 0).astype(np.int64))
    kind = np.where(fluid, EVENT_FLUID, EVENT_IMPACT).astype(np.int8)
    return kind, n_in.astype(np.int64), n_out.astype(np.int64)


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
    sel = (times >= t_transient) & (times <= t_end)
    inputs = sel & (n_in > 0)
    n_inputs = int(inputs.sum())
    f_in = n_inputs / width
    N_in = float(n_in[inputs].sum() / n_inputs) if n_inputs else nan
    f_out = float(n_out[sel].sum()) / width
    # time average of the piecewise-constant N(t)
    i0 = int(np.searchsorted(times, t_transient, side="left"))
    N_start = float(N_after[i0 - 1]) if i0 > 0 else float(n0)
    t_sel = times[sel]
    N_sel = N_after[sel]
    edges = np.concatenate([[t_transient], t_sel, [t_end]])
    levels = np.concatenate([[N_start], N_sel])
    mean_N = float(np.sum(levels * np.diff(edges)) / width)
    balance = N_in * f_in if n_inputs else 0.0
    imbalance = (balance - f_out) / f_out if f_out > 0 else nan
    steady = int(bool(reached_t_final) and f_out > 0 and abs(imbalance) <= tolerance)
    return {"mean_N": mean_N, "N_in": N_in, "f_in": f_in, "f_out": f_out, "balance": balance,
            "imbalance": imbalance, "steady_state": steady}


def des_dataset(setup, times, codes, stop_reason, t_end, flights, record_events) -> xr.Dataset:
    p = setup.des
    kind, n_in, n_out = event_columns(codes)
    N_after = p.n0 + np.cumsum(n_in - n_out)
    n_grid = int(math.floor(p.t_final / p.record_dt + 1e-9)) + 1
    tgrid = np.arange(n_grid) * p.record_dt
    idx = np.searchsorted(times, tgrid, side="right")
    N_grid = np.where(idx > 0, N_after[np.maximum(idx - 1, 0)] if N_after.size else p.n0, p.n0).astype(float)
    N_grid[tgrid > t_end] = np.nan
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
    ds = xr.Dataset(data, coords={"time": ("time", tgrid, {"units": "s", "long_name": "time"})})
    ds.attrs.update({"algorithm": "discrete-event simulation (Algorithm 3 of the reference thesis)",
                     **summ, "stop_reason": stop_reason, "t_end": float(t_end), "t_transient": p.t_transient,
                     "n_events": int(times.size), "n_impacts": int((kind == EVENT_IMPACT).sum()),
                     "n_fluid": int((kind == EVENT_FLUID).sum()),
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
