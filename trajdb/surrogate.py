"""``TrajectoryLookup``: the trajectory function by interpolation in a database.

The simulators of Algorithms 2 and 3 need the impact state of every ejected
grain.  Instead of integrating Eq. (2.1) each time they query a trajectory
database built by :func:`trajdb.database.build_database`.

Interpolation (multilinear, numba-compiled) is done in the variables in which
the trajectory function is smooth:

* inputs: log e1, theta1, phi1, log d, ustar, log z0;
* outputs, scaled by the closed-form vacuum flight of the same ejection
  (speed v = sqrt(2 e1 / m), flight time T = 2 v cos th1 / g, apex
  H = (v cos th1)^2 / 2g), which carries most of their variation:
  log(e0 / e1); the impact direction as a unit vector
  (sin th0 cos ph0, sin th0 sin ph0, cos th0), smooth across phi0 = +-180;
  t_impact / T; x_impact / (v sin th1 T); y_impact / (v sin th1 T); z_max / H.

phi1 in [-180, 0) is answered by mirror symmetry about the wind axis
(y_impact and phi0 change sign).  An axis of length one (a single z0, say)
is matched exactly: a query must equal its value (to 1e-9 relative).

z0 is never interpolated: a query's z0 must equal one of the database's (to
1e-9 relative).  Linear interpolation in log z0 is too coarse at any
affordable spacing: interpolating log e0 in log z0 alone errs by p99 4.1 %
at 2 nodes a decade, 1.1 % at 4 (2,000 random ejections; the impact energy
bends with z0 where the hop is as high as z0).  Each z0 slab of a database
is a lookup of its own (:mod:`trajdb.lookup_z0`; its table one block of the
packed table): results at a z0 are those of a database of it alone, bit
for bit.

Outside the grid the ``outside`` policy decides: ``"raise"`` (default, a
``ValueError`` naming the axis, the value and the range), ``"nan"`` (NaN
values with ``status = 3``) or ``"integrate"`` (those points alone are
integrated directly: a hybrid model).

Both this lookup and :class:`trajdb.trajectory.DirectTrajectories` offer
``.impact(e1, theta1, phi1, d, ustar, z0) -> Dataset``, the
:class:`~trajdb.trajectory.TrajectoryModel` face the simulators take.

Speed (the kernels are :mod:`trajdb.lookup_kernels`): a run that
holds d, u* and z0 fixed (every monodisperse study) is answered from the
database pre-interpolated there, a table of (e1, theta1, phi1) that stays in
cache: :meth:`TrajectoryLookup.fixed`, or automatically for a batch at one
(d, u*, z0) large enough to pay for it (decided per batch, not by history).  ``impact_arrays(..., fields=...)``
computes only the outputs asked for.  Large batches over the whole table are
taken in the order of their cells.  A database opened by path gets its packed
table from a cache file, checked against its checksum and read into private memory
(:mod:`trajdb.lookup_cache`; ``cache=False`` builds a private one).  Every path gives the same results, to
rounding (~1e-15 relative; the general path is within 1-2 ulp of the plain
multilinear interpolation with glibc's exp, log, atan2, sin and cos).

First call: every packed table is read-only (built, cached or
pre-interpolated), so each kernel has one signature per path, and a lookup
loads (once per installation: compiles) its paths' kernels when it is opened
(:meth:`TrajectoryLookup._warm`), and where the sorted path is taken sets up
its work arrays (:func:`~trajdb.lookup_args.reserve_scratch`: a batch is
sorted in pieces of 2^20 queries, ~127 MiB a thread): a first large call
costs what a later one does.  Before, a table of another writability
recompiled the kernel in the first call; then the work arrays, fresh memory,
cost a first call 0.3-0.7 s of system time on the benchmark machine.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import xarray as xr

from trajdb import lookup_kernels as K
from trajdb.grid import AXES
from trajdb.lookup_args import (LOOKUP_FIELDS, _STEPS, _column, _columns, _field_rows, _single_value,
                               release_scratch, reserve_scratch, run_sorted)
from trajdb.lookup_fixed import FixedLookup, _FixedSpec
from trajdb.lookup_z0 import answer_by_z0, z0_index
from trajdb.physics import Physics, particle_mass
from trajdb.trajectory import (OUTPUT_VARIABLES, STATUS_ATTRS, VARIABLE_ATTRS, DirectTrajectories,
                               check_inputs, result_dims)

__all__ = ["TrajectoryLookup", "FixedLookup", "STATUS_OUTSIDE", "OUTSIDE_POLICIES", "LOOKUP_FIELDS", "release_scratch"]

log = logging.getLogger(__name__)

#: status of a query outside the grid under ``outside="nan"``
STATUS_OUTSIDE = 3
OUTSIDE_POLICIES = ("raise", "nan", "integrate")
LOOKUP_STATUS_ATTRS = dict(STATUS_ATTRS)
LOOKUP_STATUS_ATTRS.update(
    flag_values=np.array([0, 1, 2, 3], dtype=np.int8),
    flag_meanings="landed not_landed_within_t_max step_size_failure outside_database_grid",
    comment="lookup: status 1 where an interpolation node did not land; 3 outside the grid (outside='nan')",
)

_LOG_AXES = {"e1": True, "theta1": False, "phi1": False, "d": True, "ustar": False, "z0": True}
_CHANNELS = ("log_gain", "ux", "uy", "uz", "t_over_tvac", "x_over_vac", "y_over_vac", "zmax_over_hvac")
_EXACT_RTOL = 1e-9
#: queries at one (d, u*, z0) are answered from a table pre-interpolated there (``TrajectoryLookup.fixed``)
#: when one batch holds this many of them per node of the table
_AUTO_FIXED_PER_NODE = 1.0
_FIXED_CACHE = 8
#: a batch of at least _SORT_MIN queries on a table of at least _SORT_TABLE_BYTES (larger than the caches) is
#: taken in the order of its cells (:func:`trajdb.lookup_kernels.sort_queries`), so the table is read from cache
_SORT_MIN = 150_000
_SORT_TABLE_BYTES = 8 << 20


# --------------------------------------------------------------------------
# The lookup
# --------------------------------------------------------------------------

#: Interpolation accuracy of the grids shipped in pipelines/, measured with ``trajdb validate`` (5,000 random
#: off-grid ejections of the simulators' domain against direct integration; README, "The trajectory lookup")
MEASURED_ACCURACY = {
    "surrogate": "z0 = 1e-3 m: e0 error median 0.13 %, p99 0.87 %, max 1.25 %; theta0 max 0.23 degree; t_impact p99 "
                 "0.14 %; z0 = 8.07e-6 m: e0 error median 0.34 %, p99 0.96 %, max 1.52 %; theta0 max 0.18 degree; "
                 "t_impact p99 0.14 % (trajdb validate, 5000 random ejections at each z0 against direct integration)",
    "table21": "e0 error median 0.72 %, p99 11.5 %, max 15.1 %; theta0 max 3.3 degree; t_impact p99 2.2 % "
               "(trajdb validate, 5000 random ejections against direct integration): the thesis's grid is too "
               "coarse for the lookup, use data/surrogate.nc",
}


class TrajectoryLookup:
    """The trajectory function of a database, by multilinear interpolation.

    Parameters
    ----------
    database : str, Path or xarray.Dataset
        A database from :func:`trajdb.database.build_database` (opened with
        :func:`~trajdb.database.open_database` when a path).
    method : {"linear"}
        Interpolation method (multilinear in the transformed variables).
    outside : {"raise", "nan", "integrate"}
        Policy for queries outside the grid (see the module docstring).
    direct : TrajectoryModel, optional
        Used by ``outside="integrate"``; default
        ``DirectTrajectories(method="adaptive")`` with the database's physics.
    parallel : bool
        Spread large queries over all cores (default False: one core, as the
        samplers call it from their own loops).
    cache : bool
        For a database given by path: take the packed table from the cache
        of :mod:`trajdb.lookup_cache` (written on first use), checked against
        its checksum and read into private memory (default True; the folder's
        ``TRAJDB_CACHE_DIR=none`` turns it off everywhere).  The results are
        the same either way, to the bit.  ``table_source`` says which it was.
    """

    def __init__(self, database, method: str = "linear", outside: str = "raise", direct=None,
                 parallel: bool = False, cache: bool = True):
        from trajdb import lookup_cache
        from trajdb.database import open_database

        if method != "linear":
            raise ValueError(f"method = {method!r} is not known; allowed: 'linear'")
        if outside not in OUTSIDE_POLICIES:
            raise ValueError(f"outside = {outside!r}; allowed: {', '.join(OUTSIDE_POLICIES)}")
        cached_table = cache_file = None
        self.table_source = "built in memory"
        self._parts = None  # one lookup per z0 slab, where the database holds several z0
        if isinstance(database, (str, Path)):
            self.path = str(database)
            with open_database(database, remember=cache) as ds:
                # the packed table from the cache (checked, read into private memory) when it is there:
                # then only the coordinates, attributes and status are read from the file
                cache_file = lookup_cache.table_path(database, ds.attrs) if cache else None
                shape = (int(np.prod([ds.sizes[ax] for ax in AXES])), len(_CHANNELS))
                cached_table = lookup_cache.load_table(cache_file, shape, K.aligned_empty)
                if cached_table is None:
                    ds = ds.load()
                else:
                    ds = ds[["status"]].load()
        elif isinstance(database, xr.Dataset):
            self.path = database.encoding.get("source", "<in-memory dataset>")
            ds = database
            missing = [v for v in OUTPUT_VARIABLES if v not in ds]
            if missing:
                raise ValueError(f"database is missing variable(s) {missing}")
        else:
            raise TypeError(f"database must be a path or an xarray.Dataset, got {type(database).__name__}")
        self.method = method
        self.outside = outside
        self.parallel = parallel
        self.attrs = dict(ds.attrs)
        self._direct = direct
        ds = ds.transpose(*AXES)
        self.axes = {ax: ds[ax].values.astype(float) for ax in AXES}
        for ax, v in self.axes.items():
            if len(v) > 1 and not np.all(np.diff(v) > 0):
                raise ValueError(f"database axis {ax} is not strictly increasing")
        self._phi_mirror = bool(self.axes["phi1"][0] >= 0.0)
        (self._build_table if len(self.axes["z0"]) == 1 else self._build_parts)(ds, cached_table)
        if cached_table is not None:
            self.table_source = f"read from {cache_file}"
        elif cache_file is not None and lookup_cache.store_table(cache_file, self._table) is not None:
            self.table_source = f"built in memory, cached in {cache_file} (written now)"
        for part in self._parts or ():
            part.table_source = self.table_source

    # -- setup ---------------------------------------------------------------
    def _set_physics(self):
        self.physics = Physics.from_attrs(self.attrs)
        if not self.physics.g > 0:
            raise ValueError(f"physics_g = {self.physics.g!r}: the lookup needs gravity > 0")
        self._rho_s = float(self.physics.rho_sand)
        self._g = float(self.physics.g)

    def _build_table(self, ds, table=None):
        """The packed table (``table``: one read from the cache, of the database's outputs) and the grid."""
        self._set_physics()
        shape = ds.status.shape
        bad = ds.status.values != 0
        self.n_bad_nodes = int(bad.sum())
        self._table = table if table is not None else self._pack(ds, bad)
        self._table.flags.writeable = False  # one type of table for the kernels: one signature (see _warm)
        self._lengths = np.array(shape, dtype=np.int64)
        self._strides = np.array([int(np.prod(shape[k + 1:])) for k in range(6)], dtype=np.int64)
        self._taxes = [self._transform(ax, self.axes[ax]) for ax in AXES]
        lo, hi = [], []
        for ax in AXES:
            a = self.axes[ax]
            tol = _EXACT_RTOL * abs(a[0]) if len(a) == 1 else 1e-12 * (a[-1] - a[0])
            lo.append(a[0] - tol)
            hi.append(a[-1] + tol)
        self._lo = np.array(lo)
        self._hi = np.array(hi)
        self._ip, self._fp, self._axis, self._bins = K.pack_grid(self._taxes, self._strides, self._lo, self._hi,
                                                                 self._rho_s, self._g)
        self._fixed_cache = {}
        self._act = K.active_axes(self._ip)
        # the queries at one (d, u*, z0) pay for its pre-interpolated table from this many on
        self._auto_fixed_min = _AUTO_FIXED_PER_NODE * int(np.prod(self._lengths[:3]))
        self._warm()

    def _build_parts(self, ds, table=None):
        """A database of several z0: one lookup per z0 slab (:meth:`_part`), their tables contiguous blocks of
        one packed table (z0 slabs outermost; ``table``: one read from the cache)."""
        self._set_physics()
        n_z0 = len(self.axes["z0"])
        n_slab = int(np.prod([len(self.axes[ax]) for ax in AXES[:5]]))
        slabs = [ds.isel(z0=[k]) for k in range(n_z0)]
        if table is None:
            table = K.aligned_empty((n_z0 * n_slab, len(_CHANNELS)))
            for k, part in enumerate(slabs):
                self._pack(part, part.status.values != 0, out=table[k * n_slab:(k + 1) * n_slab])
        table.flags.writeable = False
        self._table = table
        self._parts = [self._part(part, k, table[k * n_slab:(k + 1) * n_slab]) for k, part in enumerate(slabs)]
        self.n_bad_nodes = sum(p.n_bad_nodes for p in self._parts)
        self._fixed_cache = {}

    def _part(self, ds, k, table):
        """The lookup of z0 slab ``k`` (``ds`` its slab of the database, ``table`` its block of the table)."""
        part = object.__new__(type(self))
        part.__dict__.update(path=self.path, method=self.method, outside=self.outside, parallel=self.parallel,
                             attrs=self.attrs, _direct=self._direct, table_source=self.table_source, _parts=None,
                             axes={**self.axes, "z0": self.axes["z0"][k:k + 1]}, _phi_mirror=self._phi_mirror)
        part._build_table(ds, table)
        return part

    def _warm(self):
        """Run each path this lookup's calls take (the plain and the sorted general path, the pre-interpolated
        table's; on all cores where ``parallel``) once on a query at the first node, so that numba loads
        their kernels from its cache now (~15 ms) -- or compiles them, once per installation --, sets up the
        sorted path's work arrays, and a first large call costs what a later one does."""
        q = [np.array([v[0]]) for v in self.axes.values()]
        consts = tuple(float(c[0]) for c in q[3:])
        rows, names = _field_rows(None)
        self.impact_arrays(*(np.repeat(c, 2) for c in q))  # the plain path, and the constant-column check
        if self._table.nbytes >= _SORT_TABLE_BYTES:
            reserve_scratch()
            self._run(self, *q[:3], consts, consts, rows, names, sort=True)
        spec = self._fixed_spec(*consts)
        self._fixed_cache.clear()
        if spec is not None:
            self._run(spec, *q[:3], consts, consts, rows, names, sort=False)

    def _pack(self, ds, bad, out=None):
        """One node's eight channels (see the module docstring) side by side: (n_nodes, 8), 64-byte lines
        (into ``out`` when given)."""
        th = np.deg2rad(ds.theta0.values)
        ph = np.deg2rad(ds.phi0.values)
        e1 = ds.e1.values[:, None, None, None, None, None]
        th1 = np.deg2rad(ds.theta1.values)[None, :, None, None, None, None]
        d = ds.d.values[None, None, None, :, None, None]
        v = np.sqrt(2.0 * e1 / particle_mass(d, self.physics))
        vz, vh = v * np.cos(th1), v * np.sin(th1)
        tvac = 2.0 * vz / self._g
        hvac = vz * vz / (2.0 * self._g)
        shape = ds.e0.shape
        # one node's eight channels side by side, on one 64-byte cache line
        table = K.aligned_empty(shape + (len(_CHANNELS),)) if out is None else out.reshape(shape + (-1,))
        with np.errstate(divide="ignore", invalid="ignore"):
            ch = [np.log(ds.e0.values / e1), np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th),
                  ds.t_impact.values / tvac, ds.x_impact.values / (vh * tvac),
                  ds.y_impact.values / (vh * tvac), ds.z_max.values / hvac]
            for c, values in enumerate(ch):
                table[..., c] = values
        table[bad] = np.nan
        return table.reshape(-1, len(_CHANNELS))

    @staticmethod
    def _transform(ax, v):
        v = np.ascontiguousarray(v, dtype=float)
        return K.log_array(v) if _LOG_AXES[ax] else v

    @property
    def nbytes(self) -> int:
        if self._parts is not None:
            return sum(p.nbytes for p in self._parts)
        return int(self._table.nbytes + self._axis.nbytes + self._bins.nbytes)

    def held_values(self, axis: str):
        """The values of ``axis`` a query must equal (z0: not interpolated), or None where it interpolates."""
        return tuple(float(v) for v in self.axes["z0"]) if axis == "z0" else None

    def ranges(self) -> dict[str, tuple[float, float]]:
        r = {ax: (float(v[0]), float(v[-1])) for ax, v in self.axes.items()}
        if self._phi_mirror:
            r["phi1"] = (-r["phi1"][1], r["phi1"][1])
        return r

    # -- queries -------------------------------------------------------------
    def impact(self, e1, theta1, phi1, d, ustar, z0) -> xr.Dataset:
        """Impact state of ejections (SI units, degrees), like :func:`trajdb.integrate`.

        Returns an :class:`xarray.Dataset` with e0, theta0, phi0, t_impact,
        x_impact, y_impact, z_max and status, broadcast like numpy.
        """
        check_inputs(e1=e1, theta1=theta1, phi1=phi1, d=d, ustar=ustar, z0=z0)
        return self._dataset(e1, theta1, phi1, d, ustar, z0, self.impact_arrays)

    def _dataset(self, e1, theta1, phi1, d, ustar, z0, query, **attrs):
        arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (e1, theta1, phi1, d, ustar, z0)))
        shape = arrays[0].shape
        res = query(*(np.array(a).ravel() for a in arrays))
        dims = result_dims(shape)
        data = {k: (dims, res[k].reshape(shape), dict(VARIABLE_ATTRS[k])) for k in LOOKUP_FIELDS}
        data["status"] = (dims, res["status"].reshape(shape), LOOKUP_STATUS_ATTRS)
        ds = xr.Dataset(data, coords={k: (dims, a, VARIABLE_ATTRS[k]) for k, a in zip(AXES, arrays)})
        ds.attrs.update({"trajectory_model": "TrajectoryLookup", "lookup_method": self.method,
                         "lookup_outside": self.outside, "database": self.path, **attrs})
        return ds

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None) -> dict[str, np.ndarray]:
        """Like :meth:`impact` for 1-D arrays, returning a dict of arrays (no xarray, no checks
        beyond the grid ranges): the fast path for samplers.

        ``fields`` (optional): the outputs to compute, a subset of :data:`LOOKUP_FIELDS`; ``status`` is
        always returned.  Where d, u* and z0 each hold one value (scalars, or arrays of equal values) the
        batch is answered from a table pre-interpolated at that (d, u*, z0), as :meth:`fixed` does, when
        that pays: when the batch holds at least as many queries as the table has nodes (the table is then
        cached; the results equal the general path's to rounding, ~1e-15 relative).  The choice depends on
        the batch alone, never on earlier queries, so results do not depend on a process's history.
        """
        if self._parts is not None:
            return answer_by_z0(self, e1, theta1, phi1, d, ustar, z0, fields)
        rows, names = _field_rows(fields)
        e1, theta1, phi1 = _columns(e1, theta1, phi1)
        n = e1.shape[0]
        consts = (_single_value(d, n), _single_value(ustar, n), _single_value(z0, n))
        if None not in consts and n >= self._auto_fixed_min:
            # decided by this batch alone (not by earlier queries), so a run's results do not depend on what
            # the process looked up before it, nor on the number of workers
            spec = self._fixed_spec(*consts)  # cached
            return self._run(spec, e1, theta1, phi1, consts, consts, rows, names)
        return self._run(self, e1, theta1, phi1, (d, ustar, z0), consts, rows, names)

    def fixed(self, d, ustar, z0) -> "FixedLookup":
        """This lookup at one (d [m], u* [m s-1], z0 [m]), as a run that holds them fixed queries it: the
        database pre-interpolated there into a table of (e1, theta1, phi1) that stays in cache (8 corners a
        query instead of up to 64).  The results equal this lookup's to rounding (~1e-15 relative)."""
        if self._parts is not None:
            k = int(z0_index(self.axes["z0"], np.array([float(z0)]))[0])
            if k >= 0:
                return FixedLookup(self._parts[k], d, ustar, z0)
        return FixedLookup(self, d, ustar, z0)

    # -- kernels' drivers ----------------------------------------------------
    def _run(self, grid, e1, theta1, phi1, dus, consts, rows, names, sort=None):
        """Run the kernel on ``grid`` (this lookup's or a fixed table's) and apply the outside policy (``sort``:
        take the sorted path or not; default: where it pays)."""
        if grid is self and self._parts is not None:  # a FixedLookup of this lookup at a z0 it does not hold
            return answer_by_z0(self, e1, theta1, phi1, *dus, names)
        n = e1.shape[0]
        cols = [np.array([c]) if c is not None else _column(a, n) for a, c in zip(dus, consts)]
        steps = _STEPS[tuple(c is None for c in consts)]
        q = [e1, theta1, phi1, *cols]
        out = np.empty((len(names), n))
        status = np.empty(n, dtype=np.int8)
        if sort if sort is not None else (n >= _SORT_MIN and grid._table.nbytes >= _SORT_TABLE_BYTES):
            # a large batch on a table larger than the caches: taken in the order of its cells, the results
            # gathered back from rows of one cache line a query
            n_out = run_sorted(lambda qs, o, st, m: self._kernel(grid, qs, steps, rows, o, st, m), q, steps,
                               self._phi_mirror, grid, out, status)
        else:
            n_out = self._kernel(grid, q, steps, rows, out, status, n)
        res = dict(zip(names, out))
        res["status"] = status
        if n_out:
            cols = [e1, theta1, phi1] + [c if c.shape[0] == n else np.full(n, c[0]) for c in cols]
            outside = status == STATUS_OUTSIDE
            if self.outside == "raise":
                self._raise_outside(cols, outside)
            elif self.outside == "integrate":
                sub = self._direct_model().impact_arrays(*(c[outside] for c in cols))
                for k in names + ["status"]:
                    res[k][outside] = sub[k]
        return res

    def _kernel(self, grid, q, steps, rows, out, status, n):
        args = (*q, steps, self._phi_mirror, grid._ip, grid._fp, grid._axis, grid._bins, grid._table, rows, out,
                status)
        return K.lookup_parallel(*args, grid._act) if self.parallel else K.lookup(*args, 0, n, grid._act)

    def _fixed_spec(self, d, ustar, z0):
        """The table pre-interpolated at (d, u*, z0) (cached), or None outside the grid."""
        key = (d, ustar, z0)
        spec = self._fixed_cache.get(key)
        if spec is not None or self._parts is not None:  # several z0: FixedLookup asks the slab's lookup
            return spec
        n_nodes = int(np.prod(self._lengths[:3]))
        raw = (d, ustar, z0)
        if any(not (self._lo[3 + k] <= raw[k] <= self._hi[3 + k]) for k in range(3)):
            return None
        x = (math.log(d), ustar, math.log(z0) if self._lengths[5] > 1 else 0.0)
        base = 0
        weights = [1.0]
        bases = [0]
        for k in range(3):
            i, w = K.locate(self._axis, self._bins, self._ip, self._fp, 3 + k, x[k])
            base += i * int(self._strides[3 + k])
            if self._lengths[3 + k] > 1:
                s = int(self._strides[3 + k])
                weights = [wc * (1.0 - w) for wc in weights] + [wc * w for wc in weights]
                bases = bases + [b + s for b in bases]
        table = K.aligned_empty((n_nodes, len(_CHANNELS)))
        K.reduce_fixed(self._table, self._strides[:3], self._lengths[:3], np.array(bases, dtype=np.int64) + base,
                       np.array(weights), table)
        table.flags.writeable = False
        n1, n2 = int(self._lengths[1]), int(self._lengths[2])
        taxes = self._taxes[:3] + [np.array([v]) for v in x]
        spec = _FixedSpec(table, *K.pack_grid(taxes, (n1 * n2, n2, 1, 0, 0, 0), self._lo, self._hi, self._rho_s,
                                              self._g))
        if len(self._fixed_cache) >= _FIXED_CACHE:
            self._fixed_cache.pop(next(iter(self._fixed_cache)))
        self._fixed_cache[key] = spec
        return spec

    def _raise_outside(self, cols, outside):
        ranges = self.ranges()
        for k, ax in enumerate(AXES):
            lo, hi = ranges[ax]
            v = cols[k][outside]
            if ax == "phi1":
                v = (v + 180.0) % 360.0 - 180.0
            bad = v[(v < self._lo[k] if ax != "phi1" else np.abs(v) > hi) | (v > self._hi[k])]
            if bad.size:
                units = VARIABLE_ATTRS[ax]["units"]
                what = f"= {lo!r}" if lo == hi else f"range [{lo!r}, {hi!r}]"
                raise ValueError(f"{ax} = {float(bad[0])!r} {units} is outside the database grid "
                                 f"({ax} {what}); use outside='integrate' or 'nan', or a database that covers it")
        raise ValueError("query outside the database grid")  # pragma: no cover

    def _direct_model(self):
        if self._direct is None:
            self._direct = DirectTrajectories(method="adaptive", physics=self.physics)
        return self._direct

    def lookup_accuracy(self) -> str:
        """The measured interpolation accuracy of this database, where its grid is one of the shipped grids
        (:data:`MEASURED_ACCURACY`, measured by ``trajdb validate``); otherwise how to measure it."""
        from trajdb.grid import GridSpec, load_grid
        from trajdb.paths import preset_path

        try:
            spec = GridSpec.from_toml(self.attrs["grid_spec_toml"])
            shipped = preset_path(f"{spec.name}.toml")
            known = spec.name in MEASURED_ACCURACY and shipped.is_file() and load_grid(shipped) == spec
        except (KeyError, ValueError, OSError):
            known = False
        if known:
            return MEASURED_ACCURACY[spec.name]
        return f"not measured for this grid: run `trajdb validate --database {self.path}`"

    def describe(self) -> dict[str, str]:
        """Kind, repr, the database path, how the database was made (``database_*``) and its accuracy."""
        desc = {"trajectory_model": type(self).__name__, "trajectory_model_repr": repr(self),
                "database": str(self.path), "lookup_accuracy": self.lookup_accuracy()}
        for k in ("title", "date_created", "trajdb_git_commit", "method"):
            if k in self.attrs:
                desc[f"database_{k}"] = str(self.attrs[k])
        return desc

    def __repr__(self):
        r = self.ranges()
        return (f"TrajectoryLookup({self.path!r}, method={self.method!r}, outside={self.outside!r}; "
                + ", ".join(f"{ax} [{lo:g}, {hi:g}]" for ax, (lo, hi) in r.items()) + ")")
