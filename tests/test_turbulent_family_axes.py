"""The turbulent families' axes follow the grain (trajdb.studies.turbulent_family.turbulent_family_axes)."""

import math

import numpy as np
import pytest

from trajdb.setup import load_saltation_config
from trajdb.studies.turbulent_family import (CENTER_AXES_TURBULENT, FAMILY_AXES_TURBULENT, REFERENCE_D,
                                             turbulent_family_axes)

PLANETS = ("planets/earth", "planets/mars", "planets/titan", "planets/venus")


def _speed(e, d, p):
    """Launch speed [m/s] of energy e [J], written out here (m = rho_s pi d^3 / 6, e = m v^2 / 2)."""
    return math.sqrt(2.0 * e / (p.rho_sand * math.pi / 6.0 * d ** 3))


def _shao_lu(d, p):
    """Shao & Lu's fluid threshold, Eq. (1.3), written out here."""
    return 0.111 * math.sqrt((p.rho_sand - p.rho_air) / p.rho_air * p.g * d + 2.9e-4 / (p.rho_air * d))


def _preset_grain(config, overrides=None):
    cfg = load_saltation_config(config, overrides)
    lo, hi = cfg.impact.diameters.bounds()
    return 0.5 * (lo + hi), cfg.physics


def test_the_reference_grain_keeps_its_axes():
    """Quartz of 242 um (the Creyssels and quartz242 presets' physics) gets the axes it had: e1 from 1e-11 to 3e-6 J,
    12 values (the center 23), to the bit."""
    assert FAMILY_AXES_TURBULENT["e1"] == tuple(float(e) for e in np.geomspace(1e-11, 3e-6, 12))
    assert CENTER_AXES_TURBULENT["e1"] == tuple(float(e) for e in np.geomspace(1e-11, 3e-6, 23))
    for config in ("calibrated/creyssels242", "feedback/quartz242"):
        d, p = _preset_grain(config)
        assert d == REFERENCE_D
        assert turbulent_family_axes(d, p) == (FAMILY_AXES_TURBULENT, CENTER_AXES_TURBULENT)


@pytest.mark.parametrize("d", [1.5e-4, 2e-4, 2.5e-4, 3.5e-4, 5e-4])
def test_earth_axes_span_the_same_launch_speeds_at_every_grain(d):
    """The flux map's grains (its preset moved to d): the e1 axis starts at the same launch speed (3.2 cm/s), ends
    no lower than the reference's 17.5 m/s (higher where the threshold is: x u*_ft(d) / u*_ft(242 um)), and its
    neighbours are no further apart than the reference's (a factor (3e5)^(1/11) in energy; the center half that)."""
    from trajdb.studies.flux import preset_for_diameter

    d_ref, p_ref = _preset_grain("feedback/quartz242")
    v_lo, v_hi = _speed(1e-11, d_ref, p_ref), _speed(3e-6, d_ref, p_ref)
    d, p = _preset_grain("feedback/quartz242", preset_for_diameter("feedback/quartz242", d))
    axes, center = turbulent_family_axes(d, p)
    e = np.asarray(axes["e1"])
    assert _speed(e[0], d, p) == pytest.approx(v_lo, rel=1e-12)
    assert _speed(e[-1], d, p) == pytest.approx(v_hi * max(1.0, _shao_lu(d, p) / _shao_lu(d_ref, p_ref)), rel=1e-12)
    for a, n in ((axes, 12), (center, 23)):
        ratio = np.diff(np.log(a["e1"]))
        assert ratio.max() <= math.log(3e5) / (n - 1) * (1 + 1e-9)
        assert np.allclose(ratio, ratio[0])
        assert a["e1"][0] == e[0] and a["e1"][-1] == e[-1]
    assert axes["theta1"] == FAMILY_AXES_TURBULENT["theta1"] and center["phi1"] == CENTER_AXES_TURBULENT["phi1"]
    if d == 5e-4:  # the highest launch of the DES at 500 um, u* = 0.7 m/s (stochastic_feedback's docstring)
        assert e[-1] > 1.1e-5 and FAMILY_AXES_TURBULENT["e1"][-1] < 1.1e-5


@pytest.mark.parametrize("config", PLANETS)
def test_planets_get_axes_of_their_grains(config):
    """Every planet preset's grain: the reference's lowest launch speed, the highest x max(1, u*_ft ratio) (Mars'
    thin air: 6.3x, 110 m/s; Titan and Venus keep 17.5 m/s, far above their grains' speeds)."""
    d_ref, p_ref = _preset_grain("feedback/quartz242")
    d, p = _preset_grain(config)
    axes, center = turbulent_family_axes(d, p)
    s = max(1.0, _shao_lu(d, p) / _shao_lu(d_ref, p_ref))
    assert _speed(axes["e1"][0], d, p) == pytest.approx(_speed(1e-11, d_ref, p_ref), rel=1e-12)
    assert _speed(axes["e1"][-1], d, p) == pytest.approx(_speed(3e-6, d_ref, p_ref) * s, rel=1e-12)
    assert center["e1"][0] == axes["e1"][0] and center["e1"][-1] == axes["e1"][-1]
    if config == "planets/mars":
        assert s == pytest.approx(6.3, abs=0.05) and len(axes["e1"]) == 16 and len(center["e1"]) == 30
    else:
        assert len(axes["e1"]) == 12 and len(center["e1"]) == 23


def test_a_bad_diameter_is_refused():
    with pytest.raises(ValueError, match="d = "):
        turbulent_family_axes(-1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("config", (*PLANETS, "feedback/quartz500"))
def test_the_corner_nodes_land(config):
    """The grid's corners (lowest and highest e1, theta1 10 and 89.5 degree) land in the preset's log-law wind
    under the settings each node flies with (trajdb.stochastic_family.node_settings), with >= 10 Newmark steps; the
    top energy's steep nodes land in all of 20 turbulent realisations (Mars: 1-15 of 50 did not within 20 s)."""
    from trajdb.stochastic_db import node_realisations
    from trajdb.stochastic_family import node_settings
    from trajdb.studies.turbulent_family import stochastic_settings_for
    from trajdb.trajectory import integrate

    cfg = load_saltation_config(config, {"turbulence.model": "langevin"})
    d, p = _preset_grain(config)
    axes, _ = turbulent_family_axes(d, p)
    st = stochastic_settings_for(cfg, 20)
    for e in (axes["e1"][0], axes["e1"][-1]):
        for th in (axes["theta1"][0], axes["theta1"][-1]):
            ns = node_settings(st, e, th, d, p)
            r = integrate(e, th, 0.0, d, cfg.flow.ustar, cfg.flow.z0, method=ns.integrator, physics=p)
            assert int(r.status) == 0 and float(r.t_impact) < ns.t_max, (config, e, th)
            assert float(r.t_impact) / float(ns.rule(d, e)) >= 10, (config, e, th)
    for th in (10.0, 20.0):  # the fastest, steepest turbulent flights land within the settings' t_max
        ns = node_settings(st, axes["e1"][-1], th, d, p)
        node = node_realisations(axes["e1"][-1], th, 45.0, d, cfg.flow.ustar, cfg.flow.z0, ns, p,
                                 np.random.default_rng(0))
        assert node["n_landed"] == 20, (config, th, node["n_landed"])


@pytest.mark.slow
def test_coarse_sand_keeps_up_with_the_default_axes(tmp_path):
    """The flux map's held-out cell at 500 um, u* = 0.7 m/s, one seed a side, the families' default axes (no axes
    passed in): Q and mean N within 10 % of Algorithm 1 (with e1 to 3e-6 J whatever the grain, two seeds: Q 0.838,
    N 0.890)."""
    from trajdb.studies.stochastic_feedback import compare_turbulent_held_out

    row = compare_turbulent_held_out(tmp_path, [(5e-4, 0.7)], seeds=1, progress=None)[0]
    assert abs(row["Q_ratio"] - 1) <= 0.10, row
    assert abs(row["N_ratio"] - 1) <= 0.10, row


def test_a_kept_shape_record_knows_the_turbulent_axes():
    """``trajdb des --config``'s shape records are keyed on the iteration's defaults: with turbulence on, the
    stochastic families' axes of the preset's grain are in the key (a record made on other axes is not answered);
    without turbulence the key is what it was."""
    from trajdb.studies.des_preset import _iteration_defaults, check_preset
    from trajdb.studies.flux import preset_for_diameter

    plain = check_preset("feedback/quartz242", None)
    assert not plain.turbulence.active and _iteration_defaults(plain) == _iteration_defaults()
    keys = {}
    for d in (2.42e-4, 5e-4):
        cfg = check_preset("feedback/quartz242", {**preset_for_diameter("feedback/quartz242", d),
                                                  "turbulence.model": "langevin"})
        keys[d] = _iteration_defaults(cfg)["turbulent_axes"]
        assert keys[d] == turbulent_family_axes(d, cfg.physics)
    assert keys[2.42e-4] == (FAMILY_AXES_TURBULENT, CENTER_AXES_TURBULENT) and keys[5e-4] != keys[2.42e-4]


@pytest.mark.parametrize("config", (*PLANETS, "feedback/quartz500"))
def test_the_longest_flight_fits_in_t_max(config):
    """The stochastic settings' t_max covers the drag-free flight of a vertical launch at the axis's top (written
    out here): Earth keeps FAMILY_SETTINGS' 20 s, the Mars preset gets 59 s."""
    from trajdb.stochastic_family import FAMILY_SETTINGS
    from trajdb.studies.turbulent_family import stochastic_settings_for

    cfg = load_saltation_config(config, {"turbulence.model": "langevin"})
    d, p = _preset_grain(config)
    vertical = 2.0 * _speed(turbulent_family_axes(d, p)[0]["e1"][-1], d, p) / p.g
    t_max = stochastic_settings_for(cfg, 20).t_max
    assert t_max == pytest.approx(max(FAMILY_SETTINGS["t_max"], vertical), rel=1e-12)
    if config in ("planets/earth", "feedback/quartz500"):
        assert t_max == FAMILY_SETTINGS["t_max"]
    if config == "planets/mars":
        assert t_max == pytest.approx(59.4, abs=0.1)


def test_cut_e1_top_keeps_the_first_node_above_the_margin():
    """cut_e1_top keeps e1 up to the first node >= E1_TOP_MARGIN x the largest launch, the center up to that same
    node (every second center node is a family node), the other axes untouched; no launch, or one above
    every node / below the first, gives the whole axis / the first two nodes."""
    from trajdb.stochastic_db import check_center
    from trajdb.grid import GridSpec
    from trajdb.studies.turbulent_family import E1_TOP_MARGIN, cut_e1_top

    a, c = FAMILY_AXES_TURBULENT, CENTER_AXES_TURBULENT
    e = np.asarray(a["e1"])
    launch = 2.44e-7  # creyssels242 at u* = 0.49 m/s: the deterministic window's largest launch
    cut, ccut = cut_e1_top(a, c, launch)
    top = e[np.argmax(e >= E1_TOP_MARGIN * launch)]
    assert cut["e1"] == tuple(e[e <= top]) and cut["e1"][-1] == top and cut["e1"][-2] < E1_TOP_MARGIN * launch
    assert ccut["e1"] == tuple(v for v in c["e1"] if v <= top) and ccut["e1"][-1] == top
    assert (cut["theta1"], cut["phi1"], ccut["theta1"], ccut["phi1"]) == (a["theta1"], a["phi1"], c["theta1"],
                                                                         c["phi1"])
    grid = lambda ax, name: GridSpec(**ax, d=(REFERENCE_D,), ustar=(0.5,), z0=(1e-5,), name=name)  # noqa: E731
    check_center(grid(cut, "g"), grid(ccut, "c"))
    assert len(cut["e1"]) == 11
    for none in (None, float("nan"), 0.0):
        assert cut_e1_top(a, c, none) == (a, c)
    assert cut_e1_top(a, c, 1.0) == (a, c)  # above every node: all of them
    low, clow = cut_e1_top(a, c, 1e-15)
    assert low["e1"] == tuple(e[:2]) and clow["e1"][-1] == e[1]
