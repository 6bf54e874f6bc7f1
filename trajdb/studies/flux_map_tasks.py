"""The tasks of the flux map (:mod:`trajdb.studies.flux_map`): what one worker runs, and what it reports back.

* :func:`alg1_task`: one Algorithm 1 run (kept as a summary under a digest of its setup and seed);
* :func:`cell_task`: one cell's family (from an Algorithm 1 shape) and its DES with feedback;
* :func:`chain_task`: the cells of one grain size along u*, each shape iterated on its own DES
  (:func:`trajdb.studies.family_shape.self_consistent_family`).

Every task reports its own timeline (``timing``: the worker's process id, start and end as seconds of the
epoch, and the CPU-seconds of the worker process during it), so that a map can say where its workers' time went.

The Monte Carlo standard error of a steady run's window mean comes from batch means
(:func:`trajdb.studies.flux.batch_mean_se`): the window is cut into :data:`N_BATCHES` consecutive batches and
the standard error is
the standard deviation of their means over sqrt(batches); batches longer than the correlation time of the
series make it the error of the mean, shorter ones make it too small.  Measured (Algorithm 1, seed 0, u* = 0.5
m/s, the 3 s window of the preset): 350 um on the preset's box, relative error 1.39 / 1.02 / 0.89 / 0.71 / 0.44 %
with 3 / 5 / 10 / 20 / 60 batches; 150 um on the held-out box narrowed to (150 / 350)^3 of its width, 0.98 / 1.13 /
1.25 / 1.00 / 0.74 %: at 10 batches (0.3 s each) the error may be understated by up to ~1.5x where the flux
has slow swings.  Algorithm 1 has the series of its total flux per step (``flux_total``);
the DES has only N at its slab ends, so its Q's error is taken as Q times the relative error of mean N (the
DES's Q is its window's hops, ~proportional to N).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from trajdb.io import atomic_path
from trajdb.studies.flux import N_BATCHES, batch_mean_se, run_once  # noqa: F401 (their home)

__all__ = ["alg1_task", "cell_task", "chain_task", "batch_mean_se", "N_BATCHES", "ALG1_KEEP"]

#: What an Algorithm 1 run of the map keeps (and its cache file holds).
ALG1_KEEP = ("Q", "Q_se", "n_airborne", "n_airborne_se", "ustar_surface", "steady_state", "stop_reason",
             "wall_time", "level", "tau_p")


class _Clock:
    """Start and end [s of the epoch], CPU-seconds of this process (numba threads included), process id."""

    def __init__(self):
        self.t0, self.c0 = time.time(), time.process_time()

    def timing(self) -> dict:
        return {"pid": os.getpid(), "t0": self.t0, "t1": time.time(), "cpu": time.process_time() - self.c0}


def alg1_task(config, overrides, seed, cache_file):
    """The summary of one Algorithm 1 run (read back from ``cache_file`` when a run of this setup and seed is
    kept there; written there otherwise)."""
    clock = _Clock()
    cache_file = Path(cache_file)
    if cache_file.is_file():
        try:
            with np.load(cache_file, allow_pickle=False) as z:
                out = {k: (str(z[k]) if k == "stop_reason" else z[k] if z[k].ndim else float(z[k]))
                       for k in ALG1_KEEP}
            out["reused"] = 1
            out["timing"] = clock.timing()
            return out
        except (OSError, ValueError, KeyError):
            pass  # damaged (or from before the errors were kept): run again
    s = run_once(config, overrides, seed)
    out = {k: s[k] for k in ALG1_KEEP}
    tmp = atomic_path(cache_file)
    try:
        with open(tmp, "wb") as f:  # a file object: savez adds no suffix
            np.savez(f, **{k: np.asarray(v) for k, v in out.items()})
        os.replace(tmp, cache_file)
    finally:
        if tmp.exists():
            tmp.unlink()
    out["reused"] = 0
    out["timing"] = clock.timing()
    return out


def _des_summary(ds) -> dict:
    """The numbers of a DES with feedback that the map keeps, and its Q's batch-mean error (from N)."""
    a = ds.attrs
    win = (ds.time.values >= a["t_transient"] - 1e-12) & np.isfinite(ds.N.values)
    n = ds.N.values[win]
    rel = batch_mean_se(n) / n.mean() if n.size and n.mean() > 0 else float("nan")
    return {"Q": float(a["Q"]), "Q_se": float(a["Q"]) * rel, "mean_N": float(a["mean_N"]),
            "ustar_surface": float(a["ustar_surface"]), "steady_state": int(a["steady_state"]),
            "stop_reason": str(a["stop_reason"]), "n_impacts": int(a["n_impacts"]),
            "wall_des": float(a["wall_time_s"])}


def cell_task(config, overrides, ustar, family_doc, folder, axes, rtol, seed_key, des_times):
    """Build (or reuse) the cell's family, run the DES with feedback on it; a summary."""
    from trajdb.family import WindFamily, family_lookup
    from trajdb.simulate.des_feedback import simulate_des_feedback
    from trajdb.studies.lookup_feedback import des_setup_from_saltation

    clock = _Clock()
    folder = Path(folder)
    t = time.perf_counter()
    lookup, reused = family_lookup(WindFamily.from_json(family_doc), folder, axes, rtol=rtol)
    wall_family = time.perf_counter() - t
    setup = des_setup_from_saltation(config, ustar=ustar, family_folder=folder, overrides=overrides,
                                     t_final=des_times[0], t_transient=des_times[1])
    ds = simulate_des_feedback(setup, lookup, np.random.default_rng(list(seed_key)))
    return {**_des_summary(ds), "wall_family": wall_family, "family_reused": int(reused), "timing": clock.timing()}


def chain_task(config, overrides, ustars, root, axes, rtol, state_step, seed, i, order=None, max_hops=None):
    """``shape = "des"``: the cells of one d (index ``i``) along u*, from the highest down (or in ``order``, a
    list of u* indices), each cell's shape iterated to self-consistency on its own DES, starting from the
    converged shape of the cell before it (the first cell: the closed-form start, with the coarse stage);
    ``max_hops``: the launches flown for each next shape at most (default
    :data:`trajdb.studies.family_shape.MAX_HOPS`); {j: summary}."""
    from trajdb.studies.family_shape import MAX_COARSE, MAX_HOPS, self_consistent_family

    out, start = {}, None
    for j in (sorted(range(len(ustars)), key=lambda k: -ustars[k]) if order is None else order):
        clock = _Clock()
        t = time.perf_counter()
        folder, ds, hist = self_consistent_family(config, ustars[j], root, overrides=overrides, seed=int(seed),
                                                  axes=axes, rtol=rtol, state_step=state_step, start=start,
                                                  max_coarse=MAX_COARSE if start is None else 0,
                                                  des_seed=[int(seed), i, j],
                                                  max_hops=MAX_HOPS if max_hops is None else int(max_hops))
        s = _des_summary(ds)
        out[j] = {**s, "wall_family": time.perf_counter() - t - s["wall_des"],
                  "family_reused": int(all(h["family_reused"] for h in hist)), "folder": str(folder),
                  "shape_iterations": len(hist), "shape_converged": int(hist[-1]["converged"]),
                  **{f"wall_shape_{k}": float(sum(h[f"wall_{k}"] for h in hist)) for k in ("family", "des", "flights")}}
        if not hist[-1]["no_saltation"]:
            start = np.asarray(json.loads((folder / "family.json").read_text())["shape"])
        out[j]["timing"] = clock.timing()
    return out
