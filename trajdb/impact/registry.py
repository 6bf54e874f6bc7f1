"""Impact models by name: what a setup's ``[impact]`` table may ask for.

The one place that knows every dissipation, ejection and bed model, so that
:mod:`trajdb.impact.model` needs none of them (no import circle).
"""

from __future__ import annotations

from typing import Any, Mapping

from trajdb.beds import bed_from_mapping
from trajdb.checks import build_named
from trajdb.impact.dissipation import DissipationEnergyAngle, DissipationUniform
from trajdb.impact.ejection import EjectionEquipartition, EjectionSequential
from trajdb.impact.model import EjectionAngles, ImpactModel

__all__ = ["DISSIPATION_MODELS", "EJECTION_MODELS", "impact_model_from_mapping"]

#: ``[impact.dissipation] model = ...``
DISSIPATION_MODELS = {"uniform": DissipationUniform, "energy_angle": DissipationEnergyAngle}
#: ``[impact.ejection] model = ...``
EJECTION_MODELS = {"equipartition": EjectionEquipartition, "sequential": EjectionSequential}
_SECTIONS = ("dissipation", "ejection", "angles", "diameters")


def impact_model_from_mapping(config: Mapping[str, Any]) -> ImpactModel:
    """Build an :class:`~trajdb.impact.model.ImpactModel` from a mapping such as a TOML table.

    Example (TOML)::

        [impact.dissipation]
        model = "uniform"          # or "energy_angle"
        alpha_inf = 0.4
        alpha_sup = 0.6
        [impact.ejection]
        model = "sequential"       # or "equipartition"
        e_min = 5e-9
        [impact.angles]
        theta = [10, 80]
        phi = [-30, 30]
        [impact.diameters]
        model = "dirac"            # or "truncated_normal", "histogram"
        d = 5e-4

    Unknown keys are an error, never ignored.
    """
    config = dict(config)
    unknown = sorted(set(config) - set(_SECTIONS))
    if unknown:
        raise ValueError(f"unknown impact section(s) {unknown}; allowed: {sorted(_SECTIONS)}")
    for key in ("dissipation", "ejection"):
        if key not in config:
            raise ValueError(f"impact.{key} is required")
    diss = build_named("impact.dissipation", config["dissipation"], DISSIPATION_MODELS)
    ej = build_named("impact.ejection", config["ejection"], EJECTION_MODELS)
    ang = dict(config.get("angles", {}))
    unknown = sorted(set(ang) - {"theta", "phi"})
    if unknown:
        raise ValueError(f"unknown impact.angles parameter(s) {unknown}; allowed: ['phi', 'theta']")
    angles = EjectionAngles(**{k: tuple(v) for k, v in ang.items()})
    return ImpactModel(diss, ej, angles, bed_from_mapping(config.get("diameters", {"model": "dirac"})))
