"""Trajectory databases: build T(e, theta, phi; d, u*, z0) over a grid into NetCDF.

:func:`build_database` splits the grid into one chunk per (d, ustar, z0)
block, computes the chunks with dask (threads or processes on this machine,
or an existing dask.distributed cluster), and streams each finished chunk to
a part file in ``<out>.parts/`` (temporary name, then rename).  When every
part exists they are assembled into one compressed NetCDF4 file, written to
a temporary name and renamed onto the target: the target path only ever
holds a complete database.

A killed build resumes: run the same command again and the finished parts
are kept.  The parts folder holds a manifest of the grid, the method and the
physics; a build with a different setup is refused rather than mixed.

Parts are written by the *client* process from the results the workers send
back, so a cluster of several machines needs no shared file system.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from trajdb.grid import AXES, GridSpec
from trajdb.io import atomic_path, write_netcdf
from trajdb.physics import DEFAULT_PHYSICS, Physics
from trajdb.trajectory import OUTPUT_VARIABLES, VARIABLE_ATTRS, Integrator, check_wind, integrate, wind_attrs

__all__ = ["build_database", "open_database", "compute_block", "LAYOUT", "DATABASE_VARIABLES"]

log = logging.getLogger(__name__)

#: Layout tag written into every database; open_database checks it.
LAYOUT = "trajdb-trajectory-database-1"

DERIVED_ATTRS = {
    "energy_gain": {"units": "1", "long_name": "energy gain e0/e1 of the hop"},
    "hop_length": {"units": "m", "long_name": "horizontal distance from ejection to impact"},
}
#: Data variables of a database, in file order.
DATABASE_VARIABLES = tuple(OUTPUT_VARIABLES) + ("energy_gain", "hop_length")

_MANIFEST = "manifest.json"


# --------------------------------------------------------------------------
# One chunk
# --------------------------------------------------------------------------

def compute_block(spec: GridSpec, i_d: int, i_u: int, i_z: int, integrator: Integrator,
                  physics: Physics, parallel: bool = False, wind=None) -> dict[str, np.ndarray]:
    """Integrate the (e1, theta1, phi1) block at d[i_d], ustar[i_u], z0[i_z].

    Returns arrays of shape (n_e1, n_theta1, n_phi1) for every database
    variable.  Runs on a dask worker: the serial kernel, since dask already
    spreads the blocks over the cores.
    """
    e1, th, ph = np.meshgrid(spec.axis("e1"), spec.axis("theta1"), spec.axis("phi1"), indexing="ij")
    ds = integrate(e1, th, ph, spec.d[i_d], spec.ustar[i_u], spec.z0[i_z], method=integrator,
                   physics=physics, parallel=parallel, wind=wind)
    out = {k: ds[k].values for k in OUTPUT_VARIABLES}
    out["energy_gain"] = out["e0"] / e1
    out["hop_length"] = np.hypot(out["x_impact"], out["y_impact"])
    out["_total_steps"] = np.int64(ds.attrs["total_steps"])
    return out


def _block_dataset(spec: GridSpec, idx, arrays) -> xr.Dataset:
    i_d, i_u, i_z = idx
    coords = {ax: (ax, spec.axis(ax), VARIABLE_ATTRS[ax]) for ax in AXES[:3]}
    coords.update({"d": ("d", [spec.d[i_d]], VARIABLE_ATTRS["d"]),
                   "ustar": ("ustar", [spec.ustar[i_u]], VARIABLE_ATTRS["ustar"]),
                   "z0": ("z0", [spec.z0[i_z]], VARIABLE_ATTRS["z0"])})
    attrs = {**VARIABLE_ATTRS, **DERIVED_ATTRS}
    data = {k: (AXES, arrays[k][..., None, None, None], attrs[k]) for k in DATABASE_VARIABLES}
    ds = xr.Dataset(data, coords=coords)
    ds.attrs["total_steps"] = int(arrays["_total_steps"])
    return ds


# --------------------------------------------------------------------------
# Parts folder: manifest and part files
# --------------------------------------------------------------------------

def _manifest(spec: GridSpec, integrator: Integrator, physics: Physics, wind=None) -> dict[str, Any]:
    return {"layout": LAYOUT, "grid_toml": spec.to_toml(), "integrator": integrator.attrs(),
            "physics": physics.as_dict(),
            "wind": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in wind_attrs(wind).items()}}


def _part_name(idx) -> str:
    return "part_d{:03d}_u{:03d}_z{:03d}.nc".format(*idx)


def _prepare_parts(parts: Path, manifest: dict[str, Any]) -> None:
    mpath = parts / _MANIFEST
    if parts.exists():
        if not mpath.exists():
            raise FileExistsError(
                f"{parts} exists but holds no {_MANIFEST}: it is not a trajdb parts folder; "
                "remove it or choose another output path")
        old = json.loads(mpath.read_text())
        if old != json.loads(json.dumps(manifest)):
            diff = sorted(k for k in manifest if old.get(k) != json.loads(json.dumps(manifest[k])))
            raise ValueError(
                f"the finished parts in {parts} were made with a different setup "
                f"(differs in: {', '.join(diff)}); refusing to mix them. Rerun with the same "
                f"grid, method and physics, or delete {parts} to start again")
        for stale in parts.glob(".*.tmp-*"):  # a part being written when the build was killed
            stale.unlink()
        return
    parts.mkdir(parents=True)
    tmp = atomic_path(mpath)
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True))
    os.replace(tmp, mpath)


def _write_part(path: Path, ds: xr.Dataset) -> None:
    tmp = atomic_path(path)
    try:
        ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4")
        with open(tmp, "rb") as fh:  # durable before it counts as finished
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# --------------------------------------------------------------------------
# Schedulers
# --------------------------------------------------------------------------

class _Serial:
    """Runs tasks one after another in this process (``scheduler="synchronous"``)."""

    def run(self, tasks, on_result):
        for key, fn, args in tasks:
            on_result(key, fn(*args))

    def close(self):
        pass


class _Distributed:
    """dask.distributed: an in-process or local cluster, or a ``tcp://`` address."""

    def __init__(self, scheduler, workers):
        from distributed import Client, LocalCluster

        self._own = []
        if scheduler is None or scheduler == "threads":
            cluster = LocalCluster(n_workers=1, threads_per_worker=workers, processes=False,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            self._own.append(cluster)
            self.client = Client(cluster)
        elif scheduler == "processes":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            self._own.append(cluster)
            self.client = Client(cluster)
        elif isinstance(scheduler, str):
            try:
                self.client = Client(scheduler, timeout="15s")
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"scheduler = {scheduler!r}: cannot reach a dask.distributed scheduler "
                                 f"there ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
        else:  # a distributed.Client
            self.client = scheduler
            return
        self._own.insert(0, self.client)

    def run(self, tasks, on_result):
        from distributed import as_completed

        futures = {}
        for key, fn, args in tasks:
            fut = self.client.submit(fn, *args, key=f"trajdb-block-{key[0]}-{key[1]}-{key[2]}",
                                     pure=False)
            futures[fut] = key
        for fut in as_completed(list(futures)):
            on_result(futures.pop(fut), fut.result())
            fut.release()

    def close(self):
        for obj in self._own:
            obj.close()


def _check_scheduler(scheduler):
    if isinstance(scheduler, str) and scheduler not in ("threads", "processes", "synchronous") \
            and "://" not in scheduler:
        raise ValueError(f"scheduler = {scheduler!r}; allowed: 'threads', 'processes', 'synchronous', "
                         "a dask.distributed address such as 'tcp://host:8786', or a Client")


def _make_runner(scheduler, workers):
    _check_scheduler(scheduler)
    if scheduler == "synchronous":
        return _Serial()
    return _Distributed(scheduler, workers)


# --------------------------------------------------------------------------
# Build
# --------------------------------------------------------------------------

def build_database(spec: GridSpec, path, *, method: str | Integrator = "newmark", scheduler=None,
                   workers: int | None = None, physics: Physics | None = None, progress: bool = True,
                   overwrite: bool = False, keep_parts: bool = False, wind=None, **method_params) -> Path:
    """Build the trajectory database of ``spec`` into the NetCDF file ``path``.

    Parameters
    ----------
    spec : GridSpec
        The grid (e.g. ``load_grid("pipelines/table21.toml")``).
    path : str or Path
        Target NetCDF file.  Appears only when complete.
    method : {"newmark", "adaptive"} or Integrator
        Newmark with the Table 2.2 rule is the thesis's method.
    scheduler : None, "threads", "processes", "synchronous", address or Client
        None / "threads": a dask.distributed cluster in this process with
        ``workers`` threads; "processes": a local cluster of ``workers``
        processes; "synchronous": no dask, one block after another;
        ``"tcp://host:port"``: an existing dask.distributed scheduler.
    workers : int, optional
        Local threads or processes (default: all cores).
    physics : Physics, optional
    progress : bool
        Show a tqdm progress bar counting trajectories.
    overwrite : bool
        Replace an existing file at ``path``.
    keep_parts : bool
        Keep ``<path>.parts/`` after assembly (removed by default).
    wind : TabulatedWind, optional
        A tabulated mean wind (:mod:`trajdb.wind`) instead of the log law of
        each (u*, z0) node; the grid must then hold one u* (the label of the
        run) and one z0, the profile's.  Recorded in the file's attributes.
    **method_params
        Parameters of :class:`~trajdb.trajectory.Integrator` (``t_max``,
        ``rule``, ``dt``, ``rtol``, ``atol``).

    Returns
    -------
    Path of the finished database.
    """
    from tqdm.auto import tqdm

    path = Path(path)
    physics = physics or DEFAULT_PHYSICS
    integrator = method if isinstance(method, Integrator) else Integrator(method=method, **method_params)
    if isinstance(method, Integrator) and method_params:
        raise TypeError("pass method parameters inside the Integrator, not as keywords")
    if not isinstance(spec, GridSpec):
        raise TypeError(f"spec must be a GridSpec, got {type(spec).__name__}")
    if workers is not None and not (int(workers) == workers and workers >= 1):
        raise ValueError(f"workers = {workers!r} must be an integer >= 1")
    workers = int(workers or os.cpu_count() or 1)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} already exists; pass overwrite=True (CLI: --overwrite) to rebuild it")
    if path.suffix != ".nc":
        raise ValueError(f"out = {str(path)!r}: the database is a NetCDF file and needs the suffix .nc")

    if wind is not None:
        if len(spec.z0) != 1 or len(spec.ustar) != 1:
            raise ValueError(f"a tabulated wind profile sets the wind of every trajectory: the grid must hold one "
                             f"ustar and one z0 (it holds {len(spec.ustar)} and {len(spec.z0)})")
        check_wind(wind, np.asarray(spec.z0))
    parts = path.with_name(path.name + ".parts")
    manifest = _manifest(spec, integrator, physics, wind)
    runner = _make_runner(scheduler, workers)  # fails before anything is written
    try:
        _prepare_parts(parts, manifest)
    except Exception:
        runner.close()
        raise
    blocks = [(i, j, k) for i in range(len(spec.d)) for j in range(len(spec.ustar))
              for k in range(len(spec.z0))]
    done = {b for b in blocks if (parts / _part_name(b)).exists()}
    todo = [b for b in blocks if b not in done]
    per_block = len(spec.e1) * len(spec.theta1) * len(spec.phi1)
    log.info("%s; %d of %d blocks already done", spec.describe(), len(done), len(blocks))

    t0 = time.perf_counter()
    bar = tqdm(total=spec.size, initial=len(done) * per_block, unit="traj", unit_scale=True,
               desc=f"trajdb build {path.name}", disable=not progress, dynamic_ncols=True)

    def on_result(idx, arrays):
        _write_part(parts / _part_name(idx), _block_dataset(spec, idx, arrays))
        bar.update(per_block)

    if todo:
        try:
            # the costliest blocks (small, slow-settling grains in strong wind) first
            todo.sort(key=lambda b: (spec.d[b[0]], -spec.ustar[b[1]]))
            tasks = [(b, compute_block, (spec, *b, integrator, physics, False, wind)) for b in todo]
            runner.run(tasks, on_result)
        finally:
            runner.close()
            bar.close()
    else:
        runner.close()
        bar.close()
    compute_s = time.perf_counter() - t0
    _assemble(spec, parts, blocks, path, integrator, physics, compute_s, workers, scheduler, wind)
    if not keep_parts:
        shutil.rmtree(parts)
    return path


def _assemble(spec, parts, blocks, path, integrator, physics, compute_s, workers, scheduler, wind=None):
    import dask

    files = [parts / _part_name(b) for b in blocks]
    with dask.config.set(scheduler="synchronous"):
        ds = xr.open_mfdataset(files, combine="by_coords", engine="netcdf4", parallel=False,
                               data_vars="all", coords="minimal", compat="override", join="exact",
                               combine_attrs="drop")
        try:
            total_steps = 0
            for f in files:
                with xr.open_dataset(f, engine="netcdf4") as p:
                    total_steps += int(p.attrs["total_steps"])
            ds = ds[list(DATABASE_VARIABLES)].transpose(*AXES)
            var_attrs = {**VARIABLE_ATTRS, **DERIVED_ATTRS}
            for k in list(DATABASE_VARIABLES) + list(AXES):
                ds[k].attrs = dict(var_attrs[k])
            n_bad = int((ds["status"] != 0).sum().compute())
            ds.attrs = {
                "trajdb_layout": LAYOUT,
                "build_complete": 1,
                "n_trajectories": spec.size,
                "n_not_landed": n_bad,
                "total_steps": total_steps,
                "build_compute_seconds": round(compute_s, 3),
                "build_workers": workers,
                "build_scheduler": "distributed cluster" if not isinstance(scheduler, (str, type(None)))
                else str(scheduler or "threads"),
                **integrator.attrs(),
                **physics.to_attrs(),
                **wind_attrs(wind),
                "grid_spec_toml": spec.to_toml(),
                "comment": "trajectory function T(e1, theta1, phi1; d, ustar, z0) of Eq. (2.5); "
                           "phi1 < 0 follows by mirror symmetry (y_impact, phi0 change sign)",
            }
            block = (len(spec.e1), len(spec.theta1), len(spec.phi1), 1, 1, 1)
            encoding = {k: {"zlib": True, "complevel": 4, "shuffle": True, "chunksizes": block}
                        for k in DATABASE_VARIABLES}
            write_netcdf(ds, path, title=f"trajdb trajectory database: {spec.name}",
                         encoding=encoding)
        finally:
            ds.close()


# --------------------------------------------------------------------------
# Open
# --------------------------------------------------------------------------

def open_database(path) -> xr.Dataset:
    """Open a trajectory database, checking that it is complete and of a known layout.

    Returns the (lazily loaded) :class:`xarray.Dataset`; call ``.load()`` to
    read it into memory.  Raises ``ValueError`` for a truncated, foreign or
    incomplete file, ``FileNotFoundError`` for a missing one.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"database {str(path)!r} does not exist (build it with `trajdb build`)")
    try:
        ds = xr.open_dataset(path, engine="netcdf4")
    except Exception as exc:  # netCDF4/HDF5 raise OSError, ValueError, ...
        raise ValueError(f"{path} is not a readable NetCDF file (truncated or corrupt?): {exc}") from None
    try:
        layout = ds.attrs.get("trajdb_layout")
        if layout != LAYOUT:
            raise ValueError(f"{path} is not a trajdb trajectory database "
                             f"(trajdb_layout = {layout!r}, expected {LAYOUT!r})")
        if int(ds.attrs.get("build_complete", 0)) != 1:
            raise ValueError(f"{path} is an incomplete build")
        missing = [v for v in DATABASE_VARIABLES if v not in ds.data_vars]
        if missing:
            raise ValueError(f"{path}: missing variable(s) {missing}")
        for v in DATABASE_VARIABLES:
            if ds[v].dims != AXES:
                raise ValueError(f"{path}: variable {v} has dimensions {ds[v].dims}, expected {AXES}")
        spec = GridSpec.from_toml(ds.attrs["grid_spec_toml"])
        for ax in AXES:
            if not np.array_equal(ds[ax].values, spec.axis(ax)):
                raise ValueError(f"{path}: coordinate {ax} does not match the grid spec in the file")
        ds["status"].values  # noqa: B018 - reads a variable: fails on a truncated file
    except Exception:
        ds.close()
        raise
    return ds


def database_grid(ds: xr.Dataset) -> GridSpec:
    """The :class:`GridSpec` a database was built with."""
    return GridSpec.from_toml(ds.attrs["grid_spec_toml"])
