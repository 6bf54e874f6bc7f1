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

Outside the grid the ``outside`` policy decides: ``"raise"`` (default, a
``ValueError`` naming the axis, the value and the range), ``"nan"`` (NaN
values with ``status = 3``) or ``"integrate"`` (those points alone are
integrated directly: a hybrid model).

Both this lookup and :class:`trajdb.trajectory.DirectTrajectories` offer
``.impact(e1, theta1, phi1, d, ustar, z0) -> Dataset``, the
:class:`~trajdb.trajectory.TrajectoryModel` face the simulators take.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import xarray as xr
from numba import prange

from trajdb._jit import jit, jit_parallel
from trajdb.grid import AXES
from trajdb.physics import Physics, particle_mass, particle_mass_kernel
from trajdb.trajectory import (OUTPUT_VARIABLES, STATUS_ATTRS, VARIABLE_ATTRS, DirectTrajectories,
                               check_inputs, result_dims)

__all__ = ["TrajectoryLookup", "STATUS_OUTSIDE", "OUTSIDE_POLICIES"]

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


# --------------------------------------------------------------------------
# Kernel
# --------------------------------------------------------------------------

@jit
def _locate(axis, lo, n, x):
    """Cell index i (axis[lo+i] <= x <= axis[lo+i+1]) and weight of the upper node."""
    if n == 1:
        return 0, 0.0
    a = lo
    b = lo + n - 1
    if x <= axis[a]:
        return 0, 0.0
    if x >= axis[b]:
        return n - 2, 1.0
    while b - a > 1:  # binary search
        m = (a + b) >> 1
        if axis[m] <= x:
            a = m
        else:
            b = m
    return a - lo, (x - axis[a]) / (axis[a + 1] - axis[a])


@jit
def _vacuum(e1, th_deg, d, rho_s, g):
    """Speed, horizontal speed, flight time and apex height of the vacuum parabola."""
    v = math.sqrt(2.0 * e1 / particle_mass_kernel(d, rho_s))
    t = math.radians(th_deg)
    vz = v * math.cos(t)
    return v, v * math.sin(t), 2.0 * vz / g, vz * vz / (2.0 * g)


@jit
def _lookup_one(e1, th, ph, d, us, z0, mirror, axis, offsets, lengths, strides, lo, hi, table, out,
                wc, off, wd, rho_s, g):
    """Interpolate one query; write e0, theta0, phi0, t, x, y, z_max, status into ``out``.

    ``wc`` and ``off`` (length 64: corner weights and flat offsets) and
    ``wd`` (length 6: per-axis weights) are scratch arrays reused across queries.
    """
    # wrap phi1 into [-180, 180), then (-180, 180]; mirror phi1 < 0 onto the grid's half plane
    if ph < -180.0 or ph > 180.0:
        ph = (ph + 180.0) % 360.0 - 180.0
    if ph == -180.0:
        ph = 180.0
    flip = mirror and ph < 0.0
    if flip:
        ph = -ph
    raw = (e1, th, ph, d, us, z0)
    for k in range(6):
        if raw[k] < lo[k] or raw[k] > hi[k]:
            for c in range(7):
                out[c] = np.nan
            out[7] = 3.0  # outside the grid
            return
    x = (math.log(e1), th, ph, math.log(d), us, math.log(z0) if lengths[5] > 1 else 0.0)
    base = 0
    for k in range(6):
        i, w = _locate(axis, offsets[k], lengths[k], x[k])
        base += i * strides[k]
        wd[k] = w
    # corner weights and flat offsets, one active dimension at a time: 2^n_active corners
    wc[0] = 1.0
    off[0] = base
    cnt = 1
    for k in range(6):
        if lengths[k] == 1:
            continue
        w = wd[k]
        s = strides[k]
        for j in range(cnt):
            wc[j + cnt] = wc[j] * w
            wc[j] *= 1.0 - w
            off[j + cnt] = off[j] + s
        cnt *= 2
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
    for j in range(cnt):
        weight = wc[j]
        if weight == 0.0:
            continue
        f = off[j]
        a0 += weight * table[f, 0]
        a1 += weight * table[f, 1]
        a2 += weight * table[f, 2]
        a3 += weight * table[f, 3]
        a4 += weight * table[f, 4]
        a5 += weight * table[f, 5]
        a6 += weight * table[f, 6]
        a7 += weight * table[f, 7]
    if flip:
        a2 = -a2
        a6 = -a6
    v, vh, tvac, hvac = _vacuum(e1, th, d, rho_s, g)
    out[0] = e1 * math.exp(a0)
    out[1] = math.degrees(math.atan2(math.sqrt(a1 * a1 + a2 * a2), a3))
    p0 = math.degrees(math.atan2(a2, a1))
    out[2] = p0 + 360.0 if p0 <= -180.0 else p0
    out[3] = a4 * tvac
    out[4] = a5 * vh * tvac
    out[5] = a6 * vh * tvac
    out[6] = a7 * hvac
    out[7] = 1.0 if math.isnan(a0) else 0.0


_CHUNK = 4096


def _lookup_batch(e1, th, ph, d, us, z0, mirror, axis, offsets, lengths, strides, lo, hi, table, rho_s, g):
    n = e1.shape[0]
    out = np.empty((n, 8))
    n_chunks = (n + _CHUNK - 1) // _CHUNK
    for c in prange(n_chunks):
        wc = np.empty(64)
        off = np.empty(64, dtype=np.int64)
        wd = np.empty(6)
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            _lookup_one(e1[i], th[i], ph[i], d[i], us[i], z0[i], mirror, axis, offsets, lengths,
                        strides, lo, hi, table, out[i], wc, off, wd, rho_s, g)
    return out


_lookup_serial = jit(_lookup_batch)
_lookup_parallel = jit_parallel(_lookup_batch)


# --------------------------------------------------------------------------
# The lookup
# --------------------------------------------------------------------------

#: Interpolation accuracy of the grids shipped in pipelines/, measured with ``trajdb validate`` (5,000 random
#: off-grid ejections of the simulators' domain against direct integration; README, "The trajectory lookup")
MEASURED_ACCURACY = {
    "surrogate": "e0 error median 0.13 %, p99 0.93 %, max 1.25 %; theta0 max 0.23 degree; t_impact p99 0.15 % "
                 "(trajdb validate, 5000 random ejections against direct integration)",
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
    """

    def __init__(self, database, method: str = "linear", outside: str = "raise", direct=None,
                 parallel: bool = False):
        from trajdb.database import open_database

        if method != "linear":
            raise ValueError(f"method = {method!r} is not known; allowed: 'linear'")
        if outside not in OUTSIDE_POLICIES:
            raise ValueError(f"outside = {outside!r}; allowed: {', '.join(OUTSIDE_POLICIES)}")
        if isinstance(database, (str, Path)):
            self.path = str(database)
            with open_database(database) as ds:
                ds = ds.load()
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
        self._build_table(ds)

    # -- setup ---------------------------------------------------------------
    def _build_table(self, ds):
        self.physics = Physics.from_attrs(self.attrs)
        if not self.physics.g > 0:
            raise ValueError(f"physics_g = {self.physics.g!r}: the lookup needs gravity > 0")
        self._rho_s = float(self.physics.rho_sand)
        self._g = float(self.physics.g)
        th = np.deg2rad(ds.theta0.values)
        ph = np.deg2rad(ds.phi0.values)
        e1 = ds.e1.values[:, None, None, None, None, None]
        th1 = np.deg2rad(ds.theta1.values)[None, :, None, None, None, None]
        d = ds.d.values[None, None, None, :, None, None]
        v = np.sqrt(2.0 * e1 / particle_mass(d, self.physics))
        vz, vh = v * np.cos(th1), v * np.sin(th1)
        tvac = 2.0 * vz / self._g
        hvac = vz * vz / (2.0 * self._g)
        with np.errstate(divide="ignore", invalid="ignore"):
            ch = [np.log(ds.e0.values / e1), np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th),
                  ds.t_impact.values / tvac, ds.x_impact.values / (vh * tvac),
                  ds.y_impact.values / (vh * tvac), ds.z_max.values / hvac]
        ch = [np.broadcast_to(c, ds.e0.shape) for c in ch]
        bad = ds.status.values != 0
        table = np.stack(ch, axis=-1)
        table[bad] = np.nan
        self.n_bad_nodes = int(bad.sum())
        self._table = np.ascontiguousarray(table.reshape(-1, len(_CHANNELS)))
        shape = ds.e0.shape
        self._lengths = np.array(shape, dtype=np.int64)
        self._strides = np.array([int(np.prod(shape[k + 1:])) for k in range(6)], dtype=np.int64)
        taxes = [self._transform(ax, self.axes[ax]) for ax in AXES]
        self._offsets = np.cumsum([0] + [len(a) for a in taxes[:-1]]).astype(np.int64)
        self._axis = np.ascontiguousarray(np.concatenate(taxes))
        lo, hi = [], []
        for ax in AXES:
            a = self.axes[ax]
            tol = _EXACT_RTOL * abs(a[0]) if len(a) == 1 else 1e-12 * (a[-1] - a[0])
            lo.append(a[0] - tol)
            hi.append(a[-1] + tol)
        self._lo = np.array(lo)
        self._hi = np.array(hi)

    @staticmethod
    def _transform(ax, v):
        return np.log(v) if _LOG_AXES[ax] else np.asarray(v, float)

    @property
    def nbytes(self) -> int:
        return int(self._table.nbytes + self._axis.nbytes)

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
        arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (e1, theta1, phi1, d, ustar, z0)))
        shape = arrays[0].shape
        cols = [np.array(a).ravel() for a in arrays]
        res = self._query(cols)
        dims = result_dims(shape)
        data = {k: (dims, res[k].reshape(shape), dict(VARIABLE_ATTRS[k])) for k in OUTPUT_VARIABLES}
        data["status"] = (dims, res["status"].reshape(shape), LOOKUP_STATUS_ATTRS)
        ds = xr.Dataset(data, coords={k: (dims, a, VARIABLE_ATTRS[k]) for k, a in zip(AXES, arrays)})
        ds.attrs.update({"trajectory_model": "TrajectoryLookup", "lookup_method": self.method,
                         "lookup_outside": self.outside, "database": self.path})
        return ds

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0) -> dict[str, np.ndarray]:
        """Like :meth:`impact` for 1-D arrays, returning a dict of arrays (no xarray, no checks
        beyond the grid ranges): the fast path for samplers."""
        n = np.shape(e1)
        cols = [a if (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == n and a.flags.c_contiguous)
                else np.ascontiguousarray(np.broadcast_to(np.asarray(a, float), n))
                for a in (e1, theta1, phi1, d, ustar, z0)]
        return self._query([c.ravel() for c in cols])

    def _query(self, cols):
        cols = [np.ascontiguousarray(c, dtype=float) for c in cols]
        kern = _lookup_parallel if self.parallel else _lookup_serial
        out = kern(*cols, self._phi_mirror, self._axis, self._offsets, self._lengths, self._strides,
                   self._lo, self._hi, self._table, self._rho_s, self._g)
        res = {k: out[:, i] for i, k in enumerate(OUTPUT_VARIABLES)}
        res["status"] = out[:, 7].astype(np.int8)
        outside = res["status"] == STATUS_OUTSIDE
        if outside.any():
            if self.outside == "raise":
                self._raise_outside(cols, outside)
            elif self.outside == "integrate":
                sub = self._direct_model().impact_arrays(*(c[outside] for c in cols))
                for k in OUTPUT_VARIABLES:
                    res[k][outside] = sub[k]
        return res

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
