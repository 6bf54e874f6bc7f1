"""``StochasticLookup``: random impacts drawn from a stochastic trajectory database.

A query (e1, theta1, phi1, d, ustar, z0) and a ``numpy.random.Generator`` give one impact drawn from the
distribution the database holds around it (:mod:`trajdb.stochastic_db`):

1. draw order: ``rng.random((n, 9))``, one block of nine uniforms per query, in query order, so that a batch
   split in two (or answered on any number of threads) draws the same numbers;
2. the corners k of the query's cell get the multilinear weights w_k (in log e1, theta1, |phi1|, log d,
   ustar, log z0, as the deterministic lookup); the first uniform picks a corner with probability w_k, the
   second one of its M realisations, and the realisation's ranks r_c in the seven channels, each jittered
   uniformly within its bin by one of the seven others, give the levels u_c = (r_c + v_c) / M: the copula is
   the mixture of the corners' empirical copulas (exactly the node's own at a node);
3. each channel is F^-1(u) = sum_k w_k F_k^-1(u), the node quantile functions (piecewise linear between the
   stored levels) combined at the same level: the displacement (Wasserstein-2) interpolation of
   one-dimensional distributions, which keeps quantile functions monotone and, between two normal nodes,
   gives the normal of interpolated mean and standard deviation (the draws read the table in float32, each
   node's quantile function from its first level: :func:`trajdb.stochastic_kernels.kernel_quantiles`);
4. with a ``center`` (a deterministic database on a finer grid, :class:`~trajdb.surrogate.TrajectoryLookup`
   of it), the channel is shifted by the center's own interpolation error there, c(query) - sum_k w_k
   c(node k): the part of the quantile functions' variation over a cell that the mean-wind flight carries
   is then interpolated on the finer grid (a control variate; measured: README "Stochastic database");
5. the channels are unscaled by the drag-free flight of the query's own ejection
   (:func:`trajdb.stochastic_db.from_scaled`); phi1 < 0 by mirror symmetry (phi0, y_impact change sign).

A corner of weight 0 is not read, so a query on a node draws from that node alone.  A query whose cell has a
node of status 1 (a realisation that did not land) gets status 1 and NaN values.  Outside the grid: a
``ValueError`` naming the axis, the value and the range (``outside="raise"``) or status 3 and NaN
(``outside="nan"``).  The rows of a batch are independent, so the kernel's threads change nothing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from trajdb import stochastic_kernels as SK
from trajdb.checks import check_rng
from trajdb.grid import AXES
from trajdb.physics import Physics, particle_mass
from trajdb.surrogate import TrajectoryLookup
from trajdb.stochastic_db import CHANNELS, OUTPUTS, StochasticSettings, open_center, open_stochastic_database, to_scaled
from trajdb.trajectory import STATUS_ATTRS, VARIABLE_ATTRS, check_inputs, result_dims

__all__ = ["StochasticLookup"]

_LOG_AXES = SK.LOG_AXES
_EXACT_RTOL = 1e-9
STATUS_OUTSIDE = SK.STATUS_OUTSIDE
#: below this many queries a batch is drawn on one thread (the same numbers)
SERIAL_BELOW = 512


class StochasticLookup:
    """Random impacts from a stochastic database (module docstring): a
    :class:`~trajdb.trajectory.TrajectoryModel` whose queries draw from ``rng``.

    ``settings`` (:class:`~trajdb.stochastic_db.StochasticSettings`, None for a file that does not record them)
    and ``turbulence`` (its :class:`~trajdb.turbulence.Turbulence`) say how the database was built: a setup is
    checked against them (:func:`trajdb.setup.common.check_turbulence_model`).

    Parameters
    ----------
    database : str, Path or xarray.Dataset
        From :func:`trajdb.stochastic_db.build_stochastic_database`.
    rng : numpy.random.Generator
        The draws of every query (``impact(..., rng=other)`` uses another).
    outside : {"raise", "nan"}
    center : xarray.Dataset, optional
        The deterministic database of step 4 (default: the file's group ``center``, if any).
    use_center : bool
        False: no step 4 (the plain interpolation of the quantile functions; for comparison).
    """

    #: its answers are random draws (a simulator hands it the run's Generator: trajdb.setup.common.bind_run_rng)
    stochastic = True

    def __init__(self, database, rng: np.random.Generator | None = None, outside: str = "raise", center=None,
                 use_center: bool = True):
        if outside not in ("raise", "nan"):
            raise ValueError(f"outside = {outside!r}; allowed: raise, nan")
        if rng is not None:
            check_rng(rng)
        center_ds = None
        if isinstance(database, (str, Path)):
            self.path = str(database)
            ds = open_stochastic_database(database)
            center_ds = open_center(database) if center is None else None
        elif isinstance(database, xr.Dataset):
            self.path = database.encoding.get("source", "<in-memory dataset>")
            ds = database
        else:
            raise TypeError(f"database must be a path or an xarray.Dataset, got {type(database).__name__}")
        self.rng, self.outside = rng, outside
        self.attrs = dict(ds.attrs)
        self.physics = Physics.from_attrs(self.attrs)
        toml = self.attrs.get("stochastic_settings_toml")
        self.settings = StochasticSettings.from_toml(str(toml)) if toml is not None else None
        self.turbulence = self.settings.turbulence if self.settings is not None else None
        self.axes = {ax: ds[ax].values.astype(float) for ax in AXES}
        self._phi_mirror = bool(self.axes["phi1"][0] >= 0.0)
        shape = tuple(len(self.axes[ax]) for ax in AXES)
        nc = len(CHANNELS)
        self._qtab = np.ascontiguousarray(ds["quantile"].transpose(*AXES, "channel", "level").values
                                          .reshape(-1, nc, ds.sizes["level"]))
        self._ranks = np.ascontiguousarray(ds["rank"].transpose(*AXES, "realisation", "channel").values
                                           .reshape(-1, ds.sizes["realisation"], nc))
        self._bad = np.ascontiguousarray(ds["status"].transpose(*AXES).values.reshape(-1) != 0)
        self._lengths = np.array(shape, np.int64)
        self._strides = np.array([int(np.prod(shape[k + 1:])) for k in range(6)], np.int64)
        taxes = [np.log(self.axes[ax]) if lg else self.axes[ax] for ax, lg in zip(AXES, _LOG_AXES)]
        self._ax_vals = np.ascontiguousarray(np.concatenate(taxes))
        self._ax_off = np.concatenate([[0], np.cumsum(shape)]).astype(np.int64)
        center = center if center is not None else center_ds
        self.center = TrajectoryLookup(center) if (center is not None and use_center) else None
        self._cnode = np.zeros((self._qtab.shape[0], nc))
        if self.center is not None:
            g = np.meshgrid(*(self.axes[ax] for ax in AXES), indexing="ij")
            self._cnode = np.ascontiguousarray(self._center_channels(*(a.ravel() for a in g)).T)
        self._ktab, self._koff = SK.kernel_quantiles(self._qtab, self._cnode)  # the draws' form (float32 table)

    def _center_channels(self, e1, theta1, phi1, d, ustar, z0):
        """The center's channels (C, n) at ejections with phi1 >= 0 (NaN where it did not land)."""
        res = self.center.impact_arrays(e1, theta1, phi1, d, ustar, z0)
        ch = to_scaled(res, e1, theta1, d, self.physics)
        ch[:, res["status"] != 0] = np.nan
        return ch

    def ranges(self) -> dict[str, tuple[float, float]]:
        r = {ax: (float(v[0]), float(v[-1])) for ax, v in self.axes.items()}
        if self._phi_mirror:
            r["phi1"] = (-r["phi1"][1], r["phi1"][1])
        return r

    def _bounds(self):
        """(lo, hi, tol): each axis's first and last node and the tolerance of the inside test."""
        lo = np.array([self.axes[ax][0] for ax in AXES])
        hi = np.array([self.axes[ax][-1] for ax in AXES])
        tol = np.array([_EXACT_RTOL * abs(a[0]) if len(a) == 1 else 1e-12 * (a[-1] - a[0])
                        for a in (self.axes[ax] for ax in AXES)])
        return lo, hi, tol

    def kernel_tables(self):
        """The stochastic table as :func:`trajdb.stochastic_kernels.draw_at_state` takes it (``sto``)."""
        return (self._ax_vals, self._ax_off, self._lengths, self._strides, *self._bounds(), self._phi_mirror,
                self._ktab, self._ranks, self._bad, self._koff)

    def _raise_outside(self, cols, xs) -> None:
        """The error naming the first axis a query is outside of (``xs``: :func:`~trajdb.stochastic_kernels.
        prepare_queries`'s coordinates, ``cols`` the queries as given)."""
        lo, hi, tol = self._bounds()
        for k, ax in enumerate(AXES):
            ok = (xs[k] >= lo[k] - tol[k]) & (xs[k] <= hi[k] + tol[k])
            if not ok.all():
                a, b = self.ranges()[ax]
                what = f"= {a!r}" if a == b else f"range [{a!r}, {b!r}]"
                raise ValueError(f"{ax} = {float(cols[k][~ok][0])!r} {VARIABLE_ATTRS[ax]['units']} is outside the "
                                 f"stochastic database grid ({ax} {what})")

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None, rng=None) -> dict[str, np.ndarray]:
        """One random impact per query (1-D arrays), as a dict of arrays (every output, whatever ``fields``):
        the kernels of :mod:`trajdb.stochastic_kernels`, the center's channels from its own lookup."""
        rng = rng if rng is not None else self.rng
        check_rng(rng)
        cols = np.stack([np.ascontiguousarray(np.broadcast_to(np.asarray(a, float), np.shape(e1))).ravel()
                         for a in (e1, theta1, phi1, d, ustar, z0)])
        n = cols.shape[1]
        v = rng.random((n, SK.N_UNIFORMS))  # the draw order: one block per query, in query order
        q, xs = np.empty((6, n)), np.empty((6, n))
        inside, mirror = np.empty(n, bool), np.empty(n, bool)
        SK.prepare_queries(cols, *self._bounds(), self._phi_mirror, q, inside, mirror, xs)
        if not inside.all() and self.outside == "raise":
            self._raise_outside(cols, xs)
        ch = np.empty((n, len(CHANNELS)))
        status = np.empty(n, np.int8)
        cq = np.zeros((n, len(CHANNELS)))
        if self.center is not None and inside.any():
            # q[2]: phi1 wrapped and mirrored (not a log axis)
            cq[inside] = self._center_channels(cols[0][inside], cols[1][inside], q[2][inside],
                                               *(c[inside] for c in cols[3:])).T
        kernel = SK.draw_kernel if n >= SERIAL_BELOW else SK.draw_kernel_serial  # the same numbers
        kernel(q, self._ax_vals, self._ax_off, self._lengths, self._strides, self._ktab, self._ranks, self._bad,
               self._koff, cq, v, ch, status)
        out = np.empty((len(OUTPUTS), n))
        SK.finish_rows(ch, status, inside, mirror, cols[0], cols[1], particle_mass(cols[3], self.physics),
                       self.physics.g, out)
        res = dict(zip(OUTPUTS, out))
        res["status"] = status
        return res

    def impact(self, e1, theta1, phi1, d, ustar, z0, rng=None) -> xr.Dataset:
        """One random impact per ejection (SI units, degrees) as a Dataset, broadcast like numpy."""
        check_inputs(e1=e1, theta1=theta1, phi1=phi1, d=d, ustar=ustar, z0=z0)
        arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (e1, theta1, phi1, d, ustar, z0)))
        shape = arrays[0].shape
        res = self.impact_arrays(*(np.array(a).ravel() for a in arrays), rng=rng)
        dims = result_dims(shape)
        data = {k: (dims, res[k].reshape(shape), dict(VARIABLE_ATTRS[k])) for k in OUTPUTS}
        data["status"] = (dims, res["status"].reshape(shape), dict(STATUS_ATTRS))
        ds = xr.Dataset(data, coords={k: (dims, a, VARIABLE_ATTRS[k]) for k, a in zip(AXES, arrays)})
        ds.attrs.update({"trajectory_model": "StochasticLookup", "database": self.path})
        return ds

    def describe(self) -> dict[str, str]:
        desc = {"trajectory_model": type(self).__name__, "trajectory_model_repr": repr(self),
                "database": str(self.path)}
        for k in ("title", "date_created", "trajdb_git_commit", "stochastic_realisations", "stochastic_levels",
                  "turbulence_model"):
            if k in self.attrs:
                desc[f"database_{k}"] = str(self.attrs[k])
        return desc

    def __repr__(self):
        r = self.ranges()
        return (f"StochasticLookup({self.path!r}; " + ", ".join(f"{ax} [{lo:g}, {hi:g}]" for ax, (lo, hi) in r.items())
                + ")")
