"""A sweep's finished runs on disk (``<out>.parts/``): what they depend on, and a checksum in each.

:func:`trajdb.studies.sweep.run_sweep` keeps every finished (case, seed) run
in a part file until the gathered file is written, so that a rerun resumes.
Two rules keep a resumed sweep from gathering runs it must not:

* the folder's manifest (:func:`sweep_manifest`, checked by
  :func:`trajdb.io.prepare_parts_folder`) records everything a run depends
  on: the sweep and its setups, the seeds (how many, the root seed, how a
  run's stream is drawn from it), the simulator, the trajectory model (its
  description: kind, lookup accuracy, how its database was made) and the
  database's identity (real path, size and a SHA-256 of its contents), and
  the trajdb version and commit.  A rerun with any of them changed is refused
  or started again, never mixed;
* every part carries a checksum of its contents (:func:`run_checksum`, in
  the attribute :data:`RUN_CHECKSUM`): a part changed after it was written
  is reported and recomputed, never gathered.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import xarray as xr

from trajdb._version import __version__
from trajdb.io import git_commit, provenance_attrs

__all__ = ["RUN_CHECKSUM", "part_path", "run_checksum", "read_parts", "file_identity", "sweep_manifest"]

#: Global attribute of a part file: :func:`run_checksum` of the run it holds.
RUN_CHECKSUM = "run_sha256"

#: What :func:`run_checksum` digests, and how (changed whenever that changes).
_CHECKSUM_FORMAT = "trajdb-sweep-run-1"


def part_path(parts: Path, case: int, seed: int) -> Path:
    """The part file of run ``seed`` (its index) of case ``case`` in the parts folder ``parts``."""
    return Path(parts) / f"case{case:04d}_seed{seed:04d}.nc"


def _attr_text(attrs) -> bytes:
    """Attributes as canonical JSON bytes: a scalar and a one-element array alike (as NetCDF reads them back)."""
    def plain(v):
        if isinstance(v, (str, bytes)):
            return [v.decode() if isinstance(v, bytes) else v]
        return np.asarray(v).ravel().tolist()

    return json.dumps({str(k): plain(v) for k, v in attrs.items()}, sort_keys=True, default=str).encode()


def _value_bytes(values) -> bytes:
    """A variable's values as bytes that survive a NetCDF round trip: integers and booleans as int64, reals as
    float64 (every NaN the same), text as JSON."""
    a = np.asarray(values)
    if a.dtype.kind in "biu":
        return np.ascontiguousarray(a, dtype=np.int64).tobytes()
    if a.dtype.kind == "f":
        a = np.ascontiguousarray(a, dtype=np.float64)
        return np.where(np.isnan(a), np.nan, a).tobytes()
    if a.dtype.kind in "mM":
        return np.ascontiguousarray(a).view(np.int64).tobytes()
    return json.dumps([str(x) for x in a.ravel()]).encode()


def run_checksum(ds: xr.Dataset) -> str:
    """SHA-256 of a run's contents: every variable (name, dimensions, shape, attributes, values) and the global
    attributes, less those :func:`trajdb.io.write_netcdf` sets (provenance) and :data:`RUN_CHECKSUM`.

    The same for a run in memory and for the run read back from the part file it was written to, so a part
    whose contents were changed afterwards does not match the checksum it carries.
    """
    skip = set(provenance_attrs("")) | {RUN_CHECKSUM}
    keep = {k: v for k, v in ds.attrs.items() if k not in skip}
    written = provenance_attrs("", keep)  # the values as write_netcdf stores them
    # CF cell bounds: the NetCDF writer moves a coordinate's ``bounds`` between encoding and attributes and
    # drops the bounds variable's own attributes (they are its coordinate's)
    bounds = {v.attrs.get("bounds") or v.encoding.get("bounds") for v in ds.variables.values()}
    h = hashlib.sha256(_CHECKSUM_FORMAT.encode())
    h.update(_attr_text({k: written[k] for k in keep}))
    for name in sorted(ds.variables, key=str):
        v = ds.variables[name]
        attrs = {} if name in bounds else {**v.attrs, **({"bounds": v.encoding["bounds"]} if "bounds" in
                                                         v.encoding else {})}
        h.update(json.dumps([str(name), [str(d) for d in v.dims], list(v.shape)]).encode())
        h.update(_attr_text(attrs))
        h.update(_value_bytes(v.values))
    return h.hexdigest()


def _read_part(path: Path) -> tuple[xr.Dataset | None, str | None]:
    """``(run, None)`` for a whole part file whose contents match its checksum, else ``(None, why not)``."""
    try:
        with xr.open_dataset(path, engine="netcdf4") as p:
            ds = p.load()
    except Exception:  # noqa: BLE001 - truncated or foreign: netCDF4/HDF5 raise many kinds
        return None, "is corrupt (truncated, or not a NetCDF file)"
    stored = ds.attrs.pop(RUN_CHECKSUM, None)
    if stored is None:
        return None, "carries no checksum"
    if str(stored) != run_checksum(ds):
        return None, "was changed after it was written (its contents do not match its checksum)"
    return ds, None


def read_parts(parts: Path, n_cases: int, seeds: int, notify) -> dict[tuple[int, int], xr.Dataset]:
    """The finished runs kept in ``parts``, by (case, seed index); one that is damaged or was changed after it
    was written is reported through ``notify`` and removed (recomputed)."""
    results = {}
    for c in range(n_cases):
        for i in range(seeds):
            f = part_path(parts, c, i)
            if f.exists():
                ds, why = _read_part(f)
                if ds is None:
                    notify(f"run {f.name} of {parts} {why}: recomputing it")
                    f.unlink()
                else:
                    results[(c, i)] = ds
    return results


def file_identity(path) -> dict:
    """The identity of the file at ``path``: its real path, size [bytes] and the SHA-256 of its contents
    (only the path where it is not a file, e.g. a folder of databases)."""
    real = Path(path).resolve()
    if not real.is_file():
        return {"path": str(real)}
    h = hashlib.sha256()
    with open(real, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
    return {"path": str(real), "bytes": real.stat().st_size, "sha256": h.hexdigest()}


def sweep_manifest(sw, cases, sim, seeds: int, root, keep_first: int, model) -> dict:
    """Everything a run of the sweep ``sw`` depends on: the parts folder's manifest.

    Parameters
    ----------
    sw : Sweep
    cases : list
        The setups of its cases, in order.
    sim : Simulator
        The simulator that runs them.
    seeds : int
        Runs per case.
    root
        The root seed.
    keep_first : int
        Runs per case that keep what they can record.
    model : TrajectoryModel or None
        The trajectory model whose description goes into the gathered file (None for a simulator that needs
        none); a database it names (``describe()["database"]``) is identified by :func:`file_identity`.
    """
    described = {str(k): str(v) for k, v in model.describe().items()} if hasattr(model, "describe") else None
    database = (described or {}).get("database")
    return {
        "sweep": sw.name, "source": str(sw.source),
        "overrides": json.loads(json.dumps(sw.overrides, default=str)),
        "algorithm": sw.base.algorithm, "simulator": sim.name,
        "setups": [s.toml for s in cases],
        "setups_sha256": hashlib.sha256("\n".join(repr(s) for s in cases).encode()).hexdigest(),
        "seeds": int(seeds), "root_seed": str(root), "seed_streams": sim.seed_streams, "keep_first": int(keep_first),
        "trajectory_model": described,
        "database": None if database is None else file_identity(database),
        "trajdb_version": __version__, "trajdb_git_commit": git_commit(),
    }
