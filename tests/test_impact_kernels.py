"""The impact models' compiled kernels (trajdb.impact.kernels) against independent numpy / pure-Python
references: the same numbers from the same stream, and the Generator left in the same state."""

import numpy as np
import pytest

from trajdb.impact import (
    DiracDiameter,
    DissipationEnergyAngle,
    DissipationUniform,
    EjectionAngles,
    EjectionEquipartition,
    EjectionSequential,
    ImpactModel,
    TruncatedNormalDiameter,
)
from trajdb.impact import kernels as IK


def _eject_reference(e_post, e_min, rng):
    """Ejection Model 2 of one impact in pure Python (Eqs. 4.11-4.15): extractions >= e_min, the first of
    the largest moved first."""
    r, out = float(e_post), []
    while r >= e_min:
        r_new = r * rng.random()
        if r - r_new >= e_min:
            out.append(r - r_new)
        r = r_new
    if out:
        i = int(np.argmax(out))
        out[0], out[i] = out[i], out[0]
    return np.asarray(out, float)


def _sequence_reference(e_post, e_min, rng):
    r, res, ext = float(e_post), [], []
    while r >= e_min:
        r_new = r * rng.random()
        res.append(r_new)
        ext.append(r - r_new)
        r = r_new
    return np.asarray(res, float), np.asarray(ext, float)


E_POST = np.r_[0.0, 5e-10, 1e-9, 2e-4, 10 ** np.random.default_rng(0).uniform(-9, -6, 400)]


def test_ejection_model_2_kernel_is_the_pure_python_rule():
    """eject, eject_many, extraction_sequence(s): the reference's numbers, and the same Generator state after
    (three impacts with S = 1e-24, ~55 grains each, overflow the kernel's first room of 64 within an impact)."""
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    for e_min, e_post in ((1e-9, E_POST), (1e-30, np.full(3, 1e-6))):
        energies, parent = EjectionSequential(e_min).eject_many(e_post, a)
        ref = [_eject_reference(e, e_min, b) for e in e_post]
        np.testing.assert_array_equal(energies, np.concatenate(ref))
        np.testing.assert_array_equal(parent, np.repeat(np.arange(e_post.size), [r.size for r in ref]))
        assert a.random() == b.random()
    assert energies.size > 64
    ej = EjectionSequential(1e-9)
    for e in E_POST[:30]:
        np.testing.assert_array_equal(ej.eject(e, a), _eject_reference(e, 1e-9, b))
        for got, want in zip(ej.extraction_sequence(e, a), _sequence_reference(e, 1e-9, b)):
            np.testing.assert_array_equal(got, want)
    assert a.random() == b.random()
    seq = ej.extraction_sequences(E_POST, a)
    refs = [_sequence_reference(e, 1e-9, b) for e in E_POST]
    np.testing.assert_array_equal(seq.residual, np.concatenate([r for r, _ in refs]))
    np.testing.assert_array_equal(seq.extracted, np.concatenate([x for _, x in refs]))
    np.testing.assert_array_equal(seq.n_extractions, [r.size for r, _ in refs])
    assert a.random() == b.random()


@pytest.mark.parametrize("shape", [(), (7,), (3, 4)])
def test_dissipation_draws_are_numpys(shape):
    """alpha = lo + (hi - lo) u as numpy computes it, in C order, for Models 1 and 2."""
    e0 = np.random.default_rng(1).uniform(0.0, 1e-6, shape)
    theta = np.random.default_rng(2).uniform(0.0, 90.0, shape)
    m2 = DissipationEnergyAngle(0.4, 0.9, 1e-8, 2e-9)
    for model in (DissipationUniform(0.2, 0.6), m2):
        a, b = np.random.default_rng(5), np.random.default_rng(5)
        lo, hi = model.bounds(e0, theta)
        want = (lo + (hi - lo) * b.random(np.shape(lo))) * e0
        got = model.dissipate(e0, theta, a)
        assert np.shape(got) == np.shape(want)
        np.testing.assert_array_equal(got, want)
        assert a.random() == b.random()


def test_angles_are_numpys_uniform():
    ang = EjectionAngles(theta=(5.0, 85.0), phi=(-20.0, 40.0))
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    th, ph = ang.sample(333, a)
    np.testing.assert_array_equal(th, b.uniform(5.0, 85.0, 333))
    np.testing.assert_array_equal(ph, b.uniform(-20.0, 40.0, 333))
    assert a.random() == b.random()


def test_kernel_specs_and_fallbacks():
    """Parts with a compiled kernel give (kind, parameters); the others None, and so does an ImpactModel
    with any of them (the DES then calls it as it is)."""
    thesis = ImpactModel(DissipationUniform(0.2, 0.6), EjectionSequential(5e-9))
    kinds, pars = thesis.kernel_spec()
    assert list(kinds) == [IK.DISSIPATION_UNIFORM, IK.EJECTION_SEQUENTIAL, IK.ANGLES_UNIFORM, IK.DIAMETERS_DIRAC]
    np.testing.assert_array_equal(pars[0], [0.2, 0.6])
    np.testing.assert_array_equal(pars[1], [5e-9])
    np.testing.assert_array_equal(pars[2], [10.0, 70.0, -30.0, 60.0])
    np.testing.assert_array_equal(pars[3], [5e-4])
    assert isinstance(thesis, IK.CompiledModel)
    assert EjectionSequential(0.5, e_min_units="mgd").kernel_spec() is None
    mgd = ImpactModel(DissipationUniform(0.2, 0.6), EjectionSequential(0.5, e_min_units="mgd"))
    assert mgd.kernel_spec()[1][1][0] == mgd.ejection_joules.e_min
    for other in (ImpactModel(DissipationEnergyAngle(0.4, 0.9, 1e-8, 1e-8), EjectionSequential(5e-9)),
                  ImpactModel(DissipationUniform(0.2, 0.6), EjectionEquipartition(5e-9)),
                  ImpactModel(DissipationUniform(0.2, 0.6), EjectionSequential(5e-9),
                              diameters=TruncatedNormalDiameter(3e-4, 1e-4, 1e-4, 6e-4))):
        assert other.kernel_spec() is None
    assert IK.bed_kernel_spec(DiracDiameter(3e-4))[0] == IK.DIAMETERS_DIRAC


@pytest.mark.parametrize("with_d0", [True, False])
def test_impact_grains_is_the_impact_model(with_d0):
    """The composed kernel = ImpactModel.impact (grains, parents, N_ej, Generator state)."""
    model = ImpactModel(DissipationUniform(0.2, 0.6), EjectionSequential(5e-9), diameters=DiracDiameter(3e-4))
    rng = np.random.default_rng(0)
    n = 500
    e0 = rng.uniform(0.0, 1.0, n) ** 3 * 2e-6
    d0 = rng.uniform(2e-4, 4e-4, n) if with_d0 else np.full(n, 3e-4)
    a, b = np.random.default_rng(8), np.random.default_rng(8)
    rows, parent, n_ej = IK.impact_grains(*model.kernel_spec(), e0, d0, *IK.rng_pointers(a))
    e1, th, ph, d = rows[1:]
    res = model.impact(e0, 30.0, 0.0, b, d0=d0 if with_d0 else None)
    for got, want in ((e1, res.e1), (th, res.theta1), (ph, res.phi1), (d, res.d), (parent, res.parent),
                      (n_ej, res.n_ejected)):
        np.testing.assert_array_equal(got, want)
    assert a.random() == b.random()
