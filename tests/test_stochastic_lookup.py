"""The stochastic lookup on synthetic databases with closed forms: quantile interpolation, copula, draw order."""

import numpy as np
import pytest
import xarray as xr
from scipy.special import ndtri
from scipy.stats import kstest, norm

from trajdb.grid import AXES
from trajdb.physics import DEFAULT_PHYSICS
from trajdb.stochastic_db import CHANNELS, STOCHASTIC_LAYOUT, from_scaled, to_scaled
from trajdb.stochastic_lookup import StochasticLookup

E1 = (1e-8, 4e-8)
MEAN = np.array([[-1.0, 120.0, 0.0, 1.0, 1.5, 0.0, 0.8], [-0.5, 110.0, 5.0, 1.4, 2.5, 0.1, 0.9]])
STD = np.array([[0.2, 5.0, 3.0, 0.1, 0.3, 0.05, 0.1], [0.4, 2.0, 6.0, 0.3, 0.2, 0.15, 0.3]])


def synthetic(levels=257, ranks=None, tail=1e-6, m=200):
    """Two e1 nodes, every other axis one node; channel c at node k normal N(MEAN[k, c], STD[k, c]^2) (its
    quantile function at the levels, the end levels at the 1e-6 and 1 - 1e-6 quantiles); ``ranks`` (2, M, 7):
    the empirical copulas (default: independent permutations)."""
    lv = np.linspace(0.0, 1.0, levels)
    zq = ndtri(np.clip(lv, tail, 1 - tail))
    q = MEAN[:, :, None] + STD[:, :, None] * zq[None, None, :]
    shape = (2, 1, 1, 1, 1, 1)
    if ranks is None:
        g = np.random.default_rng(1)
        ranks = np.stack([np.stack([g.permutation(m) for _ in range(7)], axis=1) for _ in range(2)])
    ranks = np.asarray(ranks, np.int16)
    coords = {"e1": list(E1), "theta1": [40.0], "phi1": [0.0], "d": [3e-4], "ustar": [0.4], "z0": [1e-4],
              "level": lv}
    ds = xr.Dataset({"quantile": (AXES + ("channel", "level"), q.reshape(shape + q.shape[1:])),
                     "rank": (AXES + ("realisation", "channel"), ranks.reshape(shape + ranks.shape[1:])),
                     "status": (AXES, np.zeros(shape, np.int8)), "n_landed": (AXES, np.full(shape, 100))},
                    coords=coords)
    ds.attrs.update(DEFAULT_PHYSICS.to_attrs(), trajdb_layout=STOCHASTIC_LAYOUT, build_complete=1)
    return ds


def query(lk, n, e1, rng, phi1=0.0):
    return lk.impact_arrays(np.full(n, e1), np.full(n, 40.0), np.full(n, phi1), np.full(n, 3e-4),
                            np.full(n, 0.4), np.full(n, 1e-4), rng=rng)


def channels(res, e1):
    return to_scaled(res, e1, 40.0, 3e-4, DEFAULT_PHYSICS)


def test_quantile_interpolation_is_exact_between_two_normal_nodes():
    """At weight w the interpolated quantile function of two normals is the normal of mean (1-w) m0 + w m1 and
    standard deviation (1-w) s0 + w s1: drawn at levels that are stored levels, to rounding."""
    from trajdb.stochastic_kernels import draw_kernel

    m = 64
    ranks = np.repeat(np.arange(m)[None, :, None], 7, axis=2).repeat(2, axis=0)  # comonotone: rank j everywhere
    lk = StochasticLookup(synthetic(levels=65, ranks=ranks, m=m))
    w = 0.3
    k = np.arange(1, 64)
    v = np.zeros((k.size, 9))
    v[:, 0] = 0.5
    v[:, 1] = (k + 0.5) / m  # realisation k: level u = (k + 0) / 64, a stored level
    q = np.zeros((6, k.size))
    q[0] = (1 - w) * np.log(E1[0]) + w * np.log(E1[1])
    q[1], q[3], q[4], q[5] = 40.0, np.log(3e-4), 0.4, np.log(1e-4)
    out = np.empty((k.size, 7))
    st = np.empty(k.size, np.int8)
    draw_kernel(q, lk._ax_vals, lk._ax_off, lk._lengths, lk._strides, lk._qtab, lk._ranks, lk._bad, lk._cnode,
                np.zeros((k.size, 7)), v, out, st)
    assert (st == 0).all()
    mean, std = (1 - w) * MEAN[0] + w * MEAN[1], (1 - w) * STD[0] + w * STD[1]
    np.testing.assert_allclose(out, mean + std * ndtri(k / 64.0)[:, None], rtol=0, atol=1e-9)


def test_drawn_sample_is_the_interpolated_normal():
    """20,000 draws at w = 0.5 against N(mean_w, std_w) by KS: p > 1e-3 for each channel (a fair test fails
    1 time in 1,000; the 257-level piecewise-linear quantile function is within 1e-4 std of the normal)."""
    lk = StochasticLookup(synthetic())
    e1 = float(np.sqrt(E1[0] * E1[1]))
    ch = channels(query(lk, 20_000, e1, np.random.default_rng(3)), e1)
    mean, std = 0.5 * (MEAN[0] + MEAN[1]), 0.5 * (STD[0] + STD[1])
    for c in range(7):
        assert kstest(ch[c], norm(mean[c], std[c]).cdf).pvalue > 1e-3, CHANNELS[c]


def test_empirical_copula_at_the_nodes_and_its_mixture_between():
    """Node 0 comonotone (every channel the same ranks), node 1 channel 1 countermonotone to channel 0: the
    draws' rank correlation is +1 and -1 on the nodes; at weight w the comonotone share of the draws is 1 - w
    within 4 MC standard errors (sqrt(w (1 - w) / n))."""
    from scipy.stats import spearmanr

    m = 200
    r0 = np.repeat(np.arange(m)[:, None], 7, axis=1)
    r1 = r0.copy()
    r1[:, 1] = m - 1 - r1[:, 1]
    lk = StochasticLookup(synthetic(ranks=np.stack([r0, r1]), m=m))
    for e1, sign in ((E1[0], 1.0), (E1[1], -1.0)):
        ch = channels(query(lk, 2000, e1, np.random.default_rng(4)), e1)
        assert spearmanr(ch[0], ch[1]).statistic * sign > 0.999
    n, w = 20_000, 0.3
    e1 = float(np.exp((1 - w) * np.log(E1[0]) + w * np.log(E1[1])))
    ch = channels(query(lk, n, e1, np.random.default_rng(5)), e1)
    # the level of channel 0 and 1 for each draw from the interpolated (monotone) quantile functions
    mean, std = (1 - w) * MEAN[0] + w * MEAN[1], (1 - w) * STD[0] + w * STD[1]
    u0, u1 = norm.cdf((ch[0] - mean[0]) / std[0]), norm.cdf((ch[1] - mean[1]) / std[1])
    comonotone = np.abs(u0 - u1) < np.abs(u0 - (1 - u1))
    assert abs(comonotone.mean() - (1 - w)) < 4 * np.sqrt(w * (1 - w) / n)


def test_same_seed_same_draws_whatever_the_batching():
    lk = StochasticLookup(synthetic())
    rng = np.random.default_rng(11)
    n = 1000
    e1 = np.exp(rng.uniform(np.log(E1[0]), np.log(E1[1]), n))
    phi = rng.uniform(-80, 80, n) * 0  # the axis holds phi1 = 0 alone (exact match)
    args = (e1, np.full(n, 40.0), phi, np.full(n, 3e-4), np.full(n, 0.4), np.full(n, 1e-4))
    whole = lk.impact_arrays(*args, rng=np.random.default_rng(5))
    g = np.random.default_rng(5)
    parts = [lk.impact_arrays(*(a[s] for a in args), rng=g) for s in (slice(0, 1), slice(1, 8), slice(8, 500),
                                                                      slice(500, n))]
    for k in whole:
        np.testing.assert_array_equal(np.concatenate([p[k] for p in parts]), whole[k])
    again = lk.impact(*args, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(again.e0.values, whole["e0"])


def test_a_query_on_a_node_draws_from_that_node_alone():
    ds = synthetic()
    ds["quantile"][1:, ...] = np.nan  # the other node: never read at weight 0
    lk = StochasticLookup(ds)
    ch = channels(query(lk, 4000, E1[0], np.random.default_rng(6)), E1[0])
    assert np.isfinite(ch).all()
    assert abs(ch[0].mean() - MEAN[0, 0]) < 4 * STD[0, 0] / np.sqrt(4000)


def test_mirror_symmetry_and_bad_nodes_and_outside():
    ds = synthetic()
    ds = xr.concat([ds.assign_coords(phi1=[0.0]), ds.assign_coords(phi1=[30.0])], dim="phi1")
    lk = StochasticLookup(ds)
    a = query(lk, 50, E1[0], np.random.default_rng(7), phi1=20.0)
    b = query(lk, 50, E1[0], np.random.default_rng(7), phi1=-20.0)
    for k in ("e0", "theta0", "t_impact", "x_impact", "z_max"):
        np.testing.assert_array_equal(a[k], b[k])
    np.testing.assert_array_equal(a["phi0"], -b["phi0"])
    np.testing.assert_array_equal(a["y_impact"], -b["y_impact"])
    bad = ds.copy(deep=True)
    bad["status"][1, 0, 1] = 1
    res = query(StochasticLookup(bad), 3, 2e-8, np.random.default_rng(0), phi1=10.0)
    assert (res["status"] == 1).all() and np.isnan(res["e0"]).all()
    with pytest.raises(ValueError, match=r"e1 = 1e-07 J is outside the stochastic database grid"):
        query(lk, 2, 1e-7, np.random.default_rng(0))
    res = query(StochasticLookup(ds, outside="nan"), 2, 1e-7, np.random.default_rng(0))
    assert (res["status"] == 3).all()
    with pytest.raises(TypeError, match="Generator"):
        query(lk, 2, 2e-8, None)


def test_scaled_variables_round_trip():
    rng = np.random.default_rng(0)
    out = {k: rng.uniform(0.1, 2.0, 10) for k in ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact",
                                                   "z_max")}
    back = from_scaled(to_scaled(out, 3e-8, 35.0, 3e-4, DEFAULT_PHYSICS), 3e-8, 35.0, 3e-4, DEFAULT_PHYSICS)
    for k in out:
        np.testing.assert_allclose(back[k], out[k], rtol=1e-14)


def test_kernel_table_is_each_node_from_its_first_level_in_float32():
    """The draws' form (kernel_quantiles): off + qk is the table less the center's channels at the node, to the
    float32 rounding of the node's own range (2**-24 of it; float64 rounding of the sum beside it)."""
    from trajdb.stochastic_kernels import KERNEL_DTYPE, kernel_quantiles

    lk = StochasticLookup(synthetic(levels=65))
    qtab = lk._qtab
    cnode = np.random.default_rng(4).normal(size=qtab.shape[:2])
    qk, off = kernel_quantiles(qtab, cnode)
    assert qk.dtype == KERNEL_DTYPE == np.float32 and off.dtype == np.float64 and (qk[:, :, 0] == 0).all()
    span = qtab[:, :, -1] - qtab[:, :, 0]
    want = qtab - cnode[:, :, None]
    err = np.abs(off[:, :, None] + qk - want)
    bound = 2.0 ** -24 * span[:, :, None] + 4 * np.finfo(float).eps * np.abs(want)
    assert (err <= bound).all()
    assert err.max() > 0  # the table is rounded: the bound is not met by an exact copy alone


def test_float32_draws_are_the_float64_draws_to_the_table_rounding():
    """The same queries and uniforms through the float32 table and through a float64 one (the same kernel): the
    status the same and every channel within 2**-24 of the largest node range of that channel (a draw is a
    convex combination of stored levels), far below the quantile functions' own spacing."""
    lk = StochasticLookup(synthetic(levels=65))
    n, e1 = 4000, np.exp(np.random.default_rng(5).uniform(np.log(E1[0]), np.log(E1[1]), 4000))
    a = lk.impact_arrays(e1, 40.0, 0.0, 3e-4, 0.4, 1e-4, rng=np.random.default_rng(6))
    lk._ktab = np.ascontiguousarray(lk._qtab - lk._qtab[:, :, :1])  # float64, the same form
    b = lk.impact_arrays(e1, 40.0, 0.0, 3e-4, 0.4, 1e-4, rng=np.random.default_rng(6))
    assert np.array_equal(a["status"], b["status"]) and (a["status"] == 0).all()
    ca, cb = channels(a, e1), channels(b, e1)
    span = (lk._qtab[:, :, -1] - lk._qtab[:, :, 0]).max(axis=0)
    spacing = np.median(np.diff(lk._qtab, axis=2), axis=(0, 2))
    diff = np.abs(ca - cb).max(axis=1)
    assert (diff <= 2.0 ** -24 * span + 1e-12 * np.abs(cb).max(axis=1)).all()
    assert (diff < 1e-5 * spacing).all() and diff.max() > 0
