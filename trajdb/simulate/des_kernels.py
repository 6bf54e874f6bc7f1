"""Numba kernels of the discrete-event simulation (:mod:`trajdb.simulate.des`).

The engine's schedule and random stream are those of the pure-Python event
loop it replaced (same seed, same run, to the bit); only where the work is
done moved:

* the **event loop** (:func:`run_events`, here): the pending events in a
  binary heap, the streams of impact events of every root grain, the event
  log in preallocated arrays (the state: :mod:`trajdb.simulate.des_queue`).
  It runs until it needs Python (a pool of roots to grow or to draw, the
  lifetime table or the log to extend) and says which (``NEED_*``); all its
  state is in the arrays it is given, so the next call goes on where it
  stopped;
* one **generation** of a pool's growth and the **end of a growth**
  (:mod:`trajdb.simulate.des_growth`), with the impact model's own compiled
  kernels (:mod:`trajdb.impact.kernels`).

One difference from the Python loop, in runs it never finished: once every
started root's stream is complete up to T_final the loop ends (the Python
loop kept asking for a growth that could not come when the next event lay
beyond T_final); every run that ended is unchanged.

The names the engine uses are all here.
"""

from __future__ import annotations

from trajdb._jit import jit
from trajdb.impact.kernels import rng_pointers
from trajdb.simulate.des_growth import (GROWN, GROWN_BUDGET, NEED_FLIGHTS, finish_growth, generation,
                                        grow_generations, grow_pool, growth_window, land_select, launch_impacts,
                                        sort_by_root_then_time, valid_until)
from trajdb.simulate.des_queue import (F_CHECK, F_FLUID, F_TEND, I_HEAP, I_N, I_NEV, I_NEXT, I_NREC, I_POOL,
                                       I_SEQ, I_STOP, I_STORE, N_F, N_I, _sift_down, append_streams, heap_push,
                                       start_roots)

__all__ = ["run_events", "DONE", "NEED_GROW", "NEED_POOL", "NEED_LIFE", "NEED_SPACE", "STOP_T_FINAL",
           "STOP_PARTICLE_CAP", "STOP_EVENT_CAP", "rng_pointers", "finish_growth", "generation", "grow_generations", "grow_pool",
           "GROWN", "GROWN_BUDGET", "NEED_FLIGHTS", "growth_window",
           "land_select", "launch_impacts", "sort_by_root_then_time", "valid_until", "append_streams", "heap_push",
           "start_roots", "F_CHECK", "F_FLUID", "F_TEND", "I_HEAP", "I_N", "I_NEV", "I_NEXT", "I_NREC", "I_POOL",
           "I_SEQ", "I_STOP", "I_STORE", "N_F", "N_I"]

# what run_events returns
DONE = 0
NEED_GROW = 1
NEED_POOL = 2
NEED_LIFE = 3
NEED_SPACE = 4

STOP_T_FINAL = 0
STOP_PARTICLE_CAP = 1
STOP_EVENT_CAP = 2


# --------------------------------------------------------------------------
# The event loop
# --------------------------------------------------------------------------

@jit
def run_events(si, sf, life, t_final, cap, max_events, rf, ri, pi, s_t, s_i, h_t, h_i, rec_t, rec_c):
    """Handle events in time order until the run ends (``DONE``) or Python is needed (``NEED_*``).

    An impact changes N by N_ej - 1 and moves its root to the next event of
    its stream (or leaves it waiting for a growth); a fluid event adds a grain,
    schedules the next one 1 / f_wind(N) later and launches the next root.
    """
    N = si[I_N]
    n_rec = si[I_NREC]
    n_ev = si[I_NEV]
    check = sf[F_CHECK]
    code = DONE
    while True:
        t = h_t[0]
        if t > check and check < t_final:  # (every event up to T_final known once check >= T_final)
            code = NEED_GROW
            break
        if t > t_final:
            si[I_STOP] = STOP_T_FINAL
            sf[F_TEND] = t_final
            code = DONE
            break
        if n_rec >= rec_t.size:
            code = NEED_SPACE
            break
        g = h_i[0, 1]
        if g >= 0:  # an impact
            q = h_i[0, 2]
            k = s_i[q, 0]
            N += k - 1
            rec_t[n_rec] = t
            rec_c[n_rec] = k
            n_rec += 1
            nxt = s_i[q, 1]
            if nxt >= 0:
                h_t[0] = rf[0, g] + s_t[nxt]
                h_i[0, 0] = si[I_SEQ]
                si[I_SEQ] += 1
                h_i[0, 2] = nxt
                _sift_down(h_t, h_i, 0, si[I_HEAP])
            else:
                size = si[I_HEAP] - 1
                si[I_HEAP] = size
                if size > 0:
                    h_t[0] = h_t[size]
                    for r in range(3):
                        h_i[0, r] = h_i[size, r]
                    _sift_down(h_t, h_i, 0, size)
                if not pi[0, ri[4, g]]:
                    ri[3, g] = 1
                    ri[2, g] = q
        else:  # the fluid event
            if N + 1 >= life.size:
                code = NEED_LIFE
                break
            p = si[I_POOL]
            if p < 0 or si[I_NEXT] >= pi[3, p]:
                code = NEED_POOL
                break
            N += 1
            rec_t[n_rec] = t
            rec_c[n_rec] = -1
            n_rec += 1
            t_fluid = t + life[N]
            sf[F_FLUID] = t_fluid
            h_t[0] = t_fluid
            h_i[0, 0] = si[I_SEQ]
            si[I_SEQ] += 1
            _sift_down(h_t, h_i, 0, si[I_HEAP])
            sf[F_CHECK] = check
            start_roots(si, sf, t, 1, rf, ri, pi, s_t, h_t, h_i)
            check = sf[F_CHECK]
        n_ev += 1
        if N >= cap:
            si[I_STOP] = STOP_PARTICLE_CAP
            sf[F_TEND] = t
            code = DONE
            break
        if n_ev >= max_events:
            si[I_STOP] = STOP_EVENT_CAP
            sf[F_TEND] = t
            code = DONE
            break
    si[I_N] = N
    si[I_NREC] = n_rec
    si[I_NEV] = n_ev
    sf[F_CHECK] = check
    return code
