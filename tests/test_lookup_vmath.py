"""The lookup's hand-written pieces pinned to the plain versions over their whole input domain: the
branch-free atan2 (:mod:`trajdb.lookup_vmath`) to glibc's (through :mod:`math`) within 2 ulp; the vector
corner sum (:mod:`trajdb.lookup_ir`) to the plain loop of eight scalar sums, bit for bit; the prefetch hint
changes no value."""

import math

import numpy as np
import pytest
from numba import njit

from trajdb import lookup_ir as IR
from trajdb import lookup_vmath as VM

#: the tolerance of vatan2 against glibc, in units in the last place of glibc's result
MAX_ULP = 2.0


def _ulp_error(got, ref):
    ref = np.asarray(ref)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    ok = ~np.isnan(ref)
    return np.abs(got[ok] - ref[ok]) / np.spacing(np.abs(ref[ok]))


def _libm(f, *args):
    return np.array([f(*a) for a in zip(*(np.asarray(x, float).tolist() for x in args))])


@njit
def _apply_atan2(y, x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = VM.vatan2(y[i], x[i])
    return out


def test_vatan2_over_the_whole_plane():
    """Every direction (dense over the circle) at radii from 1e-300 to 1e300, the axes and the signed zeros."""
    rng = np.random.default_rng(4)
    a = np.concatenate([np.linspace(-math.pi, math.pi, 1_000_001), rng.uniform(-math.pi, math.pi, 200_000)])
    r = 10.0 ** rng.uniform(-300.0, 300.0, a.size)
    y, x = r * np.sin(a), r * np.cos(a)
    zs = [0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 1e300, -1e300]
    yy, xx = np.meshgrid(zs, zs)
    y = np.concatenate([y, yy.ravel(), [np.nan, 1.0]])
    x = np.concatenate([x, xx.ravel(), [1.0, np.nan]])
    got = _apply_atan2(y, x)
    ref = _libm(math.atan2, y, x)
    ulp = _ulp_error(got, ref)
    assert ulp.max() <= MAX_ULP, ulp.max()
    zero = ref == 0.0
    np.testing.assert_array_equal(np.signbit(got[zero]), np.signbit(ref[zero]))


@njit
def _corner_sums(flat, bases, off, wc, n_c):
    out = np.empty((bases.shape[0], 2, 8))
    for q in range(bases.shape[0]):
        v = IR.corner_sum(flat, bases[q], off, wc[q], n_c)
        for c in range(8):
            out[q, 0, c] = v[c]
        # the plain version: eight scalar sums over the corners of nonzero weight, in the same order
        for c in range(8):
            acc = 0.0
            for j in range(n_c):
                w = wc[q, j]
                if w != 0.0:
                    acc += w * flat[(bases[q] + off[j]) * 8 + c]
            out[q, 1, c] = acc
    return out


@pytest.mark.parametrize("n_act", [0, 1, 3, 5, 6])
def test_corner_sum_equals_the_plain_loop_bit_for_bit(n_act):
    """Random tables with NaN nodes and corners of zero weight (where a NaN node must not matter)."""
    rng = np.random.default_rng(n_act)
    n_nodes = 4000
    table = rng.standard_normal((n_nodes, 8)) * 10.0 ** rng.uniform(-20, 20, (n_nodes, 1))
    table[rng.random(n_nodes) < 0.05] = np.nan
    n_c = 1 << n_act
    off = np.sort(rng.choice(200, n_c, replace=False)).astype(np.int64)
    bases = rng.integers(0, n_nodes - 200, 3000).astype(np.int64)
    wc = rng.random((bases.size, n_c))
    wc[rng.random(wc.shape) < 0.3] = 0.0
    out = _corner_sums(table.reshape(-1), bases, off, wc, n_c)
    np.testing.assert_array_equal(out[:, 0], out[:, 1])
    assert np.isnan(out[:, 0]).any() and np.isfinite(out[:, 0]).any()


@njit
def _prefetched_sum(x):
    s = 0.0
    for i in range(x.shape[0]):
        IR.prefetch(x, min(i + 64, x.shape[0] - 1))
        s += x[i]
    return s


@njit
def _plain_sum(x):
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i]
    return s


def test_prefetch_is_a_hint_only():
    x = np.random.default_rng(0).standard_normal(100_000)
    assert _prefetched_sum(x) == _plain_sum(x)
