"""A pool of root grains of the discrete-event simulation (:mod:`trajdb.simulate.des`): their subtrees,
grown by vectorised batches in time relative to each root, one generation at a time."""

from __future__ import annotations

import logging

import numpy as np

from trajdb.signals import defers_signals
from trajdb.simulate import des_kernels as K

__all__ = ["Pool", "FIRST_SLAB", "MAX_SLAB"]

logger = logging.getLogger(__name__)

#: first and largest time slab of a pool's growth [s]: how far ahead of the clock subtrees are grown
FIRST_SLAB = 1.0
MAX_SLAB = 1.0

_EMPTY_F = np.empty(0)
_EMPTY_I = np.empty(0, np.int64)
_EMPTY_S = np.empty(0, np.int8)
_EMPTY_F4 = np.empty((4, 0))
_EMPTY_F5 = np.empty((5, 0))
_NO_FLIGHTS = (_EMPTY_F, _EMPTY_F, _EMPTY_F, _EMPTY_F, _EMPTY_S)


class Pool:
    """The subtrees of ``k`` root grains (roots ``g0 .. g0 + k - 1`` of the run), grown by vectorised
    batches in time relative to each root.

    Root j's impact events (times relative to its launch, and N_ej) are
    appended to its stream in the engine's store, sorted, complete up to the
    relative time ``rf[1, g0 + j]``: every grain of the subtree that impacts
    before it has been flown and impacted.  :meth:`grow` extends them.  A
    root's start time ``rf[0, g0 + j]`` is set when the event loop launches
    it; before that, growth uses a lower bound of it (the next fluid event,
    then one 1/f0 per root), and nothing is grown past T_final.
    """

    def __init__(self, pid, g0, e1, th1, ph1, d, t_final, slab):
        k = e1.size
        self.pid, self.g0, self.k = pid, g0, k
        self.t_final = t_final
        # grains launched but not flown: roots, rows (launch time, e1, theta1, phi1, d) relative to the root
        self.u = (np.arange(k), np.stack([np.zeros(k), e1, th1, ph1, d]))
        # grains flown, not yet impacted: roots, rows (impact time, e0, theta0, phi0, d)
        self.p = (_EMPTY_I, _EMPTY_F5)
        # impacts computed beyond their root's grown time (kept back so that the streams stay sorted)
        self.staged = (_EMPTY_I, _EMPTY_F, _EMPTY_I)
        self.done = k == 0
        self.flights = 0
        self.slab = slab

    @defers_signals  # its loop calls kernels with the Generator's pointers: signals wait for its end
    def grow(self, eng, need, t_next):
        """Extend the started roots' streams a slab past the absolute time ``need`` [s].

        ``t_next`` is the time of the pending fluid event (the earliest start
        of the next root).  The new events go to the streams
        (:func:`~trajdb.simulate.des_kernels.finish_growth`), which queues the
        roots that were waiting for them.
        """
        if eng.compiled is not None:
            calls = self._grow_compiled(eng, float(need), float(t_next))
        else:
            calls = self._grow_generations(eng, need, t_next)
        self.flights += calls
        if not self.u[0].size and not self.p[0].size and not self.staged[0].size:
            self.done = True
            eng.pi[0, self.pid] = 1
        if calls < eng.target // 4:
            self.slab = min(2.0 * self.slab, MAX_SLAB)
        elif calls > eng.target:
            self.slab *= 0.5

    def _grow_compiled(self, eng, need, t_next):
        """The growth in one compiled call (:func:`~trajdb.simulate.des_growth.grow_pool`), the lookup's
        kernel flying the grains; a batch with a launch outside its grid is flown by the trajectory model
        (its ``outside`` policy) in between.  Returns the flights."""
        (ui, uf), (pi_, pf), (sr, st_, sn) = self.u, self.p, self.staged
        fl, fst, resume = _EMPTY_F4, _EMPTY_S, False
        horizon = bound = _EMPTY_F
        count = calls = 0
        while True:
            (code, horizon, bound, count, calls, ui, uf, pi_, pf, sr, st_, sn, eng.ev_r, eng.ev_t, eng.ev_n,
             eng.s_t, eng.s_i) = K.grow_pool(
                eng.si, eng.rf, eng.ri, eng.pi, eng.s_t, eng.s_i, eng.h_t, eng.h_i, self.pid, t_next, eng.min_life,
                float(self.t_final), need, float(self.slab), resume, horizon, bound, sr, st_, sn, ui, uf, pi_, pf,
                eng.budget, calls, count, fl, fst, *eng.fused, *eng.rng_ptr, eng.ev_r, eng.ev_t, eng.ev_n,
                *eng.compiled)
            if code != K.NEED_FLIGHTS:
                break
            *f, fst = eng.flights(uf)
            fl, fst, resume = np.stack(f), np.ascontiguousarray(fst, np.int8), True
        if code == K.GROWN_BUDGET:
            logger.debug("des: pool growth stopped at pool_budget = %d flights", eng.budget)
        self.u, self.p, self.staged = (ui, uf), (pi_, pf), (sr, st_, sn)
        return calls

    def _grow_generations(self, eng, need, t_next):
        """The growth with one call of the trajectory model and one of the generation kernel (or the impact
        model) per generation; returns the flights."""
        k, s, g0 = self.k, int(eng.pi[1, self.pid]), self.g0
        horizon, bound = K.growth_window(eng.rf, g0, k, s, float(t_next), eng.min_life, float(self.t_final),
                                         float(need), float(self.slab))
        count = eng.put_events(0, *self.staged)
        ui, uf = self.u
        pi_, pf = self.p
        calls = 0
        budget, fused = eng.budget, eng.fused
        while True:
            if ui.size:
                if calls and calls + ui.size > budget:
                    logger.debug("des: pool growth stopped at pool_budget = %d flights", budget)
                    break
                fl = eng.flights(uf)
                calls += ui.size
            else:
                fl = _NO_FLIGHTS
            if fused is not None:
                eng.room_events(count, count + pi_.size + ui.size)
                pi_, pf, hits, ui, uf = K.generation(*fl, ui, uf, horizon, bound, pi_, pf, *fused, *eng.rng_ptr,
                                                     eng.ev_r, eng.ev_t, eng.ev_n, count)
                if not hits:
                    break
                count += hits
                continue
            (s_i, s_f), (pi_, pf) = K.land_select(*fl, ui, uf, horizon, bound, pi_, pf)
            ui, uf = _EMPTY_I, _EMPTY_F5
            if not s_i.size:
                break
            res = eng.impact.impact(s_f[1], s_f[2], s_f[3], eng.rng, d0=s_f[4])
            count = eng.put_events(count, s_i, s_f[0], res.n_ejected)
            ui = s_i[res.parent]
            uf = np.stack([s_f[0][res.parent], res.e1, res.theta1, res.phi1, res.d])
        self.staged, self.p = eng.finish(g0, k, count, bound, horizon, ui, uf[0], pi_, pf)
        self.u = (ui, uf)
        return calls

