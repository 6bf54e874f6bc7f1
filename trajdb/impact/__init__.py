"""Impact models of Chapter 4 of the reference thesis, and an empirical splash function.

An impact model turns an impact (energy e0 [J], angles theta0, phi0 [degree],
theta from the vertical) into the grains that leave the bed: the rebounding
impactor first, then the ejecta.  :class:`ImpactModel` joins a dissipation
model (§4.1) and an ejection model (§4.2) with the ejection angles (Eq. 4.7)
and the bed's diameter distribution; :class:`SplashYouXing2019` is the
experimental splash function of Eqs. (1.8)-(1.12) behind the same face.
"""

from trajdb.impact.dissipation import (
    DissipationEnergyAngle,
    DissipationSpeedAngle,
    DissipationUniform,
    alpha_bound_energy_angle,
)
from trajdb.impact.ejection import (
    EjectionEquipartition,
    EjectionSequential,
    ExtractionSequences,
    max_n_ejected,
    mean_n_ejected,
    mean_n_ejected_equipartition,
    mean_n_extractions,
    n_extractions_pmf,
    residual_cdf,
    residual_pdf,
)
from trajdb.beds import DiameterDistribution, DiracDiameter, HistogramDiameter, TruncatedNormalDiameter
from trajdb.impact.model import EjectionAngles, ImpactModel, ImpactResult
from trajdb.impact.registry import impact_model_from_mapping
from trajdb.impact.kokrenno import SplashKokRenno2009
from trajdb.impact.splash import SplashYouXing2019

__all__ = [
    "DissipationUniform",
    "DissipationEnergyAngle",
    "DissipationSpeedAngle",
    "alpha_bound_energy_angle",
    "EjectionEquipartition",
    "EjectionSequential",
    "ExtractionSequences",
    "residual_pdf",
    "residual_cdf",
    "n_extractions_pmf",
    "mean_n_extractions",
    "mean_n_ejected",
    "mean_n_ejected_equipartition",
    "max_n_ejected",
    "ImpactModel",
    "ImpactResult",
    "EjectionAngles",
    "DiameterDistribution",
    "DiracDiameter",
    "TruncatedNormalDiameter",
    "HistogramDiameter",
    "impact_model_from_mapping",
    "SplashYouXing2019",
    "SplashKokRenno2009",
]
