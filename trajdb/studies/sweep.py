"""Sweeps as tasks: every (case, seed) of a sweep file is one task, on a dask scheduler or here.

:func:`run_sweep` takes a sweep (``pipelines/sweeps*/``: cases as overrides of
a base setup, :mod:`trajdb.setup.sweeps`) of any simulator — genealogy
(Algorithm 2), discrete-event (Algorithm 3) or Algorithm 1 — and runs each
(case, seed) as one task through :func:`trajdb.cluster.make_runner`:
``"synchronous"`` (here, one after another), ``"threads"``, ``"processes"``
(a local cluster) or a ``tcp://`` address.  Results are the same whatever
the scheduler and the number of workers: run i of a case uses
``SeedSequence(root_seed).spawn(seeds)[i]`` (genealogy, DES; the seeds of
``trajdb genealogy``/``des``) or the integer seed ``root_seed + i``
(Algorithm 1, as ``trajdb saltation --seeds``), and the runs of a case are
combined in seed order (the data of a run read back from its part file on a
rerun are those of the run, to the bit).

With ``out`` the finished runs are kept in ``<out>.parts/``: a killed or
interrupted sweep run again recomputes only the missing (case, seed) runs.
The gathered file has a ``case`` dimension: each case's combined run (its
per-seed variables and time series; ragged event, grain and flight logs
left out — ``per_run`` keeps whole per-case files) plus the summary of every
case (means over seeds) as ``case`` variables.

The trajectory model (the lookup on a database) is built once per worker
process and kept (:func:`_worker_model`), not once per task.
"""

from __future__ import annotations

import json
import logging
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import xarray as xr

from trajdb.cluster import interrupt_flag, make_runner
from trajdb.io import check_output_path, prepare_parts_folder, write_netcdf

__all__ = ["run_sweep", "SweepResult", "SUMMARY_UNITS"]

log = logging.getLogger(__name__)

#: Summary numbers of each algorithm's runs (global attributes of a run), with units and long names.
SUMMARY_UNITS: dict[str, dict[str, tuple[str, str]]] = {}


def _summary_units(algorithm: str) -> dict[str, tuple[str, str]]:
    if not SUMMARY_UNITS:
        from trajdb.simulate.des_events import _SUMMARY_ATTRS

        SUMMARY_UNITS["des"] = dict(_SUMMARY_ATTRS)
        SUMMARY_UNITS["saltation"] = {"Q": ("kg m-1 s-1", "total horizontal mass flux Q"),
                                      "saltation_height": ("m", "height below which half of Q flows"),
                                      "steady_state": ("1", "1 if the run reached a steady state"),
                                      "particle_steps": ("1", "grain-steps computed")}
        SUMMARY_UNITS["genealogy"] = {}
    return SUMMARY_UNITS[algorithm]


# --------------------------------------------------------------------------
# The task (runs on a worker)
# --------------------------------------------------------------------------

_MODELS: dict[str, Any] = {}


def _worker_model(model_spec):
    """The trajectory model of ``model_spec`` (TrajectoryConfig, database, physics), built once per process."""
    if model_spec is None:
        return None
    key = repr(model_spec)
    model = _MODELS.get(key)
    if model is None:
        from trajdb.setup import trajectory_model

        cfg, database, physics = model_spec
        model = _MODELS[key] = trajectory_model(cfg, database=database, physics=physics)
    return model


def _run_task(algorithm: str, setup, seed, model, model_spec, record: bool):
    """One run of one case: the Dataset of a single seed."""
    if algorithm == "saltation":
        from trajdb.simulate.saltation.runner import simulate_saltation

        return simulate_saltation(setup, None, np.random.default_rng(int(seed)), seed=int(seed))
    model = model if model is not None else _worker_model(model_spec)
    rng = np.random.default_rng(seed)
    if algorithm == "des":
        from trajdb.simulate.des import simulate_des

        return simulate_des(setup, model, rng, record_events=record)
    from trajdb.simulate.genealogy import simulate_genealogy

    return simulate_genealogy(setup, model, rng, record_grains=record)


# --------------------------------------------------------------------------
# Gathering
# --------------------------------------------------------------------------

def _combine(algorithm: str, runs: list[xr.Dataset]) -> xr.Dataset:
    if algorithm == "des":
        from trajdb.simulate.des_events import combine_des as combine
    elif algorithm == "genealogy":
        from trajdb.simulate.genealogy import combine_genealogies as combine
    else:
        from trajdb.simulate.saltation.runner import combine_saltation as combine
    return combine(runs)


def _gather(algorithm: str, sweep, cases: list[xr.Dataset]) -> xr.Dataset:
    """The cases stacked along ``case``: shared variables (ragged logs dropped) and the summaries."""
    # dimensions without a coordinate whose length differs between cases (event, grain, flight logs)
    ragged = set()
    for dim in set().union(*(c.dims for c in cases)):
        sizes = {c.sizes.get(dim) for c in cases}
        if dim not in cases[0].coords and len(sizes) > 1 or dim in ("event", "grain", "flight"):
            ragged.add(dim)
    # cell bounds (z_bounds of Algorithm 1) are the same for every case and seed: kept once
    bounds = {b for v in cases[0].variables.values() for b in (v.attrs.get("bounds"), v.encoding.get("bounds"))
              if b in cases[0].variables}
    trimmed = []
    for c in cases:
        drop = [k for k, v in c.variables.items() if ragged & set(v.dims) or k in bounds]
        t = c.drop_vars(drop)
        drop0 = [k for k, v in t.data_vars.items() if v.dims == () and k in _summary_units(algorithm)]
        trimmed.append(t.drop_vars(drop0))
    ds = xr.concat(trimmed, dim="case", join="outer", data_vars="all", coords="different", compat="equals",
                   combine_attrs="override")  # variables keep their units; the run's global attributes go below
    ds.attrs = {}
    for b in bounds:
        v = cases[0][b]
        ds[b] = v.isel({d: 0 for d in v.dims if d == "seed"}, drop=True)
    labels, panels, sets = [], [], []
    for panel, case, _ in sweep.setups():
        labels.append(case.label)
        panels.append(panel.id)
        sets.append(json.dumps(case.overrides, sort_keys=True))
    ds = ds.assign_coords(case=("case", np.arange(len(cases), dtype=np.int32),
                                {"units": "1", "long_name": "index of the case in the sweep file"}))
    ds["case_label"] = ("case", np.array(labels, dtype=object), {"long_name": "label of the case"})
    ds["case_panel"] = ("case", np.array(panels, dtype=object), {"long_name": "panel of the case"})
    ds["case_overrides"] = ("case", np.array(sets, dtype=object),
                            {"long_name": "overrides of the base setup (JSON)"})
    for k, (units, long_name) in _summary_units(algorithm).items():
        if all(k in c.attrs for c in cases):
            ds[f"{k}_mean"] = ("case", np.array([float(c.attrs[k]) for c in cases]),
                               {"units": units, "long_name": f"{long_name} (mean over seeds)"})
    return ds


@dataclass
class SweepResult:
    """What :func:`run_sweep` returns: the gathered Dataset and each case's combined runs."""

    dataset: xr.Dataset
    cases: list[tuple[str, xr.Dataset]]  # (label, combined Dataset) in sweep order
    sweep: Any
    wall_s: float
    n_tasks_run: int


# --------------------------------------------------------------------------
# Parts
# --------------------------------------------------------------------------

def _part(parts: Path, case: int, seed: int) -> Path:
    return parts / f"case{case:04d}_seed{seed:04d}.nc"


def _read_part(path: Path) -> xr.Dataset | None:
    try:
        with xr.open_dataset(path, engine="netcdf4") as p:
            return p.load()
    except Exception:  # noqa: BLE001 - truncated or foreign: recomputed
        return None


# --------------------------------------------------------------------------
# Run
# --------------------------------------------------------------------------

def run_sweep(sweep, *, seeds: int = 1, root_seed=None, out=None, per_run: bool = False, scheduler="synchronous",
              workers: int | None = None, database=None, trajectory_model=None,
              overrides: Mapping[str, Any] | None = None, keep_first: int = 0, progress: bool = True,
              overwrite: bool = False, worker_timeout: float | None = None, notify=None) -> SweepResult:
    """Run every case of ``sweep`` ``seeds`` times, one task per (case, seed); gather along ``case``.

    Parameters
    ----------
    sweep : path, preset name or Sweep
        E.g. ``"sweeps/fig5_22"`` (the DES of Fig. 5.22) or a loaded :class:`~trajdb.setup.Sweep`.
    seeds : int
        Runs per case.
    root_seed : int, optional
        Default :data:`trajdb.simulate.DEFAULT_ROOT_SEED` (genealogy, DES) or 0 (Algorithm 1).
    out : path, optional
        The gathered NetCDF file (``.nc``); its ``<out>.parts/`` keeps finished runs until the end,
        so a rerun resumes.  Refused if it exists, unless ``overwrite``.
    per_run : bool
        Also write each case's combined runs to ``<out stem>_case<i>.nc`` beside ``out``.
    scheduler, workers, worker_timeout
        As :func:`trajdb.cluster.make_runner`; default: one task after another here.
    database : path, optional
        The lookup's database (genealogy, DES), instead of the setup's ``trajectory.database``.
    trajectory_model : TrajectoryModel, optional
        A model object instead (sent to the workers with each task).
    overrides : mapping, optional
        Dotted-key overrides of every case.
    keep_first : int
        Keep the event log (DES) or the grains (genealogy) of the first ``keep_first`` seeds of each case.
    progress : bool
        A progress bar over cases.

    Returns
    -------
    SweepResult
    """
    from tqdm.auto import tqdm

    from trajdb.setup import check_coverage, load_sweep
    from trajdb.simulate.common import DEFAULT_ROOT_SEED, seed_sequences

    t0 = time.perf_counter()
    sw = sweep if not isinstance(sweep, (str, Path)) else load_sweep(sweep, overrides)
    if overrides and not isinstance(sweep, (str, Path)):
        sw = load_sweep(sw.source, {**sw.overrides, **dict(overrides)})
    algorithm = sw.base.algorithm
    if algorithm not in ("des", "genealogy", "saltation"):
        raise ValueError(f"sweep {sw.name}: algorithm {algorithm!r} of its base setup cannot be swept; "
                         "allowed: des, genealogy, saltation")
    seeds = int(seeds)
    if seeds < 1:
        raise ValueError(f"seeds = {seeds} must be >= 1")
    notify = notify or (lambda msg: print(f"trajdb: {msg}", file=sys.stderr, flush=True))
    if out is not None:
        out = check_output_path(out, "out", (".nc",), overwrite=overwrite)
    cases = [s for _, _, s in sw.setups()]
    if algorithm == "saltation":
        root = 0 if root_seed is None else int(root_seed)
        seed_list = [root + i for i in range(seeds)]
    else:
        root = DEFAULT_ROOT_SEED if root_seed is None else root_seed
        seed_list = seed_sequences(root, seeds)
    model_spec, model = None, trajectory_model
    if algorithm != "saltation":
        if model is None:
            from trajdb.setup import trajectory_model as build_model

            cfgs = {repr((s.trajectory, getattr(s, "physics", None))) for s in cases}
            if len(cfgs) != 1:
                raise ValueError(f"sweep {sw.name}: its cases use different trajectory models; sweep them apart")
            model_spec = (cases[0].trajectory, database, getattr(cases[0], "physics", None))
            here = build_model(model_spec[0], database=database, physics=model_spec[2])  # checked before work
            for s in cases:
                check_coverage(s, here)
            if scheduler == "synchronous":
                model = here
                model_spec = None
        else:
            for s in cases:
                check_coverage(s, model)

    parts = None
    if out is not None:
        parts = out.with_name(out.name + ".parts")
        manifest = {"sweep": sw.name, "source": str(sw.source), "overrides": json.loads(json.dumps(
            sw.overrides, default=str)), "algorithm": algorithm, "seeds": seeds, "root_seed": str(root),
            "keep_first": int(keep_first), "setups": [s.toml for s in cases]}
        prepare_parts_folder(parts, manifest, made="runs", setup="sweep")

    n_cases = len(cases)
    results: dict[tuple[int, int], xr.Dataset] = {}
    if parts is not None:
        for c in range(n_cases):
            for i in range(seeds):
                f = _part(parts, c, i)
                if f.exists():
                    ds = _read_part(f)
                    if ds is None:
                        notify(f"run {f.name} of {parts} is corrupt: recomputing it")
                        f.unlink()
                    else:
                        results[(c, i)] = ds
    todo = [(c, i) for c in range(n_cases) for i in range(seeds) if (c, i) not in results]
    done_cases = sum(all((c, i) in results for i in range(seeds)) for c in range(n_cases))
    bar = tqdm(total=n_cases, initial=done_cases, unit="case", desc=f"trajdb sweep {sw.name}",
               disable=not progress, dynamic_ncols=True)

    def on_result(key, ds):
        _, c, i = key
        if parts is not None:  # kept for a rerun; the data read back from a part are the same to the bit
            write_netcdf(ds, _part(parts, c, i), title=f"trajdb sweep {sw.name}: case {c}, seed {i}")
        results[(c, i)] = ds
        if all((c, j) in results for j in range(seeds)):
            bar.update(1)

    tasks = [(("run", c, i), _run_task, (algorithm, cases[c], seed_list[i], model, model_spec, i < keep_first))
             for c, i in todo]
    try:
        with interrupt_flag() as stop:
            runner = make_runner(scheduler, workers, worker_timeout=worker_timeout, notify=notify,
                                 verbose=log.isEnabledFor(logging.INFO))
            try:
                if stop.is_set():
                    raise KeyboardInterrupt
                runner.run(tasks, on_result, stop)
            finally:
                runner.close()
    except KeyboardInterrupt:
        n = len(list(parts.glob("case*_seed*.nc"))) if parts is not None else len(results)
        raise KeyboardInterrupt(f"{n} of {n_cases * seeds} runs finished" + (
            f" and kept in {parts}; run the same command again to resume" if parts is not None and n else "")) from None
    finally:
        bar.close()

    combined = [_combine(algorithm, [results[(c, i)] for i in range(seeds)]) for c in range(n_cases)]
    labels = [case.label for _, case, _ in sw.setups()]
    ds = _gather(algorithm, sw, combined)
    wall = time.perf_counter() - t0
    ds.attrs.update({"sweep_name": sw.name, "sweep_source": str(sw.source), "sweep_figure": sw.figure,
                     "sweep_description": sw.description, "algorithm": algorithm, "n_cases": n_cases,
                     "n_seeds": seeds, "root_seed": str(root), "base_setup_toml": sw.base.toml,
                     "seed_streams": ("run i of a case uses numpy.random.default_rng(root_seed + i)"
                                      if algorithm == "saltation" else
                                      "run i of a case uses numpy.random.default_rng(numpy.random.SeedSequence("
                                      "root_seed).spawn(n_seeds)[i])"),
                     "sweep_scheduler": str(getattr(scheduler, "address", scheduler)),
                     "sweep_wall_seconds": round(wall, 3), "sweep_tasks_run": len(todo)})
    if model is not None and hasattr(model, "describe"):
        ds.attrs.update(model.describe())
    if out is not None:
        write_netcdf(ds, out, title=f"trajdb sweep {sw.name}: {sw.description}")
        if per_run:
            for c, cds in enumerate(combined):
                write_netcdf(cds, out.with_name(f"{out.stem}_case{c:03d}.nc"),
                             title=f"trajdb sweep {sw.name}, case {c}: {labels[c]}",
                             extra_attrs={"case_label": labels[c]})
        shutil.rmtree(parts, ignore_errors=True)
    return SweepResult(ds, list(zip(labels, combined)), sw, wall, len(todo))
