"""Setups of Algorithms 2 and 3 (genealogy tree, discrete events), Tables 5.2-5.3 of the reference thesis.

Layout of a genealogy setup (``pipelines/table52.toml``)::

    [setup]
    name = "table52"
    algorithm = "genealogy"
    [flow]                 # ustar [m s-1], z0 [m]
    [physics]              # rho_air, rho_sand, g, kappa, nu_air (optional; default: the thesis's, Table 5.1)
    [ancestors]            # n, e1 [J], theta1, phi1 [degree], d [m]
    [impact.dissipation]   # see trajdb.impact.registry.impact_model_from_mapping
    [impact.ejection]
    [impact.diameters]
    [genealogy]            # g_max, max_grains
    [trajectory]           # model = "lookup" | "direct" | "stochastic", database, outside, method
    [turbulence]           # model = "none", or "langevin" with a stochastic database or direct Newmark flights

A discrete-event setup (``pipelines/table53.toml``) has ``algorithm = "des"``
and, instead of ``[ancestors]`` and ``[genealogy]``, ``[entrainment]``
(Eqs. 3.7-3.8) and ``[des]``.  Every field, its units and range are
declared below and checked by :mod:`trajdb.setup.schema`.  ``[physics]`` reaches the impact model
(:func:`~trajdb.setup.common.sync_impact_physics`), direct flights, the fluid onset, and must be the
physics of the database a lookup reads (:func:`~trajdb.setup.common.check_physics`).
"""

from __future__ import annotations

from dataclasses import dataclass

from trajdb.impact.registry import impact_model_from_mapping
from trajdb.physics import Physics
from trajdb.setup.common import (FlowConfig, LiftedGrains, TrajectoryConfig, bed_items, check_trajectory_turbulence,
                                 check_turbulence_model, flow_items, physics_section, sync_impact_physics,
                                 turbulence_section)
from trajdb.setup.feedback import StressAveraging
from trajdb.setup.schema import Section, Setup, built, integer, number, section

__all__ = ["AncestorConfig", "GenealogyParams", "EntrainmentConfig", "DESParams", "DESFeedbackConfig", "GenealogyConfig",
           "DESConfig"]

_IMPACT_DOC = "dissipation and ejection models"


@dataclass(frozen=True)
class AncestorConfig(Section):
    """The N(0) identical ancestors of Algorithm 2 (line 3), ``[ancestors]``."""

    SECTION = "ancestors"
    e1: float = number(plausible="energy", doc="ejection energy (Table 5.2: 1e-7)")
    theta1: float = number(units="degree", lo=0.0, hi=90.0, lo_open=True, hi_open=True,
                           doc="ejection angle from the vertical (Table 5.2: 45)")
    phi1: float = number(units="degree", lo=-180.0, hi=180.0,
                         doc="ejection angle from the wind direction (Table 5.2: 0)")
    d: float = number(plausible="diameter", doc="diameter (Table 5.2: 5e-4)")
    n: int = integer(1, lo=1, hi=1e9, doc="number of ancestors N(0) (§5.3: one)")


@dataclass(frozen=True)
class GenealogyParams(Section):
    """Parameters of Algorithm 2 itself, ``[genealogy]``.

    Generations 0..g_max are simulated: each is flown, impacts, and gives the
    next.  If a generation would hold more than ``max_grains`` grains the run
    stops there (``stop_reason = "grain_cap"``) and later generations are NaN.
    """

    SECTION = "genealogy"
    g_max: int = integer(15, lo=0, hi=100_000, doc="maximum generation G_max (§5.3: 15)")
    max_grains: int = integer(2_000_000, lo=1, hi=1e9, doc="particle cap of a generation")


@dataclass(frozen=True)
class EntrainmentConfig(LiftedGrains):
    """Fluid entrainment of Algorithm 3, Eqs. (3.7)-(3.8): f_wind(N) = f0 exp(-N / N_inf), ``[entrainment]``."""

    f0: float = number(1.0e3, units="Hz", lo=0.0, lo_open=True,
                       doc="fluid-entrainment frequency of the empty system (Table 5.3: 1e3)")
    n_inf: float = number(100.0, units="1", lo=0.0, lo_open=True, doc="decay scale N_inf (Table 5.3: 100)")

    def model(self, diameters, physics=None):
        """The :class:`~trajdb.entrainment.FrequencyEntrainment` of this section on a bed (its fluid onset with
        ``physics``, default: the thesis's)."""
        from trajdb.entrainment import FrequencyEntrainment

        return FrequencyEntrainment(f0=self.f0, n_inf=self.n_inf, ejection=self.fluid_ejection(),
                                    diameters=diameters, onset=self.fluid_onset(physics))


@dataclass(frozen=True)
class DESParams(Section):
    """Parameters of Algorithm 3 itself, ``[des]``.

    Steady state: the run reached t_final and |N_in f_in - f_out| <=
    steady_tolerance f_out (Eq. 5.1).  ``pool_roots`` and ``pool_budget`` are
    speed and memory knobs of the batched event loop; they are part of the
    setup because the random stream depends on them.
    """

    SECTION = "des"
    n0: int = integer(1, lo=0, hi=1e9, doc="grains at t = 0, drawn by Eq. (3.8) (Table 5.3: 1)")
    t_final: float = number(3.0, units="s", lo=0.0, lo_open=True, doc="final time T_final (§5.4: 3)")
    t_transient: float = number(1.5, units="s", lo=0.0, hi="t_final", hi_open=True,
                                doc="start of the statistics window (Table 5.4: 1.5)")
    record_dt: float = number(1.0e-3, units="s", lo=0.0, hi="t_final", lo_open=True,
                              doc="spacing of the sampled N(t)")
    max_particles: int = integer(100_000, lo=1, hi=1e9, doc="particle cap: stop, 'no steady state'")
    max_events: int = integer(20_000_000, lo=1, hi=1e10, doc="event cap (bounds memory and time)")
    steady_tolerance: float = number(0.05, units="1", lo=0.0, hi=1.0, lo_open=True,
                                     doc="relative tolerance of the Eq. (5.1) balance")
    pool_roots: int = integer(512, lo=1, hi=1e7, doc="fluid grains whose descendants are drawn in one batch")
    pool_budget: int = integer(4_000_000, lo=1, hi=1e10, doc="grain flights in one growth of a batch")

    def check(self) -> None:
        if self.n0 + 1 > self.max_particles:
            raise ValueError(f"des.n0 = {self.n0} must be below des.max_particles = {self.max_particles}")


@dataclass(frozen=True)
class DESFeedbackConfig(StressAveraging):
    """Wind feedback of Algorithm 3 (``flow.feedback = "kok2009"``): the batched event loop of
    :mod:`trajdb.simulate.des_feedback` on a trajectory model with wind states (a wind family);
    ``relax_time`` is :class:`~trajdb.setup.feedback.StressAveraging`'s."""
    lx: float = number(0.05, units="m", lo=0.0, lo_open=True,
                       doc="bed length the stress and the flux are counted over (Algorithm 1's box)")
    ly: float = number(0.05, units="m", lo=0.0, lo_open=True, doc="bed width")
    slab_dt: float = number(0.005, units="s", lo=0.0, lo_open=True,
                            doc="events are handled in slabs of this length; the wind state moves between slabs")
    steady_tolerance: float = number(0.15, units="1", lo=0.0, lo_open=True,
                                     doc="steady if the mean N of the window's halves differs by at most this")


class _SamplerSetup:
    """What both sampler setups share: coverage items of the flow, the bed and the impact model."""

    MODEL_SECTION = "trajectory"

    def check(self) -> None:
        sync_impact_physics(self)
        if self.flow.feedback != "none" and self.ALGORITHM != "des":
            raise ValueError(f"flow.feedback = {self.flow.feedback!r}: wind feedback is available in Algorithms 1 "
                             f"and 3, not in the {self.ALGORITHM} sampler; allowed here: 'none'")
        if self.flow.feedback != "none" and self.turbulence.active and self.trajectory.model != "family":
            raise ValueError(f"turbulence.model = {self.turbulence.model!r} with flow.feedback = "
                             f"{self.flow.feedback!r} needs trajectory.model = 'family' (a stochastic wind family, "
                             f"trajdb.stochastic_family), not {self.trajectory.model!r}")
        check_trajectory_turbulence(self)

    def check_model(self, model) -> None:
        """Refuse a trajectory model that does not fly in this setup's ``[turbulence]`` (:func:`check_coverage`)."""
        check_turbulence_model(self, model)

    def _common_items(self):
        yield from flow_items(self.flow)
        yield from bed_items(self.impact.diameters)
        ej = getattr(self.impact, "ejection_joules", None)
        if ej is not None and hasattr(ej, "e_min"):
            yield "impact.ejection.e_min", ej.e_min, "J", "e1", True
        ang = getattr(self.impact, "angles", None)  # the thesis's model; splash functions draw their own
        if ang is not None:
            for i, side in enumerate(("low", "high")):
                yield f"impact.angles.theta ({side})", ang.theta[i], "degree", "theta1", False
                yield f"impact.angles.phi ({side})", ang.phi[i], "degree", "phi1", False


@dataclass(frozen=True, kw_only=True)
class GenealogyConfig(_SamplerSetup, Setup):
    """A setup of Algorithm 2 (genealogy tree), e.g. Table 5.2."""

    ALGORITHM = "genealogy"
    flow: FlowConfig = section(FlowConfig, required=True)
    physics: Physics = physics_section()
    ancestors: AncestorConfig = section(AncestorConfig, required=True)
    impact: object = built(impact_model_from_mapping, doc=_IMPACT_DOC)
    genealogy: GenealogyParams = section(GenealogyParams)
    trajectory: TrajectoryConfig = section(TrajectoryConfig)
    turbulence: object = turbulence_section()

    def coverage_items(self):
        """(field, value, units, database axis, lower bound only) of everything a run may fly."""
        yield from self._common_items()
        yield "ancestors.d", self.ancestors.d, "m", "d", False
        a = self.ancestors
        yield "ancestors.e1", a.e1, "J", "e1", False
        yield "ancestors.theta1", a.theta1, "degree", "theta1", False
        yield "ancestors.phi1", a.phi1, "degree", "phi1", False


@dataclass(frozen=True, kw_only=True)
class DESConfig(_SamplerSetup, Setup):
    """A setup of Algorithm 3 (discrete events), e.g. Table 5.3."""

    ALGORITHM = "des"
    flow: FlowConfig = section(FlowConfig, required=True)
    physics: Physics = physics_section()
    impact: object = built(impact_model_from_mapping, doc=_IMPACT_DOC)
    entrainment: EntrainmentConfig = section(EntrainmentConfig)
    des: DESParams = section(DESParams)
    trajectory: TrajectoryConfig = section(TrajectoryConfig)
    feedback: DESFeedbackConfig = section(DESFeedbackConfig)
    turbulence: object = turbulence_section()

    def entrainment_model(self):
        """The fluid-entrainment model on the impact model's bed, its fluid onset with the setup's physics."""
        return self.entrainment.model(self.impact.diameters, self.physics)

    def coverage_items(self):
        """(field, value, units, database axis, lower bound only) of everything a run may fly."""
        yield from self._common_items()
        ent = self.entrainment
        for i, side in enumerate(("low", "high")):
            yield f"entrainment.e1 ({side})", ent.e1[i], "J", "e1", False
            yield f"entrainment.theta ({side})", ent.theta[i], "degree", "theta1", False
            yield f"entrainment.phi ({side})", ent.phi[i], "degree", "phi1", False

