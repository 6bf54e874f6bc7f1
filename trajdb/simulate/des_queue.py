"""The state of the discrete-event engine's event loop (:mod:`trajdb.simulate.des_kernels`): its arrays,
the queue of pending events (a binary heap in arrays keyed on (absolute time, sequence number)) and the
streams of impact events of every root grain (linked lists in one flat store).

Array layouts (``g`` is a root's index over the run, ``q`` an event's index in
the store):

* ``rf[0, g]`` launch time t0 of root g (NaN before it starts), ``rf[1, g]``
  the relative time up to which its stream is complete;
* ``ri[0, g]`` first event (-1: none yet), ``ri[1, g]`` last event, ``ri[2, g]``
  last consumed event (-1: none), ``ri[3, g]`` 1 while the root waits for its
  stream to grow, ``ri[4, g]`` its pool;
* ``pi[0, p]`` 1 when pool p is fully grown, ``pi[1, p]`` roots started,
  ``pi[2, p]`` its first root, ``pi[3, p]`` its number of roots;
* ``s_t[q]`` event time relative to its root's launch, ``s_i[q, 0]`` N_ej,
  ``s_i[q, 1]`` the root's next event (-1: none yet);
* heap entry h: ``h_t[h]`` absolute time, ``h_i[h, 0]`` sequence number,
  ``h_i[h, 1]`` root (-1: the fluid event), ``h_i[h, 2]`` event in the store;
* the scalars in ``si`` / ``sf`` (indices ``I_*`` / ``F_*`` below).
"""

from __future__ import annotations

import numpy as np

from trajdb._jit import jit

# integer state
I_N = 0  # number of grains
I_SEQ = 1  # next sequence number
I_NEV = 2  # events handled
I_NREC = 3  # events recorded (= I_NEV)
I_HEAP = 4  # heap size
I_POOL = 5  # current pool (-1: none)
I_NEXT = 6  # next root of the current pool to start
I_STORE = 7  # events in the store
I_STOP = 8  # 0 t_final, 1 particle cap, 2 event cap
N_I = 9
# float state
F_FLUID = 0  # time of the pending fluid event
F_CHECK = 1  # time up to which every started root's stream is complete
F_TEND = 2  # end of the run
N_F = 3


# --------------------------------------------------------------------------
# The heap: entries ordered by (time, sequence number), unique keys
# --------------------------------------------------------------------------

@jit
def _sift_up(h_t, h_i, pos):
    """Move the entry at ``pos`` up to its place (a hole moves down instead of swaps)."""
    t = h_t[pos]
    q0 = h_i[pos, 0]
    q1 = h_i[pos, 1]
    q2 = h_i[pos, 2]
    while pos > 0:
        up = (pos - 1) >> 1
        tu = h_t[up]
        if t < tu or (t == tu and q0 < h_i[up, 0]):
            h_t[pos] = tu
            h_i[pos, 0] = h_i[up, 0]
            h_i[pos, 1] = h_i[up, 1]
            h_i[pos, 2] = h_i[up, 2]
            pos = up
        else:
            break
    h_t[pos] = t
    h_i[pos, 0] = q0
    h_i[pos, 1] = q1
    h_i[pos, 2] = q2


@jit
def _sift_down(h_t, h_i, pos, size):
    """Move the entry at ``pos`` down to its place."""
    t = h_t[pos]
    q0 = h_i[pos, 0]
    q1 = h_i[pos, 1]
    q2 = h_i[pos, 2]
    while True:
        c = 2 * pos + 1
        if c >= size:
            break
        tc = h_t[c]
        if c + 1 < size:
            tr = h_t[c + 1]
            if tr < tc or (tr == tc and h_i[c + 1, 0] < h_i[c, 0]):
                c += 1
                tc = tr
        if tc < t or (tc == t and h_i[c, 0] < q0):
            h_t[pos] = tc
            h_i[pos, 0] = h_i[c, 0]
            h_i[pos, 1] = h_i[c, 1]
            h_i[pos, 2] = h_i[c, 2]
            pos = c
        else:
            break
    h_t[pos] = t
    h_i[pos, 0] = q0
    h_i[pos, 1] = q1
    h_i[pos, 2] = q2


@jit
def heap_push(h_t, h_i, si, t, g, q):
    """Push (t, next sequence number, root g, store index q)."""
    pos = si[I_HEAP]
    h_t[pos] = t
    h_i[pos, 0] = si[I_SEQ]
    h_i[pos, 1] = g
    h_i[pos, 2] = q
    si[I_SEQ] += 1
    si[I_HEAP] = pos + 1
    _sift_up(h_t, h_i, pos)


# --------------------------------------------------------------------------
# Roots and their streams
# --------------------------------------------------------------------------

@jit
def start_roots(si, sf, t0, count, rf, ri, pi, s_t, h_t, h_i):
    """Launch up to ``count`` roots of the current pool at ``t0`` (stops when the pool is used up).

    Each gets its first known event queued (or waits for its stream to grow);
    ``sf[F_CHECK]`` becomes the min with the time up to which its stream is
    complete.  Returns the number launched.
    """
    p = si[I_POOL]
    done = 0
    while done < count and p >= 0 and si[I_NEXT] < pi[3, p]:
        j = si[I_NEXT]
        si[I_NEXT] = j + 1
        g = pi[2, p] + j
        rf[0, g] = t0
        pi[1, p] = j + 1
        valid = np.inf if pi[0, p] else t0 + rf[1, g]
        if valid < sf[F_CHECK]:
            sf[F_CHECK] = valid
        first = ri[0, g]
        if first >= 0:
            heap_push(h_t, h_i, si, t0 + s_t[first], g, first)
        elif not pi[0, p]:
            ri[3, g] = 1
            ri[2, g] = -1
        done += 1
    return done


@jit
def append_streams(si, g0, r, t, n, rf, ri, s_t, s_i, h_t, h_i):
    """Append a growth's new events (pool-local roots ``r`` ascending, then times) to the streams of the
    roots ``g0 + r``; a root that was waiting is queued at its next event, in ascending root order."""
    m = r.size
    used = si[I_STORE]
    for a in range(m):
        g = g0 + r[a]
        q = used
        used += 1
        s_t[q] = t[a]
        s_i[q, 0] = n[a]
        s_i[q, 1] = -1
        tail = ri[1, g]
        if tail >= 0:
            s_i[tail, 1] = q
        else:
            ri[0, g] = q
        ri[1, g] = q
        if (a == m - 1 or r[a + 1] != r[a]) and ri[3, g]:
            pos = ri[2, g]
            nxt = s_i[pos, 1] if pos >= 0 else ri[0, g]
            ri[3, g] = 0
            heap_push(h_t, h_i, si, rf[0, g] + s_t[nxt], g, nxt)
    si[I_STORE] = used
