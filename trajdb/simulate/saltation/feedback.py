"""Two-way coupling of Algorithm 1: the grains take momentum from the wind (Kok & Renno 2009).

The grain-borne shear stress tau_p(z) is the net downward flux of horizontal
grain momentum through the height z: every grain that crosses z downward
adds m vx, every grain that crosses it upward subtracts m vx, per unit bed
area and time.  The box kernels count the crossings of the levels
z_k = z0 (exp(k dl) - 1) (:func:`~trajdb.simulate.saltation.kernels.advance`,
:func:`~trajdb.simulate.saltation.kernels.launch`; a grain leaving the bed
crosses every level up to its start height, an impact every level down to
the bed).  The air carries the rest, tau_a(z) = rho u*^2 - tau_p(z), and the
wind follows from the mixing-length closure (:func:`trajdb.wind.profile_from_stress`).

Averaging.  One step of a 5 cm box holds a few hundred crossings, so the
per-step count is noisy.  :class:`WindFeedback` keeps an exponential moving
average of tau_p (:class:`trajdb.simulate.feedback.GrainStress`, shared with
the event loop) with time constant ``feedback.relax_time`` (default 0.1 s,
about 5-20 hops of a saltating grain, much shorter than the 1-3 s a run
takes to settle), and recomputes the wind from it after every step.  The
choice was tested on ``pipelines/feedback/quartz242.toml`` at u* = 0.5 m/s,
three seeds each (mean +- standard error):

============  ===================  ===================  ==============================
relax_time    Q [kg m-1 s-1]       u*_s [m s-1]         std of u*_s(t) in the window
============  ===================  ===================  ==============================
0 (none)      0.0417 +- 0.0001     0.2214 +- 0.0005     0.114 m s-1 (it flickers)
0.03 s        0.0455 +- 0.0000     0.1797 +- 0.0007     0.020 m s-1
0.1 s         0.0455 +- 0.0002     0.1795 +- 0.0006     0.009 m s-1
0.3 s         0.0455 +- 0.0001     0.1778 +- 0.0002     0.005 m s-1
============  ===================  ===================  ==============================

Without averaging the wind follows the count of single hops and the run is
biased (Q 8 % low, u*_s 23 % high: sqrt(max(tau_a, 0)) of a noisy tau_a);
from 0.03 s to 0.3 s the steady state does not depend on the choice.  Outputs report both the
average over the sampling window (unbiased: sums of all crossings) and the
relaxed profile over time.

The surface friction velocity u*_s = sqrt(max(tau_a(0), 0) / rho) drives the
fluid entrainment: no grain is lifted by the wind while u*_s is below the
fluid threshold of the setup's ``entrainment.onset`` (Eq. 1.2 or 1.3).
"""

from __future__ import annotations

import math

import numpy as np

from trajdb.simulate.feedback import GrainStress, surface_ustar
from trajdb.simulate.saltation.kernels import LEV_HEADER, LEV_N
from trajdb.wind import log_levels, profile_from_stress

__all__ = ["WindFeedback", "NO_LEVELS", "level_array"]

#: The level array of a run without feedback (the kernels count nothing).
NO_LEVELS = np.zeros(4)


def level_array(z0: float, z: np.ndarray, dl: float) -> np.ndarray:
    """The kernels' description of the stress levels z_k = z0 (exp(k dl) - 1) (:func:`trajdb.wind.log_levels`):
    [z0, ln z0, dl, n_levels, z_0, ..., z_{n-1}]."""
    lev = np.concatenate([[z0, math.log(z0), dl, float(len(z))], np.asarray(z, float)])
    assert int(lev[LEV_N]) == len(z) and lev.size == LEV_HEADER + len(z)
    return lev


class WindFeedback:
    """The grain-borne stress at the levels of the wind grid and the wind it leaves (one Algorithm 1 run).

    The counting, averaging and window sums are :class:`trajdb.simulate.feedback.GrainStress`'s;
    this class adds the levels, the wind profile and the recorded history.

    Parameters
    ----------
    cfg : SaltationConfig
        ``flow.feedback = "kok2009"``; ``[feedback]`` sets the grid and the averaging.
    """

    def __init__(self, cfg):
        fb = cfg.feedback
        self.physics = cfg.physics
        self.ustar = float(cfg.flow.ustar)
        self.z0 = float(cfg.flow.z0)
        self.z, self.dl = log_levels(self.z0, fb.z_top, fb.n_levels)
        self.lev = level_array(self.z0, self.z, self.dl)
        self.t_start = cfg.sampling.t_start
        self.stress = GrainStress(self.z.size, cfg.box.lx * cfg.box.ly, fb.relax_time)
        self.record_every = max(1, int(round(fb.record_dt / cfg.time.dt)))
        self.rec_t: list[float] = []
        self.rec_tau: list[np.ndarray] = []
        self.rec_u: list[np.ndarray] = []
        self._update_profile()

    @property
    def flux(self) -> np.ndarray:
        """m vx summed over the crossings of the current step [kg m s-1] (the kernels add to it in place)."""
        return self.stress.flux

    @property
    def relax_time(self) -> float:
        """Time constant of the running average [s]."""
        return self.stress.relax_time

    @property
    def tau_p(self) -> np.ndarray:
        """The running average of tau_p(z_k) [Pa]."""
        return self.stress.tau_p

    @property
    def ustar_surface(self) -> float:
        """u*_s of the running average [m s-1]."""
        return surface_ustar(float(self.tau_p[0]), self.ustar, self.physics)

    def _update_profile(self) -> None:
        self.profile = profile_from_stress(self.tau_p, self.ustar, self.z0, self.dl, self.physics)

    def kernel_array(self) -> np.ndarray:
        return self.profile.kernel_array()

    def end_step(self, dt: float, t: float, step_index: int) -> np.ndarray:
        """Fold this step's crossings into the averages; returns the new wind kernel array."""
        self.stress.end_interval(dt, t > self.t_start - 1e-12)
        self._update_profile()
        if step_index % self.record_every == 0:
            self.rec_t.append(t)
            self.rec_tau.append(self.tau_p.copy())
            self.rec_u.append(self.profile.u.copy())
        return self.profile.kernel_array()

    def window_mean(self) -> np.ndarray:
        """tau_p(z_k) averaged over the sampling window [Pa] (NaN before it starts)."""
        return self.stress.window_mean()

    # -- checkpoints ---------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        return {**self.stress.state(), "rec_t": np.array(self.rec_t),
                "rec_tau": np.array(self.rec_tau).reshape(-1, self.z.size),
                "rec_u": np.array(self.rec_u).reshape(-1, self.z.size)}

    def load(self, st: dict) -> None:
        self.stress.load(st)
        self.rec_t = [float(v) for v in np.atleast_1d(st["rec_t"])]
        self.rec_tau = [np.array(r) for r in np.atleast_2d(st["rec_tau"])] if len(self.rec_t) else []
        self.rec_u = [np.array(r) for r in np.atleast_2d(st["rec_u"])] if len(self.rec_t) else []
        self._update_profile()
