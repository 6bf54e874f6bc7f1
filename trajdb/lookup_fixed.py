"""``FixedLookup``: a :class:`~trajdb.surrogate.TrajectoryLookup` pre-interpolated at one (d, u*, z0)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from trajdb import lookup_kernels as K
from trajdb.lookup_args import _columns, _field_rows, _single_value
from trajdb.trajectory import check_inputs

if TYPE_CHECKING:  # pragma: no cover
    from trajdb.surrogate import TrajectoryLookup

__all__ = ["FixedLookup"]


class _FixedSpec:
    """The kernel's arrays for a table pre-interpolated at one (d, u*, z0): a grid whose d, u*, z0 axes hold
    one node each (so the kernel interpolates in e1, theta1, phi1 alone: 8 corners)."""

    __slots__ = ("_table", "_ip", "_fp", "_axis", "_bins", "_act")

    def __init__(self, table, ip, fp, axis, bins):
        self._table, self._ip, self._fp, self._axis, self._bins = table, ip, fp, axis, bins
        self._act = K.active_axes(ip)

    @property
    def nbytes(self) -> int:
        return int(self._table.nbytes + self._axis.nbytes + self._bins.nbytes)


class FixedLookup:
    """A :class:`TrajectoryLookup` at one (d, u*, z0): what a run that holds them fixed queries.

    Made by :meth:`TrajectoryLookup.fixed`.  The database is interpolated
    once at (d, u*, z0) into a table of (e1, theta1, phi1) (for
    ``data/surrogate.nc`` 7,030 nodes, 0.4 MiB: it stays in cache), and every
    query is a trilinear interpolation in it: 8 corners.  Results equal the
    full lookup's to rounding (~1e-15 relative; bit for bit where d, u* and
    z0 are grid nodes).  A :class:`~trajdb.trajectory.TrajectoryModel`:
    ``impact_arrays`` and ``impact`` take the same arguments as the full
    lookup's, and d, u*, z0 there must be the fixed values (or None).
    """

    def __init__(self, lookup: "TrajectoryLookup", d, ustar, z0):
        check_inputs(d=d, ustar=ustar, z0=z0)
        self.lookup = lookup
        self.d, self.ustar, self.z0 = float(d), float(ustar), float(z0)
        self._spec = lookup._fixed_spec(self.d, self.ustar, self.z0)  # None: outside the grid

    @property
    def nbytes(self) -> int:
        return self._spec.nbytes if self._spec is not None else 0

    def _check(self, name, value, fixed):
        if value is None:
            return
        v = _single_value(value, None)
        if v is None or not (abs(v - fixed) <= 1e-12 * abs(fixed)):
            got = float(np.ravel(np.asarray(value, float))[0]) if v is None else v
            raise ValueError(f"{name} = {got!r} is not this FixedLookup's {name} = {fixed!r}")

    def impact_arrays(self, e1, theta1, phi1, d=None, ustar=None, z0=None, fields=None) -> dict[str, np.ndarray]:
        """Like :meth:`TrajectoryLookup.impact_arrays` at the fixed (d, u*, z0)."""
        for name, v, f in (("d", d, self.d), ("ustar", ustar, self.ustar), ("z0", z0, self.z0)):
            self._check(name, v, f)
        rows, names = _field_rows(fields)
        e1, theta1, phi1 = _columns(e1, theta1, phi1)
        consts = (self.d, self.ustar, self.z0)
        if self._spec is None:
            return self.lookup._run(self.lookup, e1, theta1, phi1, consts, consts, rows, names)
        return self.lookup._run(self._spec, e1, theta1, phi1, consts, consts, rows, names)

    def kernel_grid(self):
        """What a compiled caller of the lookup's kernel (:func:`trajdb.lookup_kernels.lookup`, queries at the
        fixed (d, u*, z0) as length-1 arrays, steps (1, 1, 1, 0, 0, 0)) needs: (phi mirror, the packed grid and
        table, active axes), as :meth:`impact_arrays` passes them; None outside the grid (no table).  A query
        the kernel finds outside the grid is :meth:`impact_arrays`'s to answer (the ``outside`` policy)."""
        sp = self._spec
        if sp is None:
            return None
        return (bool(self.lookup._phi_mirror), sp._ip, sp._fp, sp._axis, sp._bins, sp._table, sp._act)

    def impact(self, e1, theta1, phi1, d=None, ustar=None, z0=None) -> xr.Dataset:
        """Like :meth:`TrajectoryLookup.impact` at the fixed (d, u*, z0)."""
        d = self.d if d is None else d
        ustar = self.ustar if ustar is None else ustar
        z0 = self.z0 if z0 is None else z0
        check_inputs(e1=e1, theta1=theta1, phi1=phi1, d=d, ustar=ustar, z0=z0)
        return self.lookup._dataset(e1, theta1, phi1, d, ustar, z0, self.impact_arrays,
                                    lookup_fixed=self._label())

    def ranges(self) -> dict[str, tuple[float, float]]:
        r = self.lookup.ranges()
        r.update(d=(self.d, self.d), ustar=(self.ustar, self.ustar), z0=(self.z0, self.z0))
        return r

    def _label(self):
        return f"d = {self.d!r} m, ustar = {self.ustar!r} m s-1, z0 = {self.z0!r} m"

    def describe(self) -> dict[str, str]:
        desc = self.lookup.describe()
        desc.update(trajectory_model=type(self).__name__, trajectory_model_repr=repr(self),
                    lookup_fixed=self._label())
        return desc

    def __repr__(self):
        return f"FixedLookup({self.lookup.path!r}, {self._label()}, outside={self.lookup.outside!r})"
