"""Stochastic trajectory databases: the distribution of the impact of each ejection under turbulence.

With the Langevin model of :mod:`trajdb.turbulence` one ejection no longer has one impact.  A stochastic
database holds, at every node of a :class:`~trajdb.grid.GridSpec`, the distribution of the impact outcomes
over ``M`` flights (realisations) of that ejection, in the vacuum-scaled variables of the deterministic
lookup (:mod:`trajdb.surrogate`): with the drag-free flight of the same ejection (speed v = sqrt(2 e1 / m),
T = 2 v cos theta1 / g, H = (v cos theta1)^2 / 2g, L = v sin theta1 T), the seven channels

    log(e0 / e1), theta0 [degree], phi0 [degree], t_impact / T, x_impact / L, y_impact / L, z_max / H.

Form (chosen by measurement, see README "Stochastic database"): per node and channel the quantile function
at ``levels`` equally spaced probabilities 0, 1/(Q-1), ..., 1 (the sample quantiles of numpy's default,
linear method: the end levels are the sample minimum and maximum), and the dependence between channels as
the node's empirical copula: the rank (0 .. M-1) of each realisation in each channel (``rank``, int16), the
node's own dependence with no parametric assumption (it replaced a Gaussian copula).  Beside them, the ``center`` group holds a deterministic database (:mod:`trajdb.database`, mean wind,
the same integrator) on a finer grid: the lookup (:mod:`trajdb.stochastic_lookup`) corrects the
interpolation of the quantile functions by the deterministic function's own interpolation error.

Build: the blocks, parts, resume, lock and progress of :func:`trajdb.database.run_blocks` (one block per
(d, ustar, z0) node).  Node ``i`` (flat index over the whole grid, C order of :data:`~trajdb.grid.AXES`)
flies its ``M`` grains from ``Generator(PCG64(SeedSequence(seed, spawn_key=(i,))))``: a node's numbers
depend on the seed and its index alone, never on the workers, the scheduler or a resumed build.
"""

from __future__ import annotations

import contextlib

import os
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trajdb.database import BuildPlan, run_blocks
from trajdb.stochastic_kernels import CHANNELS, OUTPUTS, from_scaled, to_scaled, vacuum_scales
from trajdb.database_files import _build_lock, _DatabaseFile
from trajdb.grid import AXES, GridSpec, grid_physics
from trajdb.integrators.newmark import TimeStepRule
from trajdb.io import atomic_path, check_output_path, netcdf_locked, output_error
from trajdb.params import Params, integer, number, part
from trajdb.paths import resolve_preset
from trajdb.physics import DEFAULT_PHYSICS, Physics, particle_mass
from trajdb.database import build_database, open_database
from trajdb.trajectory import VARIABLE_ATTRS, Integrator, _integrate, _output_arrays
from trajdb.turbulence import Turbulence

__all__ = ["STOCHASTIC_LAYOUT", "CHANNELS", "OUTPUTS", "StochasticSettings", "load_stochastic", "to_scaled",
           "from_scaled", "node_statistics", "node_seed", "node_realisations", "node_record", "empty_block",
           "compute_stochastic_block", "build_stochastic_database", "open_stochastic_database", "is_stochastic_grid",
           "is_stochastic_database", "MAX_REALISATIONS"]

STOCHASTIC_LAYOUT = "trajdb-stochastic-database-1"
_VARIABLES = ("quantile", "rank", "n_landed", "status")
#: A node at phi1 = 0 flies at this phi1 [degree]: at phi1 = 0 exactly y_impact and phi0 are 0 in every
#: realisation (the Langevin model has no crosswind fluctuation), so their ranks would carry no copula; at
#: 1e-3 degree they carry the limit phi1 -> 0+ (y ~ sin phi1), which the cell [0, phi1_1] interpolates to.
PHI_ZERO_FLOWN = 1e-3
#: ranks are stored as int16
MAX_REALISATIONS = 32767


# --------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class StochasticSettings(Params):
    """The ``[stochastic]`` table (with ``[turbulence]``) of a stochastic grid TOML.

    realisations : int, M flights per node (>= 20); levels : int, Q quantile levels (>= 3); seed : int (>= 0);
    t_max : float [s]; rule : the Newmark time-step rule (:class:`~trajdb.integrators.newmark.TimeStepRule`,
    the ``[stochastic.rule]`` table); turbulence : :class:`~trajdb.turbulence.Turbulence` (model langevin).
    """

    PREFIX = "stochastic"

    realisations: int = integer(500, lo=20, hi=MAX_REALISATIONS, doc="M: turbulent flights per node")
    levels: int = integer(65, lo=3, hi=4097, doc="Q: quantile levels stored per output and node")
    seed: int = integer(0, lo=0, hi=2**63, doc="root seed; node i flies from SeedSequence(seed, spawn_key=(i,))")
    t_max: float = number(20.0, units="s", lo=0.0, hi=1e3, lo_open=True, doc="longest flight integrated")
    rule: TimeStepRule = part(doc="the Newmark time-step rule ([stochastic.rule])", factory=TimeStepRule,
                              isa=TimeStepRule)
    turbulence: Turbulence = part(doc="the turbulence model (model = 'langevin')",
                                  factory=lambda: Turbulence(model="langevin"), isa=Turbulence)

    def check(self) -> None:
        if not self.turbulence.active:
            raise ValueError("turbulence.model = 'none': a stochastic database needs model = 'langevin' "
                             "(a deterministic grid is built by `trajdb build` without [stochastic])")

    @property
    def integrator(self) -> Integrator:
        return Integrator(method="newmark", rule=self.rule, t_max=float(self.t_max))

    @property
    def level_values(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, int(self.levels))

    def attrs(self) -> dict[str, Any]:
        return {"stochastic_realisations": int(self.realisations), "stochastic_levels": int(self.levels),
                "stochastic_seed": int(self.seed), **self.turbulence.attrs(), **self.integrator.attrs(),
                "stochastic_settings_toml": self.to_toml()}

    def to_toml(self) -> str:
        """The ``[stochastic]`` and ``[turbulence]`` tables (read back by :meth:`from_toml`)."""
        from dataclasses import asdict

        from trajdb.io import to_toml

        return to_toml({"stochastic": {"realisations": int(self.realisations), "levels": int(self.levels),
                                       "seed": int(self.seed), "t_max": float(self.t_max), "rule": asdict(self.rule)},
                        "turbulence": asdict(self.turbulence)})

    @classmethod
    def from_toml(cls, text: str) -> "StochasticSettings":
        doc = tomllib.loads(text)
        return cls.from_mapping(doc.get("stochastic"), doc.get("turbulence"))

    @classmethod
    def from_mapping(cls, table, turbulence=None) -> "StochasticSettings":
        table = dict(table or {})
        allowed = {"realisations", "levels", "seed", "t_max", "rule"}
        unknown = sorted(set(table) - allowed)
        if unknown:
            raise ValueError(f"unknown key(s) {unknown} in [stochastic]; allowed: {sorted(allowed)}")
        if "rule" in table:
            table["rule"] = TimeStepRule(**table["rule"])
        return cls(**table, turbulence=Turbulence.from_mapping(turbulence or {"model": "langevin"}))


def is_stochastic_grid(path) -> bool:
    """True for a grid TOML with a ``[stochastic]`` table."""
    with open(resolve_preset(path, "grid file"), "rb") as fh:
        return "stochastic" in tomllib.load(fh)


def load_stochastic(path) -> tuple[GridSpec, StochasticSettings, GridSpec | None]:
    """The grid, settings and center grid (None without ``[center]``) of a stochastic grid TOML (``[grid]``,
    ``[stochastic]``, ``[turbulence]``, ``[center]``: the deterministic database's axes, as ``[grid]``;
    ``[physics]``: see :func:`trajdb.grid.grid_physics`)."""
    with open(resolve_preset(path, "grid file"), "rb") as fh:
        doc = tomllib.load(fh)
    unknown = sorted(set(doc) - {"grid", "stochastic", "turbulence", "center", "physics"})
    if unknown or "grid" not in doc or "stochastic" not in doc:
        raise ValueError(f"{path}: a stochastic grid TOML holds [grid], [stochastic], [turbulence], "
                         f"[center] and (optionally) [physics]; found {sorted(doc)}")
    grid_physics(doc)  # read by the build (trajdb.grid.load_grid_physics); a bad one is refused here too
    center = GridSpec.from_mapping(doc["center"]) if "center" in doc else None
    return (GridSpec.from_mapping(doc["grid"]), StochasticSettings.from_mapping(doc["stochastic"],
                                                                                doc.get("turbulence")), center)


def check_center(spec: GridSpec, center: GridSpec) -> None:
    """The center grid must cover every axis of the stochastic grid (a one-value axis: the same value)."""
    for ax in AXES:
        a, c = spec.axis(ax), center.axis(ax)
        if a[0] < c[0] or a[-1] > c[-1] or (len(c) == 1 and not np.array_equal(a, c)):
            raise ValueError(f"center.{ax} = [{c[0]!r}, {c[-1]!r}] does not cover grid.{ax} = [{a[0]!r}, {a[-1]!r}]")


# --------------------------------------------------------------------------
# Scaled variables, node statistics
# --------------------------------------------------------------------------

def node_statistics(ch: np.ndarray, levels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quantiles (C, Q) at ``levels`` and the ranks (M, C; 0 .. M-1, ties in realisation order) of the
    realisations ``ch`` (C, M): the node's marginals and its empirical copula."""
    q = np.quantile(ch, levels, axis=1).T
    ranks = np.argsort(np.argsort(ch, axis=1, kind="stable"), axis=1, kind="stable").T
    return q, ranks.astype(np.int16)


def node_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of node ``index`` (flat, C order over the whole grid): ``spawn_key=(index,)``."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(index),))


def node_realisations(e1, theta1, phi1, d, ustar, z0, settings: StochasticSettings, physics: Physics,
                      rng: np.random.Generator, wind=None) -> dict:
    """The statistics of one node: its ``M`` turbulent flights from ``rng`` (in ``wind``, a
    :class:`~trajdb.wind.TabulatedWind`, or the log law of (ustar, z0) when None), reduced to the quantile
    functions and ranks of :func:`node_statistics` (NaN quantiles, status 1 where a flight did not land)."""
    m = int(settings.realisations)
    e1 = np.full(m, float(e1))
    phi = phi1 if phi1 != 0.0 else PHI_ZERO_FLOWN
    raw, mass, _, _ = _integrate(e1, theta1, phi, d, ustar, z0, settings.integrator, physics, False, wind,
                                 settings.turbulence, rng)
    res = _output_arrays(raw, mass)
    return node_record(lambda: to_scaled(res, e1, theta1, d, physics), res["status"] == 0, raw[:, 8], settings)


def node_record(channels, landed: np.ndarray, steps: np.ndarray, settings: StochasticSettings) -> dict:
    """What a node keeps of its M flights (``landed``, ``steps``: arrays of M; ``channels``: a callable giving
    their scaled channels (C, M), called only where all landed): n_landed, status (1 where a flight did not
    land: NaN quantiles, the lookup answers status 1 there), steps, and the quantile functions and ranks of
    :func:`node_statistics`."""
    m, nq = int(settings.realisations), int(settings.levels)
    out = {"n_landed": int(np.count_nonzero(landed)), "status": 0, "steps": int(np.sum(steps)),
           "quantile": np.full((len(CHANNELS), nq), np.nan), "rank": np.zeros((m, len(CHANNELS)), np.int16)}
    if not np.all(landed):
        out["status"] = 1
        return out
    out["quantile"], out["rank"] = node_statistics(channels(), settings.level_values)
    return out


def empty_block(shape: tuple[int, int, int], settings: StochasticSettings) -> dict[str, np.ndarray]:
    """The arrays of the nodes of an (e1, theta1, phi1) block of ``shape`` (filled by :func:`node_record`'s)."""
    m, nq, nc = int(settings.realisations), int(settings.levels), len(CHANNELS)
    return {"quantile": np.full((*shape, nc, nq), np.nan), "rank": np.zeros((*shape, m, nc), np.int16),
            "n_landed": np.zeros(shape, np.int32), "status": np.zeros(shape, np.int8)}


def compute_stochastic_block(spec: GridSpec, i_d: int, i_u: int, i_z: int, settings: StochasticSettings,
                             physics: Physics) -> dict[str, np.ndarray]:
    """The statistics of every (e1, theta1, phi1) node at d[i_d], ustar[i_u], z0[i_z] (runs on a worker)."""
    t0 = time.perf_counter()
    ne, nt, npf = len(spec.e1), len(spec.theta1), len(spec.phi1)
    d, us, z0 = spec.d[i_d], spec.ustar[i_u], spec.z0[i_z]
    out = empty_block((ne, nt, npf), settings)
    steps = 0
    for a in range(ne):
        for b in range(nt):
            for c in range(npf):
                idx = int(np.ravel_multi_index((a, b, c, i_d, i_u, i_z), spec.shape))
                rng = np.random.Generator(np.random.PCG64(node_seed(settings.seed, idx)))
                node = node_realisations(spec.e1[a], spec.theta1[b], spec.phi1[c], d, us, z0, settings, physics,
                                         rng)
                for k in ("quantile", "rank", "n_landed", "status"):
                    out[k][a, b, c] = node[k]
                steps += node["steps"]
    out["_total_steps"] = np.int64(steps)
    out["_seconds"] = time.perf_counter() - t0
    return out


# --------------------------------------------------------------------------
# The file, the build
# --------------------------------------------------------------------------

_ATTRS = {
    "quantile": {"units": "1", "long_name": "quantile function of each scaled impact channel at each level",
                 "comment": "channels: " + " ".join(CHANNELS) + " (theta0, phi0 in degree; the others "
                            "dimensionless, scaled by the drag-free flight of the ejection)"},
    "rank": {"units": "1", "long_name": "rank (0 .. M-1) of each realisation in each channel: the node's "
                                        "empirical copula"},
    "n_landed": {"units": "1", "long_name": "realisations of the node that landed"},
    "status": {"units": "1", "long_name": "node status", "flag_values": np.array([0, 1], np.int8),
               "flag_meanings": "every_realisation_landed some_realisation_did_not_land"},
    "level": {"units": "1", "long_name": "probability level of the quantile function"},
}


class _StochasticFile(_DatabaseFile):
    """The database file written block by block (netCDF4, temporary name): :class:`_DatabaseFile`'s
    bookkeeping, finish and abort, with the stochastic variables."""

    @netcdf_locked
    def __init__(self, spec: GridSpec, path: Path, settings: StochasticSettings):
        import netCDF4

        self.path, self.tmp = Path(path), atomic_path(Path(path))
        b = (len(spec.e1), len(spec.theta1), len(spec.phi1))
        nc_, nq = len(CHANNELS), int(settings.levels)
        m = int(settings.realisations)
        self.block_shape = {"quantile": (*b, nc_, nq), "rank": (*b, m, nc_), "n_landed": b, "status": b}
        self.filled, self.total_steps, self.task_seconds, self.n_not_landed = set(), 0, 0.0, 0
        self.nc = netCDF4.Dataset(self.tmp, "w", format="NETCDF4")
        try:
            for ax in AXES:
                self.nc.createDimension(ax, len(spec.axis(ax)))
            self.nc.createDimension("channel", nc_)
            self.nc.createDimension("level", nq)
            self.nc.createDimension("realisation", m)
            dims = {"quantile": AXES + ("channel", "level"), "rank": AXES + ("realisation", "channel"),
                    "n_landed": AXES, "status": AXES}
            dtypes = {"quantile": np.float64, "rank": np.int16, "n_landed": np.int32, "status": np.int8}
            self.vars = {}
            for k in _VARIABLES:
                extra = self.block_shape[k][3:]
                v = self.nc.createVariable(k, dtypes[k], dims[k], zlib=True, complevel=1, shuffle=True,
                                           chunksizes=(*b, 1, 1, 1, *extra),
                                           fill_value=np.nan if k == "quantile" else None)
                v.set_auto_maskandscale(False)
                for name, value in _ATTRS[k].items():
                    v.setncattr(name, value)
                self.vars[k] = v
            for ax, values in [*((ax, spec.axis(ax)) for ax in AXES), ("level", settings.level_values)]:
                v = self.nc.createVariable(ax, np.float64, (ax,), fill_value=None)
                for name, value in (VARIABLE_ATTRS.get(ax) or _ATTRS[ax]).items():
                    v.setncattr(name, value)
                v[:] = np.asarray(values, dtype=np.float64)
        except BaseException:
            self.abort()
            raise

    @netcdf_locked
    def add_center(self, center_path: Path) -> None:
        """Copy the deterministic database ``center_path`` (dimensions, variables, attributes) into the group
        ``center``."""
        import netCDF4

        g = self.nc.createGroup("center")
        with netCDF4.Dataset(center_path) as src:
            src.set_auto_maskandscale(False)
            for name, dim in src.dimensions.items():
                g.createDimension(name, len(dim))
            for name, v in src.variables.items():
                fill = v.getncattr("_FillValue") if "_FillValue" in v.ncattrs() else None
                w = g.createVariable(name, v.dtype, v.dimensions, zlib=True, complevel=1, shuffle=True,
                                     fill_value=fill)
                w.set_auto_maskandscale(False)
                w.setncatts({k: v.getncattr(k) for k in v.ncattrs() if k != "_FillValue"})
                w[...] = v[...]
            g.setncatts({k: src.getncattr(k) for k in src.ncattrs()})

    @netcdf_locked
    def add(self, idx, arrays) -> None:
        if idx in self.filled:
            return
        i, j, k = idx
        for name in _VARIABLES:
            a = np.asarray(arrays[name])
            if a.shape != self.block_shape[name]:
                raise RuntimeError(f"block {idx}: {name} of shape {a.shape}, expected {self.block_shape[name]}")
            self.vars[name][:, :, :, i, j, k] = a
        self._written(idx, arrays)


def build_stochastic_database(spec: GridSpec, path, settings: StochasticSettings, *, center: GridSpec | None = None,
                              scheduler=None, workers: int | None = None, physics: Physics | None = None,
                              progress: bool = True, overwrite: bool = False, keep_parts: bool = False,
                              notify=None) -> Path:
    """Build the stochastic database of ``spec`` and ``settings`` into ``path`` (module docstring).

    ``center``: the grid of the deterministic database (mean wind, ``settings.integrator``) built first, by
    :func:`trajdb.database.build_database`, to ``<path stem>.center.nc`` (kept there until the stochastic
    file is complete, reused by a resumed build) and copied into the group ``center``.  Parts, resume (a rerun
    keeps the finished blocks; a different setup is refused), the lock, Ctrl-C and the progress bar (counting
    flights) are those of :func:`trajdb.database.build_database`.
    """
    import sys

    from tqdm.auto import tqdm

    from trajdb.cluster import check_scheduler

    path = Path(path)
    physics = physics or DEFAULT_PHYSICS
    if not isinstance(spec, GridSpec):
        raise TypeError(f"spec must be a GridSpec, got {type(spec).__name__}")
    if not isinstance(settings, StochasticSettings):
        raise TypeError(f"settings must be a StochasticSettings, got {type(settings).__name__}")
    if workers is not None and not (int(workers) == workers and workers >= 1):
        raise ValueError(f"workers = {workers!r} must be an integer >= 1")
    workers = int(workers or os.cpu_count() or 1)
    check_output_path(path, "out", (".nc",), overwrite=overwrite)
    check_scheduler(scheduler)
    # every node's flights must be a Newmark flight of >= 10 steps: refused here, before any work
    from trajdb.trajectory import check_physical

    e1, th, d = np.meshgrid(spec.axis("e1"), spec.axis("theta1"), spec.axis("d"), indexing="ij")
    check_physical(e1, th, d, particle_mass(d, physics), settings.integrator, physics.g)
    notify = notify or (lambda msg: print(f"trajdb: {msg}", file=sys.stderr, flush=True))
    if center is not None:
        check_center(spec, center)
    center_path = path.with_name(path.stem + ".center.nc")
    per_block = len(spec.e1) * len(spec.theta1) * len(spec.phi1) * int(settings.realisations)
    manifest = {"layout": STOCHASTIC_LAYOUT, "grid_toml": spec.to_toml(), "physics": physics.as_dict(),
                "stochastic": {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                               for k, v in settings.attrs().items()},
                "center_toml": center.to_toml() if center is not None else ""}

    def assemble(parts, db, workers_, label):
        from trajdb.database_files import _read_sessions

        sessions = _read_sessions(parts)
        attrs = {"trajdb_layout": STOCHASTIC_LAYOUT, "build_complete": 1, "n_nodes": spec.size,
                 "n_trajectories": spec.size * int(settings.realisations), "n_nodes_not_landed": db.n_not_landed,
                 "total_steps": db.total_steps,
                 "build_compute_seconds": round(sum(x.get("wall_s", 0.0) for x in sessions), 3),
                 "build_task_seconds": round(db.task_seconds, 3), "build_sessions": len(sessions),
                 "build_workers": workers_, "build_scheduler": str(label), **settings.attrs(),
                 "stochastic_seed_rule": "node i (flat C-order index over the grid) flies from "
                                         "Generator(PCG64(SeedSequence(stochastic_seed, spawn_key=(i,))))",
                 **physics.to_attrs(), "wind_profile": "log law, Eq. (1.13)", "grid_spec_toml": spec.to_toml(),
                 "channels": " ".join(CHANNELS), "phi1_zero_flown_degree": PHI_ZERO_FLOWN,
                 "center_grid_toml": center.to_toml() if center is not None else "none",
                 "comment": "per node: quantile functions of the scaled impact channels over "
                            "stochastic_realisations turbulent flights, and their empirical copula; phi1 < 0 by "
                            "mirror symmetry (phi0 and y_impact change sign)"}
        if center is not None:
            db.add_center(center_path)
        return db.finish(attrs, f"trajdb stochastic trajectory database: {spec.name}")

    plan = BuildPlan(manifest=manifest, open_file=lambda: _StochasticFile(spec, path, settings),
                     task=lambda b: (compute_stochastic_block, (spec, *b, settings, physics)), assemble=assemble,
                     per_block=per_block, variables=_VARIABLES)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(path, exc) from None
    with _build_lock(path):
        if center is not None and not _center_ok(center_path, center, physics):
            build_database(center, center_path, method=settings.integrator, scheduler=scheduler, workers=workers,
                           physics=physics, progress=progress, overwrite=True, notify=notify)
        out = run_blocks(spec, path, plan, scheduler, workers, progress, keep_parts, None, False, notify, tqdm)
    if center is not None:
        center_path.unlink(missing_ok=True)
    return out


def _center_ok(path: Path, center: GridSpec, physics: Physics = DEFAULT_PHYSICS) -> bool:
    """A complete deterministic database of grid ``center`` and ``physics`` at ``path`` (a resumed build
    keeps it)."""
    from trajdb.database import database_grid

    try:
        with open_database(path, remember=False) as ds:
            return database_grid(ds) == center and Physics.from_attrs(ds.attrs) == physics
    except (OSError, ValueError):
        return False


def open_stochastic_database(path):
    """Open a stochastic database (xarray, loaded), checking its layout and completeness."""
    import xarray as xr

    from trajdb.io import NETCDF_LOCK

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"database {str(path)!r} does not exist (build it with `trajdb build`)")
    with NETCDF_LOCK:
        try:
            ds = xr.open_dataset(path, engine="netcdf4").load()
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"{path} is not a readable NetCDF file (truncated or corrupt?): {exc}") from None
    if ds.attrs.get("trajdb_layout") != STOCHASTIC_LAYOUT:
        raise ValueError(f"{path} is not a trajdb stochastic database (trajdb_layout = "
                         f"{ds.attrs.get('trajdb_layout')!r}, expected {STOCHASTIC_LAYOUT!r})")
    if int(ds.attrs.get("build_complete", 0)) != 1:
        raise ValueError(f"{path} is an incomplete build")
    missing = [v for v in _VARIABLES if v not in ds]
    if missing:
        raise ValueError(f"{path}: missing variable(s) {missing}")
    return ds


def open_center(path):
    """The deterministic database of the group ``center`` of a stochastic database (loaded), or None."""
    import netCDF4
    import xarray as xr

    from trajdb.io import NETCDF_LOCK

    with NETCDF_LOCK:
        with netCDF4.Dataset(path) as nc:
            if "center" not in nc.groups:
                return None
        return xr.open_dataset(path, engine="netcdf4", group="center").load()


def is_stochastic_database(path) -> bool:
    """True for a NetCDF file of the stochastic layout (the attribute alone is read)."""
    import netCDF4

    from trajdb.io import NETCDF_LOCK

    with NETCDF_LOCK, contextlib.suppress(OSError), netCDF4.Dataset(path) as nc:
        return getattr(nc, "trajdb_layout", None) == STOCHASTIC_LAYOUT
    return False



