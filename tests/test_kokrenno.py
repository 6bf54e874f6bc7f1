"""The Kok & Renno (2009) splash function: each distribution against its formula, conservation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from trajdb.beds import DiracDiameter, TruncatedNormalDiameter
from trajdb.impact import SplashKokRenno2009
from trajdb.impact.registry import impact_model_from_mapping
from trajdb.physics import DEFAULT_PHYSICS, particle_mass

D = 2.42e-4
M = float(particle_mass(D))
SPLASH = SplashKokRenno2009(diameters=DiracDiameter(D))
P_MIN = 1e-3  # p-value below which a distribution test fails


def _impacts(v_i, n, seed, theta0=70.0):
    e0 = np.full(n, 0.5 * M * v_i ** 2)
    return SPLASH.impact(e0, theta0, 0.0, np.random.default_rng(seed)), e0


def _angle_from_horizontal(theta1, phi1):
    back = np.abs(phi1) > 90.0
    return np.where(back, 90.0 + theta1, 90.0 - theta1)


def test_rebound_probability_and_restitution():
    n = 40_000
    for v_i in (0.5, 2.0, 5.0):
        res, e0 = _impacts(v_i, n, seed=int(10 * v_i))
        p = 0.96 * (1 - math.exp(-v_i))
        frac = res.rebounded.mean()
        assert abs(frac - p) < 4 * math.sqrt(p * (1 - p) / n), (v_i, frac, p)
    # alpha_R^2 = e_reb / e0 ~ N(0.45, 0.22) clipped to [0.01, 0.999]
    res, e0 = _impacts(4.0, n, seed=3)
    a2 = res.e1[res.is_rebound] / e0[0]
    _check_clipped(a2, stats.norm(0.45, 0.22), 0.01, 0.999)


def _check_clipped(x, dist, lo, hi):
    """Samples of ``dist`` clipped to [lo, hi]: the point masses at the ends (binomial) and the interior (KS)."""
    n = x.size
    at_lo, at_hi = np.isclose(x, lo, rtol=1e-9, atol=0), np.isclose(x, hi, rtol=1e-9, atol=0)
    for frac, p in ((at_lo.mean(), dist.cdf(lo)), (at_hi.mean(), dist.sf(hi))):
        assert abs(frac - p) < 4 * math.sqrt(p * (1 - p) / n) + 1e-12, (frac, p)
    inner = x[~at_lo & ~at_hi]
    c_lo, c_hi = dist.cdf(lo), dist.cdf(hi)
    assert stats.kstest(inner, lambda v: (dist.cdf(v) - c_lo) / (c_hi - c_lo)).pvalue > P_MIN
    assert x.min() >= lo * (1 - 1e-12) and x.max() <= hi * (1 + 1e-12)


def test_rebound_and_ejecta_angles():
    res, _ = _impacts(4.0, 30_000, seed=5)
    ang = _angle_from_horizontal(res.theta1, res.phi1)
    reb = res.is_rebound
    _check_clipped(ang[reb], stats.expon(scale=40.0), 1.0, 179.0)
    _check_clipped(ang[~reb], stats.expon(scale=50.0), 1.0, 179.0)
    # rebounds keep the impact's azimuth (0 or, backward, 180); ejecta planes within phi0 + (-30, 30)
    assert set(np.unique(np.abs(res.phi1[reb]))) <= {0.0, 180.0}
    fwd = ~reb & (ang <= 90)
    assert np.abs(res.phi1[fwd]).max() <= 30.0


def test_mean_ejecta_linear_in_impact_speed_with_the_stated_slope():
    slope = 0.020 / math.sqrt(DEFAULT_PHYSICS.g * D)
    n = 20_000
    for v_i in (1.0, 3.0, 6.0):
        res, _ = _impacts(v_i, n, seed=int(v_i) + 20)
        ej = res.n_ejected - res.rebounded
        mean = slope * v_i
        assert abs(ej.mean() - mean) < 4 * math.sqrt(mean / n), (v_i, ej.mean(), mean)
        assert float(SPLASH.mean_ejecta(v_i)) == pytest.approx(mean, rel=1e-12)
    # and the count is Poisson (chi-square at v_I = 3 m/s, bins pooled to >= 5 expected)
    res, _ = _impacts(3.0, n, seed=40)
    ej = res.n_ejected - res.rebounded
    mu = slope * 3.0
    kmax = 5
    obs = np.array([(ej == k).sum() for k in range(kmax)] + [(ej >= kmax).sum()], float)
    exp = n * np.append(stats.poisson.pmf(np.arange(kmax), mu), stats.poisson.sf(kmax - 1, mu))
    assert stats.chisquare(obs, exp).pvalue > P_MIN


def test_ejecta_speeds_are_exponential_with_the_stated_mean():
    """Normalised by their mean (alpha_ej / a) sqrt(g D), alpha_ej = (1 - alpha_R) / 2.5, speeds are Exp(1).

    Taken where alpha_R is known (the impact rebounded) and conservation hardly ever binds: at
    v_I = 20 m/s the ejecta would need to exceed about 2.5 times their mean total momentum.
    """
    res, e0 = _impacts(20.0, 20_000, seed=7)
    reb_e = np.zeros(res.n_impacts)
    reb_e[res.parent[res.is_rebound]] = res.e1[res.is_rebound]
    alpha_r = np.sqrt(reb_e / e0)
    ej = ~res.is_rebound & (reb_e[res.parent] > 0)
    v = np.sqrt(2 * res.e1[ej] / M)
    mean = (1 - alpha_r[res.parent[ej]]) / 2.5 / 0.020 * math.sqrt(DEFAULT_PHYSICS.g * D)
    assert stats.kstest(v / mean, "expon").pvalue > P_MIN


@settings(max_examples=60, deadline=None)
@given(e0=st.floats(1e-13, 1e-5), theta0=st.floats(1.0, 89.0), seed=st.integers(0, 2 ** 32 - 1),
       d=st.floats(1e-4, 1e-3))
def test_momentum_and_energy_never_created(e0, theta0, seed, d):
    splash = SplashKokRenno2009(diameters=DiracDiameter(d), a=0.2)  # many ejecta, so the bound binds often
    res = splash.impact(np.full(50, e0), theta0, 0.0, np.random.default_rng(seed))
    if not len(res):
        return
    m = particle_mass(res.d)
    energy = res.energy_per_impact()
    momentum = np.bincount(res.parent, weights=np.sqrt(2 * m * res.e1), minlength=res.n_impacts)
    m0 = float(particle_mass(d))
    assert (energy <= e0 * (1 + 1e-12)).all()
    assert (momentum <= math.sqrt(2 * m0 * e0) * (1 + 1e-12)).all()


def test_selectable_in_a_setup_with_its_parameters():
    m = impact_model_from_mapping({"model": "kok_renno_2009", "a": 0.03, "diameters": {"model": "dirac", "d": D}})
    assert isinstance(m, SplashKokRenno2009) and m.a == 0.03 and m.bed_diameter == D
    with pytest.raises(ValueError, match=r"unknown impact parameter\(s\) \['alpha'\]"):
        impact_model_from_mapping({"model": "kok_renno_2009", "alpha": 0.5})
    with pytest.raises(ValueError, match="impact.model = 'magic'"):
        impact_model_from_mapping({"model": "magic"})
    with pytest.raises(ValueError, match="SplashKokRenno2009.B"):
        SplashKokRenno2009(B=1.5)


def test_same_seed_same_splash():
    a, _ = _impacts(3.0, 1000, seed=11)
    b, _ = _impacts(3.0, 1000, seed=11)
    np.testing.assert_array_equal(a.e1, b.e1)
    np.testing.assert_array_equal(a.phi1, b.phi1)


@pytest.mark.parametrize("model", [SplashKokRenno2009(), SplashKokRenno2009(e_min=1e-9), SplashKokRenno2009(a=0.0),
                                   SplashKokRenno2009(diameters=TruncatedNormalDiameter(3e-4, 1e-4, 1e-4, 6e-4),
                                                      e_min=1e-10)],
                         ids=["published", "e_min", "no_ejecta", "polydisperse"])
def test_compiled_impact_equals_the_numpy_reference_to_the_bit(model):
    """The numba kernels draw numpy's numbers in numpy's order: same grains, same Generator state after."""
    for seed in range(12):
        g = np.random.default_rng(seed)
        n = int(g.integers(0, 300))
        e0, th, ph = 10 ** g.uniform(-10, -5, n), g.uniform(0, 90, n), g.uniform(-180, 180, n)
        d0 = None if seed % 2 else g.uniform(1e-4, 5e-4, n)
        r1, r2 = np.random.default_rng(100 + seed), np.random.default_rng(100 + seed)
        a, b = model.impact(e0, th, ph, r1, d0=d0), model.impact_reference(e0, th, ph, r2, d0=d0)
        for f in ("e1", "theta1", "phi1", "d", "parent", "is_rebound", "e_post"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
        assert a.n_impacts == b.n_impacts == n
        assert r1.bit_generator.state == r2.bit_generator.state
