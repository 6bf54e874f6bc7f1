"""Calibrating impact models on measured grain-bed impacts: observations, a stated loss, a fit, a preset.

Observations (:func:`load_impact_observations`) come from the impact
experiments of the measurements file (``supplementary.impact_experiments``)
and from the You-Xing et al. (2019) fits of the reference thesis
(Eqs. 1.8-1.10 at the nine impact groups of Fig. 1.11):

* restitution e = V_r / V_i of rebounding grains (Rice et al. 1995 natural
  sand, Willetts et al. 1989, Zhou 2006, Chen 2018, Rioual 2020, Gordon 2009,
  2021, You-Xing 2019; Beladjine et al. 2007 glass beads), and its spread
  (You-Xing 2019);
* rebound angle from the horizontal (the same sets);
* number and speed of ejecta (Beladjine 2007: 6 mm beads; Rice 1995: read,
  but the file gives no grain size, so they cannot constrain a size-scaled
  model: :func:`calibrate` leaves them out and says so in its report; the
  You-Xing 2019 ejecta fits are not read, the thesis gives no grain size
  either).

Loss.  Weighted least squares of the model's mean of each observed quantity
at the observation's impact speed and angle, each residual divided by the
observation's uncertainty sigma = 10 % of its value (the digitised values
are approximate to a few per cent; the scatter between experiments on
natural sand is about as large), or the spread the source gives.  The fit
(:func:`calibrate`, scipy ``least_squares`` within bounds) reports each
parameter with its standard error from the Jacobian (scaled by the reduced
chi-square), and the residual of every observation.  :func:`write_preset`
writes the fitted model as an ``[impact]`` TOML table with a comment on
every value saying where it came from.

The model's predictions are closed-form where the model offers them
(:meth:`trajdb.impact.SplashKokRenno2009.expected`) and Monte Carlo with a
fixed seed (common random numbers) otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from trajdb.io import to_toml_line
from trajdb.measurements import read_measurements
from trajdb.physics import DEFAULT_PHYSICS, Physics, particle_mass

__all__ = ["ImpactObservation", "load_impact_observations", "select_observations", "predict", "build_model",
           "calibrate", "CalibrationResult", "preset_text", "write_preset", "QUANTITIES", "FREE_PARAMETERS",
           "LOG_PARAMETERS", "DEFAULT_FREE", "DEFAULT_START"]

#: Observed quantities: name -> units
QUANTITIES = {"restitution": "1", "restitution_std": "1", "rebound_angle": "degree", "n_ejecta": "1",
              "ejecta_speed": "m s-1"}
#: Parameters a calibration may free, per impact model: name -> (lower, upper) bound.  The thesis's model
#: (``model = "thesis"``) names them by section, as a setup's ``[impact]`` table does.
FREE_PARAMETERS = {
    "kok_renno_2009": {"alpha_r2_mean": (0.02, 0.98), "alpha_r2_std": (0.0, 0.6), "rebound_angle": (5.0, 90.0),
                       "a": (0.001, 1.0), "alpha_ej_divisor": (0.2, 20.0), "ejecta_angle": (5.0, 90.0),
                       "B": (0.1, 1.0)},
    "thesis": {"dissipation.alpha_inf": (0.0, 0.98), "dissipation.alpha_sup": (0.02, 0.999),
               "dissipation.alpha0_inf": (0.01, 0.98), "dissipation.alpha0_sup": (0.02, 1.0),
               "dissipation.e_inf": (1e-13, 1e-3), "dissipation.e_sup": (1e-13, 1e-3),
               "dissipation.v_inf": (0.1, 1e4), "dissipation.v_sup": (0.1, 1e4),
               "ejection.e_min": (1e-14, 1e4)},
}
#: What ``trajdb calibrate-impact`` frees by default, per model
DEFAULT_FREE = {"kok_renno_2009": ("alpha_r2_mean", "rebound_angle"),
                "thesis": ("dissipation.alpha0_inf", "dissipation.alpha0_sup", "dissipation.v_sup", "ejection.e_min")}
#: The model a calibration starts from when no ``[impact]`` table is given (the bed: Creyssels et al. 2009's sand)
DEFAULT_START = {
    "kok_renno_2009": {"diameters": {"model": "dirac", "d": 2.42e-4}},
    "thesis": {"dissipation": {"model": "speed_angle", "alpha0_inf": 0.3, "alpha0_sup": 0.8, "v_inf": 40.0,
                               "v_sup": 20.0},
               "ejection": {"model": "sequential", "e_min": 1.0, "e_min_units": "mgd"},
               "diameters": {"model": "dirac", "d": 2.42e-4}},
}
#: Scale parameters, fitted in log10 (they span decades)
LOG_PARAMETERS = frozenset({"dissipation.e_inf", "dissipation.e_sup", "dissipation.v_inf", "dissipation.v_sup",
                            "ejection.e_min"})
_REL_SIGMA = 0.10
#: Impact groups of You-Xing et al. 2019 (thesis Fig. 1.11-a: V_i mean [m/s], theta_i mean [degree])
YOUXING_GROUPS = ((3.2, 23.2), (4.1, 21.8), (5.4, 21.9), (2.6, 30.7), (3.7, 30.6), (5.4, 37.6), (4.0, 47.1),
                  (5.0, 46.6), (6.2, 46.0))


@dataclass(frozen=True)
class ImpactObservation:
    """One measured mean: ``quantity`` at impact speed ``v_i`` [m s-1] and angle ``theta_i`` [degree from the
    horizontal] of grains of diameter ``d`` [m] (None: not known), with its uncertainty ``sigma``."""

    source: str
    material: str
    quantity: str
    v_i: float
    theta_i: float
    d: float | None
    value: float
    sigma: float


def _obs(source, material, quantity, v, th, d, value, sigma=None):
    value = float(value)
    return ImpactObservation(source, material, quantity, float(v), float(th), d, value,
                             float(sigma) if sigma is not None else max(_REL_SIGMA * abs(value), 1e-6))


def load_impact_observations(path=None, *, sources: Sequence[str] | None = None) -> list[ImpactObservation]:
    """The observations of the module docstring (``sources`` picks by name; default: all)."""
    doc = read_measurements(path)
    ie = doc.get("supplementary", {}).get("impact_experiments", {})
    out: list[ImpactObservation] = []
    rice = ie.get("Rice1995", {})
    for size in ("coarse", "medium", "fine"):
        r = rice.get(size)
        if not r:
            continue
        n_ej, v_ej = r.get("Nej", [None] * len(r["v1"])), r.get("vej", [None] * len(r["v1"]))
        for v1, th, ph, v2, n, ve in zip(r["v1"], r["thd"], r["phid"], r["v2"], n_ej, v_ej):
            mat = f"natural sand ({size})"
            out.append(_obs("Rice1995", mat, "restitution", v1, th, None, v2 / v1))
            out.append(_obs("Rice1995", mat, "rebound_angle", v1, th, None, ph))
            # ejecta: no grain size in the file, so a size-scaled model cannot be fitted to them (left out, shown)
            if n is not None:
                out.append(_obs("Rice1995", mat, "n_ejecta", v1, th, None, n))
            if ve is not None:
                out.append(_obs("Rice1995", mat, "ejecta_speed", v1, th, None, ve))
    wil = ie.get("Willetts1989", {})
    for size in ("coarse", "medium", "fine"):
        r = wil.get(size)
        if not r:
            continue
        for v1, th, ph, e in zip(r["v1"], r["thd"], r["phid"], r["e"]):
            out.append(_obs("Willetts1989", f"natural sand ({size})", "restitution", v1, th, None, e))
            out.append(_obs("Willetts1989", f"natural sand ({size})", "rebound_angle", v1, th, None, ph))
    for name, r in ie.get("others_Huo", {}).items():
        if not isinstance(r, dict) or "e" not in r:
            continue
        th = np.atleast_1d(r.get("thd", []))
        es = np.atleast_1d(r["e"])
        phs = np.atleast_1d(r.get("phid", [np.nan] * es.size))
        for t, e, p in zip(th, es, phs):
            # these sets give no impact speed: 3.5 m/s, typical of the others, is assumed (the models fitted
            # here barely depend on it for e and the rebound angle)
            out.append(_obs(name, "natural sand (speed not given)", "restitution", 3.5, t, None, e))
            if np.isfinite(p):
                out.append(_obs(name, "natural sand (speed not given)", "rebound_angle", 3.5, t, None, p))
    from trajdb.impact.splash import rebound_angle_params_youxing2019, restitution_params_youxing2019

    # (the You-Xing ejecta counts and speeds need a grain size that neither the file nor the thesis gives)

    for v, th in YOUXING_GROUPS:
        mu, sd = (float(x) for x in restitution_params_youxing2019(v, th))
        out.append(_obs("YouXing2019", "natural sand (fits, thesis Eq. 1.9)", "restitution", v, th, None, mu))
        out.append(_obs("YouXing2019", "natural sand (fits, thesis Eq. 1.9)", "restitution_std", v, th, None, sd))
        mu, sd = (float(x) for x in rebound_angle_params_youxing2019(v, th))
        out.append(_obs("YouXing2019", "natural sand (fits, thesis Eq. 1.8)", "rebound_angle", v, th, None,
                        math.exp(mu + 0.5 * sd * sd)))
    bel = ie.get("Beladjine2007", {})
    if bel:
        d = float(bel["d_m"])
        for th, thr, e, n, vej in zip(bel["theta_impact_deg"], bel["theta_rebound_deg"], bel["e"], bel["N_ejecta"],
                                      bel["v_ejecta_m_s"]):
            if th >= 90:  # a normal impact has no rebound angle in a plane
                continue
            for q, val in (("restitution", e), ("rebound_angle", thr), ("n_ejecta", n), ("ejecta_speed", vej)):
                out.append(_obs("Beladjine2007", f"glass beads, d = {d * 1e3:g} mm", q, bel["v_impact_m_s"], th, d,
                                val))
    if sources is not None:
        out = [o for o in out if o.source in sources]
    return out


def select_observations(observations: Sequence[ImpactObservation], *, sources: Sequence[str] | None = None,
                        quantities: Sequence[str] | None = None,
                        max_angle: float | None = None) -> list[ImpactObservation]:
    """The observations from ``sources``, of ``quantities``, at impact angles <= ``max_angle`` [degree from the
    horizontal]; ``None`` keeps all.  Unknown names are an error."""
    known_src = sorted({o.source for o in observations})
    for name, given, known in (("source", sources, known_src), ("quantity", quantities, sorted(QUANTITIES))):
        bad = sorted(set(given or ()) - set(known))
        if bad:
            raise ValueError(f"unknown {name}(s) {bad}; allowed: {known}")
    if max_angle is not None and not 0 < max_angle <= 90:
        raise ValueError(f"max_angle = {max_angle!r} degree is outside the allowed range (0, 90]")
    return [o for o in observations if (sources is None or o.source in sources)
            and (quantities is None or o.quantity in quantities) and (max_angle is None or o.theta_i <= max_angle)]


def predict(model, observations: Sequence[ImpactObservation], *, d_default: float | None = None,
            n: int = 4000, seed: int = 0) -> np.ndarray:
    """The model's mean of every observed quantity at its impact conditions.

    Closed form via ``model.expected(v_i, d)`` when the model has it;
    otherwise Monte Carlo of ``n`` impacts per observation with a fixed seed.
    ``d_default`` [m] is the grain size where an observation gives none (the
    model's bed by default).
    """
    out = np.empty(len(observations))
    physics = getattr(model, "physics", DEFAULT_PHYSICS)
    by_bed: dict = {}
    for i, o in enumerate(observations):
        by_bed.setdefault(o.d if o.d is not None else d_default, []).append(i)
    for d, idx in by_bed.items():
        # an experiment's grains are its bed's too (the ejecta of a 6 mm bead bed are 6 mm)
        m = model if d is None else _with_bed(model, d)
        if hasattr(m, "expected"):  # closed form: one call for every observation on this bed
            means = m.expected(np.array([observations[i].v_i for i in idx]), d)
            out[idx] = [float(means[observations[i].quantity][j]) for j, i in enumerate(idx)]
        else:
            for i in idx:
                out[i] = _monte_carlo(m, observations[i], d if d is not None else _bed_mean(m), physics, n, seed)
    return out


def _with_bed(model, d: float):
    """``model`` on a monodisperse bed of grains of diameter ``d`` [m]."""
    from trajdb.beds import DiracDiameter

    return dataclasses.replace(model, diameters=DiracDiameter(float(d)))


def _bed_mean(model) -> float:
    d = getattr(model, "bed_diameter", None)
    if d is not None:
        return float(d)
    lo, hi = model.diameters.bounds()
    return 0.5 * (lo + hi)


def _monte_carlo(model, o: ImpactObservation, d: float, physics: Physics, n: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    m0 = float(particle_mass(d, physics))
    e0 = 0.5 * m0 * o.v_i ** 2
    res = model.impact(np.full(n, e0), 90.0 - o.theta_i, 0.0, rng, d0=np.full(n, d))
    reb = res.is_rebound
    if o.quantity in ("restitution", "restitution_std"):
        e = np.sqrt(res.e1[reb] / e0)
        return float(e.mean() if o.quantity == "restitution" else e.std())
    if o.quantity == "rebound_angle":
        th, ph = res.theta1[reb], res.phi1[reb]
        return float(np.where(np.abs(ph) > 90, 90 + th, 90 - th).mean())
    if o.quantity == "n_ejecta":
        return float((res.n_ejected - res.rebounded).mean())
    if o.quantity == "ejecta_speed":
        m = particle_mass(res.d[~reb], physics)
        return float(np.sqrt(2 * res.e1[~reb] / m).mean())
    raise ValueError(f"unknown quantity {o.quantity!r}")


@dataclass(frozen=True)
class CalibrationResult:
    """A fitted impact model: parameters with standard errors, the loss and every residual."""

    model_name: str
    model: Any
    params: dict[str, float]
    stderr: dict[str, float]
    start: dict[str, float]
    fixed: dict[str, Any]
    observations: tuple[ImpactObservation, ...]
    predicted: np.ndarray
    loss: float
    n_observations: int
    left_out: tuple[str, ...]

    @property
    def reduced_chi2(self) -> float:
        """Loss per degree of freedom."""
        return self.loss / max(self.n_observations - len(self.params), 1)

    @property
    def residuals(self) -> np.ndarray:
        """(predicted - observed) / sigma of every observation."""
        obs = np.array([o.value for o in self.observations])
        sig = np.array([o.sigma for o in self.observations])
        return (self.predicted - obs) / sig

    def table(self) -> list[dict[str, Any]]:
        """One row per observation: source, quantity, conditions, observed, predicted, residual."""
        return [{"source": o.source, "material": o.material, "quantity": o.quantity, "v_i_m_s": o.v_i,
                 "theta_i_deg": o.theta_i, "observed": o.value, "sigma": o.sigma, "model": float(p),
                 "residual": float(r)}
                for o, p, r in zip(self.observations, self.predicted, self.residuals)]

    def markdown(self) -> str:
        """The fitted parameters and every observation's residual, as Markdown."""
        L = [f"Impact model {self.model_name}: weighted least squares of {self.n_observations} observed means "
             f"(sigma = 10 % of each value, or the spread given); chi-square per degree of freedom "
             f"{self.reduced_chi2:.3g}.", "",
             "| parameter | fitted | standard error | start (published / thesis) |", "|---|---|---|---|"]
        for k, v in self.params.items():
            se = self.stderr[k]
            se_text = f"{se:.2g}" if math.isfinite(se) else "not constrained (at a bound, or the loss is flat in it)"
            L.append(f"| {k} | {v:.4g} | {se_text} | {self.start[k]:.4g} |")
        if self.left_out:
            L += ["", "Left out: " + "; ".join(self.left_out)]
        L += ["", "| source | material | quantity | V_i [m/s] | theta_i [deg] | observed | model | residual / sigma |",
              "|---|---|---|---|---|---|---|---|"]
        for r in self.table():
            L.append(f"| {r['source']} | {r['material']} | {r['quantity']} | {r['v_i_m_s']:.2f} | "
                     f"{r['theta_i_deg']:.1f} | {r['observed']:.3g} | {r['model']:.3g} | {r['residual']:+.2f} |")
        return "\n".join(L) + "\n"


def _set_dotted(doc: dict, key: str, value) -> None:
    *head, last = key.split(".")
    for h in head:
        doc = doc.setdefault(h, {})
    doc[last] = value


def build_model(model_name: str, params: Mapping[str, float], fixed: Mapping[str, Any]):
    """The impact model ``model_name`` of the TOML-like table ``fixed`` with ``params`` (dotted names) set."""
    import copy

    from trajdb.impact.registry import impact_model_from_mapping

    doc = copy.deepcopy(dict(fixed))
    doc["model"] = model_name
    for k, v in params.items():
        _set_dotted(doc, k, float(v))
    return impact_model_from_mapping(doc)


def _get_dotted(model, key: str) -> float:
    obj = model
    for part in key.split("."):
        obj = getattr(obj, part)
    return float(obj)


def calibrate(model_name: str, observations: Sequence[ImpactObservation], free: Sequence[str], *,
              fixed: Mapping[str, Any] | None = None, start: Mapping[str, float] | None = None,
              n_monte_carlo: int = 4000, seed: int = 0) -> CalibrationResult:
    """Fit the ``free`` parameters of the impact model ``model_name`` to ``observations`` (module docstring).

    ``fixed`` holds the model's other settings as a TOML-like table, e.g.
    ``{"diameters": {"model": "dirac", "d": 2.42e-4}}``, or for the thesis's
    model ``{"dissipation": {...}, "ejection": {...}, "diameters": {...}}``;
    ``start`` the first guess (default: the model's own values).  Scale
    parameters (:data:`LOG_PARAMETERS`) are fitted in log10, from three
    starts (the first guess and 1.5 decades either side; the best fit is
    kept).  Models without a
    closed form are predicted by Monte Carlo of ``n_monte_carlo`` impacts per
    observation with one ``seed`` for every evaluation (common random numbers,
    so the loss is a deterministic function of the parameters).  Parameter
    sets the model refuses (e.g. alpha_inf >= alpha_sup) get a large residual.
    Observations the model cannot predict (a size-scaled quantity without a
    grain size) are left out and listed in the result.
    """
    from scipy.optimize import least_squares

    if model_name not in FREE_PARAMETERS:
        raise ValueError(f"calibrate: model {model_name!r} is not supported; allowed: {sorted(FREE_PARAMETERS)}")
    bounds = FREE_PARAMETERS[model_name]
    bad = [k for k in free if k not in bounds]
    if bad or not free:
        raise ValueError(f"free parameter(s) {bad or list(free)} not known for {model_name}; allowed: {sorted(bounds)}")
    fixed = dict(fixed or {})
    base = build_model(model_name, {}, fixed)
    try:
        start_values = {k: float((start or {}).get(k, _get_dotted(base, k))) for k in free}
    except AttributeError as exc:
        raise ValueError(f"calibrate: a free parameter is not a field of the fixed model ({exc}); name the model "
                         f"that has it in `fixed` (e.g. dissipation.model = 'speed_angle' for v_inf)") from None
    size_scaled = {"n_ejecta", "ejecta_speed"}
    use = [o for o in observations if not (o.quantity in size_scaled and o.d is None)]
    left = sorted({f"{o.source} {o.quantity} (no grain size)" for o in observations if o not in use})
    if len(use) <= len(free):
        raise ValueError(f"calibrate: {len(use)} usable observations for {len(free)} free parameters")
    logs = np.array([k in LOG_PARAMETERS for k in free])

    def to_x(values):
        v = np.asarray(values, float)
        return np.where(logs, np.log10(np.maximum(v, 1e-300)), v)

    def from_x(x):
        return np.where(logs, 10.0 ** np.asarray(x), x)

    lo = to_x([bounds[k][0] for k in free])
    hi = to_x([bounds[k][1] for k in free])
    x0 = np.clip(to_x([start_values[k] for k in free]), lo, hi)
    obs = np.array([o.value for o in use])
    sig = np.array([o.sigma for o in use])

    def resid(x):
        try:
            model = build_model(model_name, dict(zip(free, from_x(x))), fixed)
        except ValueError:  # outside the model's own constraints: a wall
            return np.full(len(use), 1e3)
        return (predict(model, use, n=n_monte_carlo, seed=seed) - obs) / sig

    # the Monte Carlo losses are rough at small scales: start also 1.5 decades either side in the scale parameters
    starts = [x0] + ([np.clip(x0 + logs * off, lo, hi) for off in (-1.5, 1.5)] if logs.any() else [])
    fits = [least_squares(resid, x, bounds=(lo, hi), x_scale="jac", diff_step=1e-2) for x in starts]
    fit = min(fits, key=lambda f: float(np.sum(f.fun ** 2)))
    dof = max(len(use) - len(free), 1)
    chi2 = float(np.sum(fit.fun ** 2))
    # standard errors from the Jacobian, scaled by the reduced chi-square; a parameter the loss does not feel
    # (at a bound, or flat under the Monte Carlo noise) has none (NaN), the others are computed without it
    J = np.asarray(fit.jac, float)
    norms = np.linalg.norm(J, axis=0)
    live = norms > 1e-8 * max(float(norms.max(initial=0.0)), 1e-300)
    active = live & (fit.active_mask == 0)
    se_x = np.full(len(free), np.nan)
    if active.any():
        Ja = J[:, active]
        try:
            cov = np.linalg.inv(Ja.T @ Ja) * chi2 / dof
            se_x[active] = np.sqrt(np.maximum(np.diag(cov), 0.0))
        except np.linalg.LinAlgError:
            pass
    values = from_x(fit.x)
    se = np.where(logs, math.log(10.0) * values * se_x, se_x)
    params = {k: float(v) for k, v in zip(free, values)}
    model = build_model(model_name, params, fixed)
    return CalibrationResult(model_name, model, params, {k: float(e) for k, e in zip(free, se)}, start_values, fixed,
                             tuple(use), predict(model, use, n=n_monte_carlo, seed=seed), chi2, len(use),
                             tuple(left))


def _field_lines(obj, result: CalibrationResult, prefix: str, skip=("diameters", "physics")) -> list[str]:
    from trajdb.impact.kokrenno import KOK_RENNO_2009

    lines = []
    for f in dataclasses.fields(obj):
        if not f.init or f.name in skip:
            continue
        v = getattr(obj, f.name)
        key = prefix + f.name
        if key in result.params:
            why = f"fitted: {v:.4g} +- {result.stderr[key]:.2g} (impact experiments)"
        elif result.model_name == "kok_renno_2009" and f.name in KOK_RENNO_2009:
            why = "Kok & Renno 2009 (as published)"
        elif _has_dotted(result.fixed, key):
            why = "set for the calibration (fixed)"
        else:
            why = "trajdb default"
        lines.append(to_toml_line(f.name, list(v) if isinstance(v, tuple) else v, why))
    return lines


def _has_dotted(doc: Mapping, key: str) -> bool:
    for part in key.split("."):
        if not isinstance(doc, Mapping) or part not in doc:
            return False
        doc = doc[part]
    return True


def preset_text(result: CalibrationResult, *, note: str = "") -> str:
    """The fitted model as ``[impact]`` TOML tables, each value with a comment saying where it comes from."""
    from datetime import datetime, timezone

    from trajdb._version import __version__

    made = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    lines = [f"# Impact model {result.model_name}, calibrated by trajdb.calibration ({note or 'trajdb calibrate-impact'});"
             f" trajdb {__version__}, {made}.",
             f"# Loss: weighted least squares of {result.n_observations} measured means (chi-square per degree of "
             f"freedom {result.reduced_chi2:.3g}); sources: " + ", ".join(sorted({o.source for o in result.observations}))
             + ".", "[impact]", to_toml_line("model", result.model_name, None)]
    m = result.model
    if result.model_name == "thesis":
        lines += _field_lines(m, result, "", skip=("dissipation", "ejection", "angles", "diameters", "physics"))
        for sec in ("dissipation", "ejection"):
            obj = getattr(m, sec)
            from trajdb.impact.registry import DISSIPATION_MODELS, EJECTION_MODELS

            names = {v: k for k, v in (DISSIPATION_MODELS if sec == "dissipation" else EJECTION_MODELS).items()}
            lines += ["", f"[impact.{sec}]", to_toml_line("model", names[type(obj)], None)]
            lines += _field_lines(obj, result, sec + ".")
        lines += ["", "[impact.angles]"] + _field_lines(m.angles, result, "angles.")
    else:
        lines += _field_lines(m, result, "")
    bed = result.fixed.get("diameters")
    if bed:
        lines += ["", "[impact.diameters]  # the bed of the calibration setup"]
        lines += [to_toml_line(k, v, None) for k, v in bed.items()]
    return "\n".join(lines) + "\n"


def write_preset(result: CalibrationResult, path, *, note: str = "") -> Path:
    """Write :func:`preset_text` to ``path`` (atomically: never a half-written file there)."""
    from trajdb.io import write_text

    return write_text(path, preset_text(result, note=note))
