"""``trajectory_path``: the full path of one grain (every step), for figures and checks."""

from __future__ import annotations

import numpy as np
import xarray as xr

from trajdb.integrators import adaptive as _ad
from trajdb.impact.kernels import rng_pointers
from trajdb.integrators import newmark as _nm
from trajdb.integrators.newmark_turb import newmark_path_turb
from trajdb.kinematics import ejection_velocity
from trajdb.physics import DEFAULT_PHYSICS, Physics, drag_prefactor, particle_mass
from trajdb.trajectory import Integrator, _make_integrator, check_inputs, check_physical, check_wind, wind_attrs
from trajdb.turbulence import check_turbulence
from trajdb.wind import LOG_LAW

__all__ = ["trajectory_path"]

_LONG = {"u_fluct": "fluctuation of the fluid velocity seen along the wind",
         "w_fluct": "fluctuation of the fluid velocity seen, vertical"}


def trajectory_path(e1, theta1, phi1, d, ustar, z0, *, method: str | Integrator = "newmark",
                    physics: Physics | None = None, wind=None, turbulence=None, rng=None,
                    **method_params) -> xr.Dataset:
    """The full path of one grain: x, y, z and velocity over time.

    Newmark records every step; the adaptive method its accepted steps.  The
    last point is the impact (z = 0).  Scalars only.  ``turbulence`` (a
    :class:`~trajdb.turbulence.Turbulence`, with its Generator ``rng``; Newmark
    only) adds the Langevin fluctuations of the fluid velocity seen.

    Returns
    -------
    xarray.Dataset over the dimension ``time`` [s] with ``x``, ``y``, ``z``
    [m] and ``vx``, ``vy``, ``vz`` [m s-1]; with turbulence also ``u_fluct``,
    ``w_fluct`` [m s-1], the fluctuations of the fluid velocity seen.
    """
    physics = physics or DEFAULT_PHYSICS
    integrator = _make_integrator(method, method_params)
    check_inputs(e1=e1, theta1=theta1, phi1=phi1, d=d, ustar=ustar, z0=z0)
    for name, v in (("e1", e1), ("theta1", theta1), ("phi1", phi1), ("d", d), ("ustar", ustar), ("z0", z0)):
        if np.ndim(v) != 0:
            raise ValueError(f"{name}: trajectory_path takes scalars (one grain), got shape {np.shape(v)}")
    wind = check_wind(wind, z0)
    m = float(particle_mass(d, physics))
    check_physical(e1, theta1, d, m, integrator, physics.g)
    tp = check_turbulence(turbulence, rng, integrator.method)
    vx, vy, vz = (float(v) for v in ejection_velocity(e1, theta1, phi1, m))
    kdrag = float(drag_prefactor(d, physics))
    common = (float(d), float(ustar), float(z0), LOG_LAW if wind is None else wind.kernel_array())
    if tp is not None:
        dt = float(integrator.time_steps(d, e1))
        rec = newmark_path_turb(0.0, 0.0, 0.0, vx, vy, vz, *common, dt, kdrag, physics.nu_air, physics.kappa,
                                physics.g, integrator.t_max, tp, *rng_pointers(rng), True)
    elif integrator.method == "newmark":
        dt = float(integrator.time_steps(d, e1))
        rec = _nm.newmark_path(0.0, 0.0, 0.0, vx, vy, vz, *common, dt, kdrag,
                               physics.nu_air, physics.kappa, physics.g, integrator.t_max)
    else:
        rec = _ad.adaptive_path(0.0, 0.0, 0.0, vx, vy, vz, *common, kdrag, physics.nu_air,
                                physics.kappa, physics.g, integrator.t_max, integrator.rtol,
                                integrator.atol, int(min(integrator.max_steps, 1_000_000)))
    names = ("x", "y", "z", "vx", "vy", "vz", "u_fluct", "w_fluct")[: rec.shape[1] - 1]
    units = ("m", "m", "m", "m s-1", "m s-1", "m s-1", "m s-1", "m s-1")
    ds = xr.Dataset(
        {k: ("time", rec[:, i + 1], {"units": u, "long_name": _LONG.get(k, f"grain {k}")})
         for i, (k, u) in enumerate(zip(names, units))},
        coords={"time": ("time", rec[:, 0], {"units": "s", "long_name": "time since ejection"})},
    )
    ds.attrs.update(integrator.attrs())
    ds.attrs.update(wind_attrs(wind))
    if tp is not None:
        ds.attrs.update(turbulence.attrs())
    ds.attrs.update({"e1": float(e1), "theta1": float(theta1), "phi1": float(phi1), "d": float(d),
                     "ustar": float(ustar), "z0": float(z0)})
    return ds
