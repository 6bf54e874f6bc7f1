"""Trajectory databases over a wind-state axis: the lookup path of saltation with wind feedback.

With feedback (:mod:`trajdb.simulate.saltation.feedback`) the wind a grain
flies in depends on how much stress the grains carry.  A *wind family*
labels the winds of one (d, u*, z0) by the surface friction velocity u*_s:
the grain-borne stress is tau_p(z) = rho_a (u*^2 - u*_s^2) s(z), with a fixed
shape s(z) (s(0) = 1) taken from Algorithm 1's steady profile
(:func:`trajdb.studies.lookup_feedback.family_from_saltation`), and the wind follows from the Kok &
Renno balance (:func:`trajdb.wind.profile_from_stress`); u*_s = u* is the log
law.  :func:`family_tables` integrates the trajectory database of every state
(each in its tabulated wind, the nodes of :func:`trajdb.database.compute_block`)
in memory and stacks them over the state; :func:`build_family` and
:func:`family_lookup` write that once, as one NetCDF file (``family.nc``) beside a
``family.json`` manifest, into a folder; :class:`FamilyLookup` interpolates in
u*_s as in the other axes (from the tables just built, the folder's file, or
the older layout of one database file per state), and
:meth:`FamilyLookup.set_wind_state` moves the state (the discrete-event
simulation with feedback does, as it runs).  Measured (242 um, u* = 0.5 m/s,
the coarse axes of :mod:`trajdb.studies.family_shape`, 6 states, a loaded 2-core
machine): 2.46 s built and written as one file against 2.91 s for one
database file per state read back, and the same lookup to the bit; reopened
from the one file in 0.12 s.  In the flux map the change halves the chains'
family time (below, :mod:`trajdb.studies.flux_map`).
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from trajdb._jit import jit
from trajdb.checks import check_array
from trajdb.params import Params, array, number, part, text
from trajdb.physics import DEFAULT_PHYSICS, Physics
from trajdb.wind import TabulatedWind, profile_from_stress

__all__ = ["WindFamily", "build_family", "FamilyLookup", "FamilyStates", "FAMILY_MANIFEST", "FAMILY_FILE", "family_folder",
           "ensure_family", "family_lookup", "family_tables"]

log = logging.getLogger(__name__)

FAMILY_MANIFEST = "family.json"


@dataclass(frozen=True, eq=False)
class WindFamily(Params):
    """The winds of one (d, u*, z0) labelled by u*_s (see the module docstring).

    Attributes
    ----------
    d, ustar, z0 : float [m], [m s-1], [m]
    dl : float [1]
        Spacing of the levels z_k = z0 (exp(k dl) - 1) of the shape.
    shape : array [1]
        s(z_k) = tau_p(z_k) / tau_p(0), s(0) = 1, in [0, 1].
    states : array [m s-1]
        The u*_s of the family's databases, strictly increasing, within [0, u*].
    physics : Physics
    """

    PREFIX = "family"

    d: float = number(units="m", lo=0.0, lo_open=True, doc="grain diameter")
    ustar: float = number(units="m s-1", lo=0.0, lo_open=True, doc="shear velocity u* far from the bed")
    z0: float = number(units="m", lo=0.0, lo_open=True, doc="aerodynamic roughness length")
    dl: float = number(units="1", lo=0.0, lo_open=True, doc="spacing of the levels in ln(z + z0)")
    shape: np.ndarray = array(units="1", lo=-10.0, hi=10.0, doc="s(z_k) = tau_p(z_k) / tau_p(0), clipped to [0, 1]")
    states: np.ndarray = array(units="m s-1", lo=0.0, doc="the u*_s of the databases, strictly increasing, <= u*")
    physics: Physics = part(DEFAULT_PHYSICS, doc="air and sand properties")
    source: str = text("", compare=False, doc="where the family came from (a folder), for messages")

    def check(self) -> None:
        shape = np.clip(self.shape, 0.0, 1.0)
        shape[0] = 1.0
        st = check_array("family.states", self.states, 0.0, self.ustar * (1 + 1e-12), units="m s-1")
        if st.size < 2 or np.any(np.diff(st) <= 0):
            raise ValueError(f"family.states must hold at least two strictly increasing u*_s, got {st.tolist()}")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "states", st)

    def profile(self, ustar_surface: float) -> TabulatedWind:
        """The wind at u*_s: tau_p = rho_a (u*^2 - u*_s^2) s(z)."""
        us = min(max(float(ustar_surface), 0.0), self.ustar)
        tau_p = self.physics.rho_air * (self.ustar ** 2 - us ** 2) * self.shape
        return profile_from_stress(tau_p, self.ustar, self.z0, self.dl, self.physics)

    def to_json(self) -> dict:
        return {"d": self.d, "ustar": self.ustar, "z0": self.z0, "dl": self.dl, "shape": self.shape.tolist(),
                "states": self.states.tolist(), "physics": self.physics.as_dict(), "source": self.source}

    @classmethod
    def from_json(cls, doc: dict) -> "WindFamily":
        return cls(d=doc["d"], ustar=doc["ustar"], z0=doc["z0"], dl=doc["dl"], shape=np.asarray(doc["shape"]),
                   states=np.asarray(doc["states"]), physics=Physics.from_mapping(doc["physics"]),
                   source=doc.get("source", ""))


def _state_file(k: int) -> str:
    return f"state_{k:03d}.nc"  # the older layout (one database per state), still read


#: The family's tables, one NetCDF file: the databases of every state stacked over ``ustar`` (= the u*_s).
FAMILY_FILE = "family.nc"
FAMILY_LAYOUT = "trajdb-wind-family-1"


def family_tables(family: WindFamily, *, e1, theta1, phi1, method: str = "adaptive", **method_params):
    """The databases of every state of ``family`` over the (e1 [J], theta1, phi1 [degree]) axes, integrated
    here and stacked into one in-memory Dataset over ``ustar`` (its values: the states' u*_s); the nodes are
    those :func:`trajdb.database.build_database` would write (the same :func:`~trajdb.database.compute_block`),
    without its parts, lock and per-state files."""
    import xarray as xr

    from trajdb.database import LAYOUT, compute_block
    from trajdb.database_files import DATABASE_VARIABLES, DERIVED_ATTRS
    from trajdb.grid import AXES, GridSpec
    from trajdb.trajectory import VARIABLE_ATTRS, Integrator, wind_attrs

    integrator = Integrator(method=method, **method_params)
    spec = GridSpec(e1=tuple(e1), theta1=tuple(theta1), phi1=tuple(phi1), d=(family.d,), ustar=(family.ustar,),
                    z0=(family.z0,), name="wind_family")
    blocks = [compute_block(spec, 0, 0, 0, integrator, family.physics, False, family.profile(us))
              for us in family.states]
    var_attrs = {**VARIABLE_ATTRS, **DERIVED_ATTRS}
    data = {k: (AXES, np.stack([b[k] for b in blocks], axis=-1)[:, :, :, None, :, None], var_attrs[k])
            for k in DATABASE_VARIABLES}
    coords = {ax: (ax, np.asarray(family.states if ax == "ustar" else spec.axis(ax), np.float64), var_attrs[ax])
              for ax in AXES}
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update({"trajdb_layout": LAYOUT, "trajdb_family_layout": FAMILY_LAYOUT,
                     "n_trajectories": int(spec.size * family.states.size),
                     "n_not_landed": int(sum(np.count_nonzero(b["status"]) for b in blocks)),
                     "total_steps": int(sum(int(b["_total_steps"]) for b in blocks)),
                     "build_task_seconds": round(float(sum(b["_seconds"] for b in blocks)), 3),
                     **integrator.attrs(), **family.physics.to_attrs(), **wind_attrs(family.profile(family.states[0])),
                     "grid_spec_toml": spec.to_toml(),
                     "comment": "the trajectory databases of a wind family, one per state u*_s (the ustar "
                                "coordinate), stacked (trajdb.family)"})
    return ds


def _write_family(family: WindFamily, tables, folder: Path) -> None:
    """``tables`` into ``folder/family.nc`` (zlib, one write), then the manifest: a folder with a manifest is
    complete."""
    from trajdb.database_files import COMPLEVEL
    from trajdb.io import write_netcdf

    folder.mkdir(parents=True, exist_ok=True)
    enc = {k: {"zlib": True, "complevel": COMPLEVEL, "shuffle": True} for k in tables.data_vars}
    write_netcdf(tables, folder / FAMILY_FILE, title="trajdb wind family", encoding=enc,
                 extra_attrs={"family_d_m": family.d, "family_ustar": family.ustar, "family_z0_m": family.z0,
                              "family_source": family.source})
    manifest = folder / FAMILY_MANIFEST
    tmp = manifest.with_name(f".{manifest.name}.tmp")
    tmp.write_text(json.dumps(family.to_json(), indent=1))
    tmp.replace(manifest)


def build_family(family: WindFamily, folder, *, e1, theta1, phi1, method: str = "adaptive",
                 scheduler="synchronous", workers: int | None = None, progress: bool = False,
                 overwrite: bool = False, **method_params) -> Path:
    """The databases of every state of ``family`` over the (e1 [J], theta1, phi1 [degree]) axes
    (:func:`family_tables`), written into ``folder`` as one file (``method_params``, e.g. ``rtol``, go to the
    integrator as in :func:`trajdb.database.build_database`).  ``scheduler``, ``workers`` and ``progress`` are
    accepted for the callers of the one-database-per-state build and ignored: a family is integrated in this
    process, one state after another."""
    folder = Path(folder)
    manifest = folder / FAMILY_MANIFEST
    if manifest.exists() and not overwrite:
        raise FileExistsError(f"{folder} already holds a wind family; pass overwrite=True to rebuild it")
    _write_family(family, family_tables(family, e1=e1, theta1=theta1, phi1=phi1, method=method, **method_params),
                  folder)
    return folder


def family_folder(root, family: WindFamily, axes, rtol) -> Path:
    """Where ``family`` built over ``axes`` to ``rtol`` is kept under ``root``: named by (d, u*) and a digest of
    everything it is built from (a changed shape, axis or tolerance never reuses a stale family)."""
    doc = {"family": {k: v for k, v in family.to_json().items() if k != "source"},
           "axes": {k: list(v) for k, v in axes.items()}, "rtol": rtol}
    digest = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:10]
    return Path(root) / f"d{family.d * 1e6:.0f}um_ustar{family.ustar:.3f}_{digest}"


def ensure_family(family: WindFamily, folder, axes, *, rtol, workers: int = 1, progress: bool = False) -> bool:
    """Build ``family`` into ``folder`` (adaptive integration to ``rtol``) unless it holds one already;
    True when it was there and is reused."""
    return family_lookup(family, folder, axes, rtol=rtol)[1]


def family_lookup(family: WindFamily, folder, axes, *, rtol, outside: str = "integrate") -> tuple["FamilyLookup", bool]:
    """The :class:`FamilyLookup` of ``family`` over ``axes`` (adaptive integration to ``rtol``) and True where
    ``folder`` held it already (opened from there); otherwise it is built in memory, written once into
    ``folder`` (kept for a rerun) and looked up from the tables in memory, not read back."""
    folder = Path(folder)
    if (folder / FAMILY_MANIFEST).is_file():
        return FamilyLookup(folder, outside=outside), True
    tables = family_tables(family, **axes, rtol=rtol)
    _write_family(family, tables, folder)
    return FamilyLookup(folder, outside=outside, tables=tables), False


def _open_family_file(path: Path, family: WindFamily):
    """The stacked tables of ``path`` (a :data:`FAMILY_FILE`), read into memory and checked against the
    manifest's states."""
    import xarray as xr

    from trajdb.database_files import DATABASE_VARIABLES
    from trajdb.io import NETCDF_LOCK

    with NETCDF_LOCK:
        try:
            with xr.open_dataset(path, engine="netcdf4") as ds:
                ds = ds.load()
        except Exception as exc:  # netCDF4/HDF5 raise OSError, ValueError, ...
            raise ValueError(f"{path} is not a readable NetCDF file (truncated or corrupt?): {exc}") from None
    missing = [v for v in DATABASE_VARIABLES if v not in ds.data_vars]
    if ds.attrs.get("trajdb_family_layout") != FAMILY_LAYOUT or missing:
        raise ValueError(f"{path} is not a trajdb wind family file (trajdb_family_layout = "
                         f"{ds.attrs.get('trajdb_family_layout')!r}, missing variables {missing})")
    if not np.array_equal(ds["ustar"].values, family.states):
        raise ValueError(f"{path}: its states {ds['ustar'].values.tolist()} are not the manifest's "
                         f"{family.states.tolist()}")
    return ds


class _StateDirect:
    """Direct integration in the wind of the family's current state (the lookup's outside policy)."""

    def __init__(self, family: WindFamily, owner: "FamilyLookup"):
        from trajdb.trajectory import DirectTrajectories

        self.family = family
        self.owner = owner
        self._direct = {}
        self._make = lambda us: DirectTrajectories(method="adaptive", physics=family.physics, parallel=False,
                                                   wind=family.profile(us))

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0):
        us = self.owner.ustar_surface
        if us not in self._direct:
            self._direct = {us: self._make(us)}  # keep one: the state moves on
        n = np.size(e1)
        return self._direct[us].impact_arrays(e1, theta1, phi1, d, np.full(n, self.family.ustar), z0)


@jit
def clamp_state(ustar_surface, lo, hi):
    """The state a family flies u*_s [m s-1] in: u*_s clamped to its states [lo, hi] (compiled: the
    discrete-event kernels with feedback move the state too)."""
    return min(max(ustar_surface, lo), hi)


class FamilyStates:
    """What every lookup over a wind family shares (:class:`FamilyLookup`, and the stochastic one of
    :mod:`trajdb.stochastic_family`): its physics, the moving state u*_s, the one check that queries are at the
    family's u*, the Dataset form of a query and the family's part of the provenance.  A subclass sets
    ``self.family`` (a :class:`WindFamily`), ``self.path`` and ``self.ustar_surface`` and defines
    ``impact_arrays``."""

    @property
    def physics(self):
        """The :class:`~trajdb.physics.Physics` the family was built with (a setup must have the same one,
        :func:`trajdb.setup.common.check_physics`)."""
        return self.family.physics

    def set_wind_state(self, ustar_surface: float) -> None:
        """Fly the next queries in the wind of u*_s [m s-1] (clamped to the family's states)."""
        self.ustar_surface = float(clamp_state(float(ustar_surface), float(self.family.states[0]),
                                               float(self.family.states[-1])))

    def _check_flow(self, ustar) -> None:
        u = np.ravel(np.asarray(ustar, float))
        if u.size and not (abs(u[0] - self.family.ustar) <= 1e-9 * self.family.ustar
                           and abs(u[-1] - self.family.ustar) <= 1e-9 * self.family.ustar):
            raise ValueError(f"ustar = {float(u[0])!r} m s-1 is not the wind family's u* = "
                             f"{self.family.ustar!r} m s-1")

    def impact(self, e1, theta1, phi1, d, ustar, z0, **kwargs):
        """:meth:`impact_arrays` as an xarray Dataset over ``trajectory``, with :meth:`describe` as attributes."""
        import xarray as xr

        res = self.impact_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in (e1, theta1, phi1, d, ustar, z0)),
                                 **kwargs)
        ds = xr.Dataset({k: ("trajectory", np.asarray(v)) for k, v in res.items()})
        ds.attrs.update(self.describe())
        return ds

    def wind_states(self) -> tuple[float, float]:
        return float(self.family.states[0]), float(self.family.states[-1])

    def _family_attrs(self, model: str) -> dict[str, str]:
        f = self.family
        return {"trajectory_model": model, "trajectory_model_repr": repr(self), "database": self.path,
                "wind_family_states": ", ".join(f"{v:g}" for v in f.states),
                "wind_family": f"d = {f.d:g} m, u* = {f.ustar:g} m/s, z0 = {f.z0:g} m; shape from {f.source or '?'}"}


class FamilyLookup(FamilyStates):
    """A :class:`~trajdb.trajectory.TrajectoryModel` over a wind family, at a state that can move.

    The family's databases are stacked into one table with the state u*_s as
    an axis, so a query is one multilinear interpolation in (log e1, theta1,
    phi1, u*_s) -- 16 corners, the (d, u*, z0) of the family being single
    values -- by the kernel of :class:`~trajdb.surrogate.TrajectoryLookup`
    (a large batch: 8 corners, from the table pre-interpolated at the current
    state, cached).  Queries must be at the family's d, u* and z0.

    Parameters
    ----------
    folder : path
        Made by :func:`build_family`.
    outside : {"raise", "nan", "integrate"}
        Beyond the (e1, theta1, phi1) grid; "integrate" flies those grains
        directly in the wind of the current state.
    """

    def __init__(self, folder, outside: str = "integrate", tables=None):
        import xarray as xr

        from trajdb.database import open_database
        from trajdb.surrogate import TrajectoryLookup

        self.path = str(folder)
        manifest = Path(folder) / FAMILY_MANIFEST
        if not manifest.is_file():
            raise FileNotFoundError(f"{str(folder)!r} holds no wind family ({FAMILY_MANIFEST} missing)")
        self.family = WindFamily.from_json(json.loads(manifest.read_text()))
        if tables is not None:  # the tables just built (family_lookup): nothing read back
            stacked = tables
        elif (Path(folder) / FAMILY_FILE).is_file():
            stacked = _open_family_file(Path(folder) / FAMILY_FILE, self.family)
        else:  # the older layout: one database per state
            parts = []
            for k, us in enumerate(self.family.states):
                with open_database(Path(folder) / _state_file(k)) as db:
                    parts.append(db.load().assign_coords(ustar=[float(us)]))
            stacked = xr.concat(parts, dim="ustar", combine_attrs="override")
        stacked.encoding["source"] = self.path
        self.ustar_surface = float(self.family.states[-1])
        direct = _StateDirect(self.family, self) if outside == "integrate" else None
        self._lookup = TrajectoryLookup(stacked, outside=outside, direct=direct)
        self._lookup.path = self.path

    def kernel_grid(self, ustar):
        """What the compiled lookup of a query at the current state needs (queries at the family's u*
        [m s-1], checked here): (phi mirror, the packed grid and table, active axes, the batch size from
        which :meth:`impact_arrays` answers from a pre-interpolated table instead, the states' bounds); None
        where the lookup's table is not one packed grid."""
        self._check_flow(ustar)
        lk = self._lookup
        if getattr(lk, "_parts", None) is not None:
            return None
        return (lk._phi_mirror, lk._ip, lk._fp, lk._axis, lk._bins, lk._table, lk._act, float(lk._auto_fixed_min),
                float(self.family.states[0]), float(self.family.states[-1]))

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None) -> dict[str, np.ndarray]:
        """Like :meth:`trajdb.surrogate.TrajectoryLookup.impact_arrays` (``fields``: the outputs to compute),
        at the current wind state."""
        self._check_flow(ustar)
        return self._lookup.impact_arrays(e1, theta1, phi1, d, self.ustar_surface, z0, fields=fields)

    def ranges(self) -> dict[str, tuple[float, float]]:
        r = self._lookup.ranges()
        r["ustar"] = (self.family.ustar, self.family.ustar)  # the state axis is internal
        return r

    def describe(self) -> dict[str, str]:
        return self._family_attrs("FamilyLookup")

    def __repr__(self):
        return f"FamilyLookup({self.path!r}, {self.family.states.size} states, u*_s = {self.ustar_surface:g})"
