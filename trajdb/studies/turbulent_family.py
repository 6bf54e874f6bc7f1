"""What the DES with wind feedback and turbulence runs on: a preset's stochastic wind family and its DES setup.

Shared by the family's shape iteration (:mod:`trajdb.studies.family_shape`, turbulence on), ``trajdb des
--config`` on a preset with turbulence (:mod:`trajdb.studies.des_preset`) and the validation against
Algorithm 1 (:mod:`trajdb.studies.stochastic_feedback`): the axes of the stochastic families
(:data:`FAMILY_AXES_TURBULENT`, :data:`CENTER_AXES_TURBULENT`), their settings with the preset's turbulence
(:func:`stochastic_settings_for`), the turbulent DES setup matching the preset (:func:`turbulent_des_setup`).
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict

import numpy as np

__all__ = ["FAMILY_AXES_TURBULENT", "CENTER_AXES_TURBULENT", "stochastic_settings_for", "turbulent_des_setup",
           "iteration_family", "open_preset_family", "ITERATION_REALISATIONS"]

#: (e1 [J], theta1, phi1 [degree]) axes of a stochastic family.  e1 from 1e-11 J (3 cm/s at 242 um: below it a
#: grain settles, the DES's energy floor) to 3e-6 J (17 m/s); theta1 from 10 degree (the DES flies a steeper launch
#: at 10, as it does at any grid's edge: the channel x_impact / L_vac grows as 1 / sin theta1 towards the vertical,
#: and a node at 0.25 degree made the interpolated hops of a cell [0.25, 30] degree ~8x too long -- measured: the
#: DES's Q 8.5x Algorithm 1's with it, 1.38x without it on a coarse test family) to 89.5 degree (the short
#: grazing flights fly with :data:`trajdb.stochastic_family.FINE_RULE`; a flatter launch is flown at 89.5); phi1 every
#: 45 degree (the center carries the finer variation).
FAMILY_AXES_TURBULENT = {"e1": tuple(float(e) for e in np.geomspace(1e-11, 3e-6, 12)),
                         "theta1": (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 77.5, 85.0, 88.0, 89.5),
                         "phi1": (0.0, 45.0, 90.0, 180.0)}
#: The center's (deterministic, mean-wind) axes: twice as dense in e1, 5-degree theta1, 30-degree phi1.
CENTER_AXES_TURBULENT = {"e1": tuple(float(e) for e in np.geomspace(1e-11, 3e-6, 23)),
                         "theta1": (*(float(t) for t in np.arange(10.0, 85.1, 5.0)), 87.0, 88.0, 89.0, 89.5),
                         "phi1": tuple(float(p) for p in np.arange(0.0, 180.1, 30.0))}


def stochastic_settings_for(cfg, realisations: int):
    """The stochastic family's settings (:data:`trajdb.stochastic_family.FAMILY_SETTINGS`, ``realisations``) with
    the turbulence of the Algorithm 1 setup ``cfg``."""
    from trajdb.stochastic_db import StochasticSettings
    from trajdb.stochastic_family import FAMILY_SETTINGS

    return StochasticSettings.from_mapping({**FAMILY_SETTINGS, "realisations": int(realisations)},
                                           asdict(cfg.turbulence))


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
#: step: :data:`trajdb.studies.family_shape.TURBULENT_STEPS`): half of
#: :data:`trajdb.stochastic_family.FAMILY_SETTINGS`'s 100 (the build cost is linear in M).  Measured at three
#: Creyssels u* end to end against Algorithm 1 (:mod:`trajdb.studies.turbulent_end_to_end`): Q and N within 10 %.
ITERATION_REALISATIONS = 50


def iteration_family(config, family, root, overrides, des_times, realisations: int | None = None):
    """(lookup, reused, folder, DES setup) of one iteration of :mod:`trajdb.studies.family_shape` with turbulence
    on: the stochastic family of ``family`` (built or reused under ``root``) and the turbulent DES setup of
    ``des_times`` = (t_final, t_transient) [s]."""
    from trajdb.setup import load_saltation_config
    from trajdb.stochastic_family import stochastic_family_folder, stochastic_family_lookup

    cfg = load_saltation_config(config, overrides)
    settings = stochastic_settings_for(cfg, ITERATION_REALISATIONS if realisations is None else realisations)
    folder = stochastic_family_folder(root, family, settings, FAMILY_AXES_TURBULENT, CENTER_AXES_TURBULENT)
    lookup, reused = stochastic_family_lookup(family, folder, settings, **FAMILY_AXES_TURBULENT,
                                              center_axes=CENTER_AXES_TURBULENT)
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


