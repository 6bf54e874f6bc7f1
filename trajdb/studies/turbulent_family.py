"""What the DES with wind feedback and turbulence runs on: a preset's stochastic wind family and its DES setup.

Shared by the family's shape iteration (:mod:`trajdb.studies.family_shape`, turbulence on), ``trajdb des
--config`` on a preset with turbulence (:mod:`trajdb.studies.des_preset`) and the validation against
Algorithm 1 (:mod:`trajdb.studies.stochastic_feedback`): the axes of the stochastic families
(:func:`turbulent_family_axes`: launch speeds turned into energies with the grain's mass), their settings with the
preset's turbulence (:func:`stochastic_settings_for`), the turbulent DES setup matching the preset
(:func:`turbulent_des_setup`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict

import numpy as np

__all__ = ["FAMILY_AXES_TURBULENT", "CENTER_AXES_TURBULENT", "turbulent_family_axes", "launch_speed_scale",
           "REFERENCE_D", "REFERENCE_E1", "REFERENCE_RHO_SAND", "reference_physics", "stochastic_settings_for",
           "turbulent_des_setup",
           "E1_TOP_MARGIN", "cut_e1_top", "iteration_family", "open_preset_family", "ITERATION_REALISATIONS"]

#: The grain the turbulent families' e1 axis was first laid out for: quartz (2650 kg m-3) of 242 um in the default
#: air (the physics of pipelines/calibrated/creyssels242.toml and pipelines/feedback/quartz242.toml).
REFERENCE_D = 2.42e-4
REFERENCE_RHO_SAND = 2650.0
#: Its e1 axis [J]: from 1e-11 J (3.2 cm/s at 242 um: below it a grain hops less than half its size and settles,
#: the DES's energy floor) to 3e-6 J (17.5 m/s), 12 log-spaced values (a factor 3.15 between neighbours), the
#: center's 23 (twice as dense).  :func:`turbulent_family_axes` keeps these *launch speeds* at any grain.
REFERENCE_E1 = (1e-11, 3e-6)
_E1_NODES, _CENTER_E1_NODES = 12, 23
#: theta1 from 10 degree (the DES flies a steeper launch at 10, as it does at any grid's edge: the channel
#: x_impact / L_vac grows as 1 / sin theta1 towards the vertical, and a node at 0.25 degree made the interpolated
#: hops of a cell [0.25, 30] degree ~8x too long -- measured: the DES's Q 8.5x Algorithm 1's with it, 1.38x
#: without it on a coarse test family) to 89.5 degree (the short grazing flights fly with
#: :data:`trajdb.stochastic_family.FINE_RULE`; a flatter launch is flown at 89.5); phi1 every 45 degree (the center
#: carries the finer variation).
THETA1_TURBULENT = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 77.5, 85.0, 88.0, 89.5)
PHI1_TURBULENT = (0.0, 45.0, 90.0, 180.0)
#: The center's (deterministic, mean-wind) theta1 and phi1: 5-degree theta1, 30-degree phi1.
CENTER_THETA1_TURBULENT = (*(float(t) for t in np.arange(10.0, 85.1, 5.0)), 87.0, 88.0, 89.0, 89.5)
CENTER_PHI1_TURBULENT = tuple(float(p) for p in np.arange(0.0, 180.1, 30.0))


def reference_physics():
    """The reference grain's physics: the default physics with quartz (:data:`REFERENCE_RHO_SAND`)."""
    from trajdb.physics import DEFAULT_PHYSICS

    return DEFAULT_PHYSICS.replace(rho_sand=REFERENCE_RHO_SAND)


def launch_speed_scale(d: float, physics=None) -> float:
    """The launch speeds of grains of diameter ``d`` [m] under ``physics`` (default: :func:`reference_physics`)
    relative to those of the reference grain (:data:`REFERENCE_D`, :func:`reference_physics`): the ratio of their
    fluid thresholds u*_ft (Shao & Lu, Eq. 1.3), the launch-speed scale of :func:`trajdb.scaling.hop_height`
    ("grains leave the bed at speeds set by the threshold").  1.35 for quartz of 500 um, 0.88 at 150 um, 6.3 for the
    Mars preset's basalt of 200 um."""
    from trajdb.physics import threshold_shao_lu

    ref = reference_physics()
    p = physics or ref
    return float(threshold_shao_lu(float(d), physics=p) / threshold_shao_lu(REFERENCE_D, physics=ref))


def turbulent_family_axes(d: float, physics=None) -> tuple[dict, dict]:
    """(axes, center axes) of the stochastic family of grains of diameter ``d`` [m] under ``physics`` (default:
    :func:`reference_physics`): (e1 [J], theta1, phi1 [degree]).

    The e1 axis spans launch *speeds*, turned into energies with the grain's mass: from the reference grain's lowest
    speed (3.2 cm/s, :data:`REFERENCE_E1`; the DES settles a slower grain) to its highest (17.5 m/s) times
    ``max(1, s)``, s = :func:`launch_speed_scale` (a grain whose threshold is higher leaves the bed faster: 23.5 m/s for
    quartz of 500 um, 110 m/s for the Mars preset's grains; never below the reference's 17.5 m/s), at the
    reference's spacing (a factor 3.15 in energy between neighbours, the center twice as dense; the number of values
    rounded up).  For the reference grain these are its axes exactly (:data:`FAMILY_AXES_TURBULENT`,
    :data:`CENTER_AXES_TURBULENT`).  The axes of before, to 3e-6 J whatever the grain, stopped at 5.9 m/s at 500 um:
    with turbulence on, the DES there gave 0.84-0.90 Algorithm 1's Q; with these 1.05-1.06, and no launch above the
    axis at 150-500 um (:mod:`trajdb.studies.stochastic_feedback`).  On Mars the top nodes are far above any launch:
    the steepest (10 degree, 110 m/s) flies 18 s in the preset's mean wind, and some of its turbulent realisations
    outlast 20 s (:func:`stochastic_settings_for` raises t_max for them).
    """
    from trajdb.physics import particle_mass

    ref = reference_physics()
    p = physics or ref
    d = float(d)
    if not (math.isfinite(d) and d > 0.0):
        raise ValueError(f"d = {d!r} m: the grain diameter must be finite and > 0")
    mass = float(particle_mass(d, p) / particle_mass(REFERENCE_D, ref))  # the energy ratio at the same speed
    top = max(1.0, launch_speed_scale(d, p)) ** 2
    lo, hi = REFERENCE_E1[0] * mass, REFERENCE_E1[1] * mass * top
    decades = math.log(hi / lo) / math.log(REFERENCE_E1[1] / REFERENCE_E1[0])  # in units of the reference range

    def e1(nodes):
        n = 1 + math.ceil((nodes - 1) * decades - 1e-9)
        return tuple(float(e) for e in np.geomspace(lo, hi, n))

    return ({"e1": e1(_E1_NODES), "theta1": THETA1_TURBULENT, "phi1": PHI1_TURBULENT},
            {"e1": e1(_CENTER_E1_NODES), "theta1": CENTER_THETA1_TURBULENT, "phi1": CENTER_PHI1_TURBULENT})


#: The reference grain's axes (:func:`turbulent_family_axes` at :data:`REFERENCE_D`, :func:`reference_physics`).
FAMILY_AXES_TURBULENT, CENTER_AXES_TURBULENT = turbulent_family_axes(REFERENCE_D)

#: A turbulent step's stochastic family keeps its e1 axis up to the first node at or above this many times the
#: largest launch energy of the deterministic DES's window before it (:func:`cut_e1_top`), the center's up to the
#: same node.  Measured (creyssels242, u* = 0.49282 m/s, seed 0): the deterministic window's largest launch
#: 2.44e-7 J, the turbulent DES's 3.13e-7 J (1.28x; p99.99 1.63e-7 J); the axis's 3e-6 J node, 22 % of the
#: family's flight steps, was never reached.  A launch above the cut axis is given no impact by the DES (counted:
#: ``n_without_impact``).
E1_TOP_MARGIN = 3.0


def cut_e1_top(axes: dict, center_axes: dict, launch_top, margin: float = E1_TOP_MARGIN) -> tuple[dict, dict]:
    """(axes, center axes) with e1 cut above the first node of ``axes`` at or above ``margin`` x ``launch_top``
    [J] (every node where none is; the axes unchanged where ``launch_top`` is None or not finite and > 0), the
    center's e1 up to the same energy (its first node at or above it: the center covers the family)."""
    if launch_top is None or not (math.isfinite(float(launch_top)) and float(launch_top) > 0.0):
        return axes, center_axes
    e1 = np.asarray(axes["e1"], float)
    need = float(margin) * float(launch_top)
    k = min(max(int(np.searchsorted(e1, need, side="left")), 1), e1.size - 1)  # the first node >= need (>= 2 nodes)
    ce1 = np.asarray(center_axes["e1"], float)
    kc = min(int(np.searchsorted(ce1, e1[k], side="left")), ce1.size - 1)
    return ({**axes, "e1": tuple(float(v) for v in e1[:k + 1])},
            {**center_axes, "e1": tuple(float(v) for v in ce1[:kc + 1])})


def stochastic_settings_for(cfg, realisations: int):
    """The stochastic family's settings (:data:`trajdb.stochastic_family.FAMILY_SETTINGS`, ``realisations``) with
    the turbulence of the Algorithm 1 setup ``cfg``, and ``t_max`` raised to the drag-free flight time of a vertical
    launch at the top of :func:`turbulent_family_axes` of ``cfg``'s grain where that is longer: Earth's sands keep
    FAMILY_SETTINGS' 20 s (4.8 s at 500 um); the Mars preset's 110 m/s give 59 s (measured: of 50 turbulent
    realisations of its top two energies at theta1 10-30 degree, 1-15 did not land within 20 s, every one within
    59 s), Titan's 26 s."""
    from trajdb.physics import particle_mass
    from trajdb.stochastic_db import StochasticSettings
    from trajdb.stochastic_family import FAMILY_SETTINGS

    doc = {**FAMILY_SETTINGS, "realisations": int(realisations)}
    lo, hi = cfg.bed.bounds()
    d = 0.5 * (lo + hi)  # the family's grain (trajdb.studies.family_shape, trajdb.studies.stochastic_feedback)
    top = turbulent_family_axes(d, cfg.physics)[0]["e1"][-1]
    vertical = 2.0 * math.sqrt(2.0 * top / float(particle_mass(d, cfg.physics))) / cfg.physics.g
    if vertical > float(doc["t_max"]):
        doc["t_max"] = float(vertical)
    return StochasticSettings.from_mapping(doc, asdict(cfg.turbulence))


def turbulent_des_setup(config, *, ustar: float, family_folder, overrides=None, t_final=None, t_transient=None):
    """:func:`trajdb.studies.lookup_feedback.des_setup_from_saltation` with the preset's ``[turbulence]`` and
    ``trajectory.outside = "nan"`` (a stochastic family integrates nothing)."""
    from trajdb.setup import load_saltation_config, load_setup
    from trajdb.studies.lookup_feedback import des_setup_from_saltation

    cfg = load_saltation_config(config, overrides)
    plain = dict(overrides or {})
    plain["turbulence.model"] = "none"
    base = des_setup_from_saltation(config, ustar=ustar, family_folder=family_folder, overrides=plain,
                                    t_final=t_final, t_transient=t_transient)
    doc = tomllib.loads(base.toml)
    doc["turbulence"] = asdict(cfg.turbulence)
    doc["trajectory"]["outside"] = "nan"
    return load_setup(doc, algorithm="des")


#: Realisations per node of the stochastic family the shape iteration builds with turbulence on (its turbulent
#: step: :data:`trajdb.studies.family_shape.TURBULENT_STEPS`): 20 of
#: :data:`trajdb.stochastic_family.FAMILY_SETTINGS`'s 100 (the build cost is linear in M; a node's own
#: distribution is coarser at small M -- not measured at 20; the DES's means sum over many nodes).  Measured at
#: three Creyssels u* end to end against Algorithm 1 (:mod:`trajdb.studies.turbulent_end_to_end`, the e1 axis cut by
#: :func:`cut_e1_top`, half the bed sides, 2 seeds a side, the same seeds at every M; +- the SE over the seeds, not
#: the family's own sampling): Q / N ratios at u* = 0.32694, 0.49282, 0.68982 m/s
#:
#: ====== ============================== ============================== ==============================
#: M      u* = 0.32694                   u* = 0.49282                   u* = 0.68982
#: ====== ============================== ============================== ==============================
#: 50     0.988 +- 0.020 / 0.979 +- .003 1.022 +- 0.016 / 1.002 +- .007 1.017 +- 0.014 / 0.997 +- .001
#: 30     0.980 +- 0.020 / 0.971 +- .014 1.013 +- 0.009 / 0.993 +- .001 1.002 +- 0.006 / 0.997 +- .004
#: 25     0.996 +- 0.014 / 0.983 +- .012 1.035 +- 0.007 / 1.009 +- .001 1.012 +- 0.008 / 0.996 +- .008
#: 20     0.989 +- 0.019 / 0.980 +- .013 1.020 +- 0.013 / 1.000 +- .001 1.011 +- 0.005 / 0.997 +- .003
#: ====== ============================== ============================== ==============================
#:
#: all within 10 % (within 3.5 %); the flights of the turbulent step's family scale with M (at u* = 0.49282 m/s,
#: the bench row's case, ~3.0 of its 4.5 CPU-s at M = 30).
ITERATION_REALISATIONS = 20


def iteration_family(config, family, root, overrides, des_times, realisations: int | None = None,
                     launch_top: float | None = None):
    """(lookup, reused, folder, DES setup) of one iteration of :mod:`trajdb.studies.family_shape` with turbulence
    on: the stochastic family of ``family`` (built or reused under ``root``) and the turbulent DES setup of
    ``des_times`` = (t_final, t_transient) [s].  ``launch_top`` [J]: the largest launch energy of the DES before
    it; the family's e1 axis is cut above it (:func:`cut_e1_top`)."""
    from trajdb.setup import load_saltation_config
    from trajdb.stochastic_family import stochastic_family_folder, stochastic_family_lookup

    cfg = load_saltation_config(config, overrides)
    settings = stochastic_settings_for(cfg, ITERATION_REALISATIONS if realisations is None else realisations)
    axes, center_axes = cut_e1_top(*turbulent_family_axes(family.d, family.physics), launch_top)
    folder = stochastic_family_folder(root, family, settings, axes, center_axes)
    lookup, reused = stochastic_family_lookup(family, folder, settings, **axes, center_axes=center_axes)
    setup = turbulent_des_setup(config, ustar=family.ustar, family_folder=folder, overrides=overrides,
                                t_final=des_times[0], t_transient=des_times[1])
    return lookup, reused, folder, setup


def open_preset_family(config, folder, *, ustar: float, overrides=None):
    """(lookup, DES setup) of a kept family folder for a preset at u*: a stochastic family with the turbulent
    DES setup, or a wind family with the plain one."""
    from trajdb.family import FamilyLookup
    from trajdb.stochastic_family import StochasticFamilyLookup, is_stochastic_family
    from trajdb.studies.lookup_feedback import des_setup_from_saltation

    if is_stochastic_family(folder):
        return StochasticFamilyLookup(folder), turbulent_des_setup(config, ustar=ustar, family_folder=folder,
                                                                   overrides=overrides)
    return FamilyLookup(folder), des_setup_from_saltation(config, ustar=ustar, family_folder=folder,
                                                          overrides=overrides)


