"""Calibration on the saltation layer: impacts, the Creyssels et al. 2009 Q(u*) and zq(u*) jointly.

The free splash parameters of an Algorithm 1 preset are fitted on three kinds
of calibration data at once (wind-tunnel and laboratory sets only; the field
sets of the measurements file are never read here):

* the measured grain-bed impacts, as ``trajdb calibrate-impact`` weighs them
  (:mod:`trajdb.calibration`: residuals (model - measured) / sigma of the
  restitution, its spread and the rebound angle, sigma = 10 % or the spread
  the source gives);
* the Creyssels et al. 2009 wind-tunnel Q at its six u* (the model's total Q,
  every airborne grain, as :mod:`trajdb.studies.measured` compares it);
* the Creyssels zq at the same six u*, the model's q(z) seen through the
  tunnel's operator (:data:`trajdb.instruments.OPERATORS`, ln q fitted over
  0-2 cm).

Loss.  ``sum(ln(Q_m / Q_o)^2 + ln(zq_m / zq_o)^2) / SIGMA_LN^2 + chi2_impact``:
the tunnel's twelve numbers are weighted as the impact means are, each with
a relative uncertainty of :data:`SIGMA_LN` (10 %), so the loss is one
chi-square.  Every Algorithm 1 run uses the same seed (common random
numbers), so the loss is a deterministic function of the parameters.
:func:`layer_residuals` gives the residual vector, :func:`evaluate` one
evaluation with its per-u* ratios, :func:`fit_layer` the search (least squares
within :data:`LAYER_BOUNDS`); :func:`fit_table_markdown` writes the
search's table.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from trajdb.calibration import build_model, load_impact_observations, predict, select_observations
from trajdb.instruments import OPERATORS, apply_operator
from trajdb.measurements import load_flux_datasets
from trajdb.studies.flux import run_cases

__all__ = ["SIGMA_LN", "IMPACT_QUANTITIES", "TUNNEL_SET", "LAYER_BOUNDS", "tunnel_points", "impact_residuals",
           "evaluate", "layer_residuals", "fit_layer", "fit_table_markdown"]

#: Relative uncertainty given to each tunnel Q and zq in the loss (as the impact means' 10 %) [1]
SIGMA_LN = 0.10
#: The impact quantities of the loss (those of the angle-aware splash's impact fit)
IMPACT_QUANTITIES = ("restitution", "restitution_std", "rebound_angle")
#: The wind-tunnel set fitted (a calibration set of the measurements file)
TUNNEL_SET = "Creyssels2009"
#: Bounds of the parameters a layer fit may free (``[impact]`` keys of the Kok & Renno splash)
LAYER_BOUNDS = {"gamma": (0.5, 40.0), "alpha_ej_divisor": (0.5, 6.0), "ejecta_angle": (20.0, 80.0),
                "a": (0.005, 0.08), "e_a": (0.5, 0.95), "e_b": (0.2, 1.0), "rebound_angle_0": (8.0, 35.0),
                "rebound_angle_slope": (0.0, 1.2)}


def tunnel_points(measurements=None) -> tuple[np.ndarray, np.ndarray, float]:
    """u* [m s-1], Q [kg m-1 s-1] and zq [m] of the fitted wind-tunnel set (:data:`TUNNEL_SET`)."""
    for s in load_flux_datasets(measurements):
        if s.label == TUNNEL_SET:
            if s.role != "calibration":
                raise ValueError(f"{TUNNEL_SET}: role {s.role!r}; only calibration sets may be fitted")
            if s.zq is None:
                raise ValueError(f"{TUNNEL_SET}: the measurements file gives no zq")
            return np.asarray(s.ustar, float), np.asarray(s.Q, float), float(s.zq)
    raise ValueError(f"{TUNNEL_SET}: not in the measurements file")


def _impact_table(config) -> dict[str, Any]:
    import tomllib

    with open(config, "rb") as f:
        doc = tomllib.load(f)
    if "impact" not in doc:
        raise ValueError(f"{config}: no [impact] table")
    return dict(doc["impact"])


def impact_residuals(config, params: Mapping[str, float], observations=None) -> np.ndarray:
    """(model - measured) / sigma of every impact mean of :data:`IMPACT_QUANTITIES` for the preset's splash
    with ``params`` set (the model's closed form; no Algorithm 1 run)."""
    doc = _impact_table(config)
    name = doc.pop("model")
    obs = observations if observations is not None else select_observations(
        load_impact_observations(), quantities=IMPACT_QUANTITIES)
    model = build_model(name, params, doc)
    pred = predict(model, obs)
    return (pred - np.array([o.value for o in obs])) / np.array([o.sigma for o in obs])


def _operator_zq(op, run) -> float:
    """zq [m] of a run through ``op``; NaN where the operator has too few heights with flux to fit."""
    try:
        return apply_operator(op, run["z"], run["mass_flux"]).zq
    except ValueError:
        return math.nan


def evaluate(config, params: Mapping[str, float], *, seed: int = 0, workers: int = 1,
             overrides: Mapping[str, Any] | None = None, measurements=None,
             runner: Callable[[list], list] | None = None, observations=None) -> dict[str, Any]:
    """One evaluation of the layer loss: Algorithm 1 at the tunnel's six u* with ``params`` in ``[impact]``.

    ``overrides`` are applied to every run (e.g. ``{"turbulence.model": "langevin"}``); ``runner`` maps a
    list of override mappings to run summaries (default :func:`trajdb.studies.flux.run_cases` with
    ``workers``).  Returns the per-u* Q and zq ratios, the impact chi-square, the tunnel chi-square and
    the loss.
    """
    u, q_obs, zq_obs = tunnel_points(measurements)
    base = {**dict(overrides or {}), **{f"impact.{k}": float(v) for k, v in params.items()}}
    cases = [{**base, "flow.ustar": float(x)} for x in u]
    runs = runner(cases) if runner is not None else run_cases(config, cases, seed, workers, False)
    op = OPERATORS[TUNNEL_SET]
    zq = np.array([_operator_zq(op, r) for r in runs])
    q = np.array([r["Q"] for r in runs])
    q_ratio, zq_ratio = q / q_obs, zq / zq_obs
    r_imp = impact_residuals(config, params, observations)
    with np.errstate(invalid="ignore", divide="ignore"):
        r_tun = np.concatenate([np.log(q_ratio), np.log(zq_ratio)]) / SIGMA_LN
    r_tun = np.where(np.isfinite(r_tun), r_tun, 1e3)  # a run without flux or without a fit: far off
    chi2_imp, chi2_tun = float(np.sum(r_imp ** 2)), float(np.sum(r_tun ** 2))
    return {"params": dict(params), "ustar": u, "Q_ratio": q_ratio, "zq": zq, "zq_ratio": zq_ratio,
            "zq_change": float(zq.max() / zq.min() - 1.0) if np.all(np.isfinite(zq)) else math.nan,
            "steady": np.array([r["steady_state"] for r in runs]), "chi2_impact": chi2_imp, "chi2_tunnel": chi2_tun,
            "loss": chi2_imp + chi2_tun, "residuals": np.concatenate([r_tun, r_imp]),
            "wall_time": float(sum(r["wall_time"] for r in runs))}


def layer_residuals(config, free: Sequence[str], fixed: Mapping[str, float] | None = None,
                    **kwargs) -> Callable[[np.ndarray], np.ndarray]:
    """The residual vector of the loss as a function of the ``free`` parameters' values (for
    ``scipy.optimize.least_squares``); every evaluation is kept in the returned function's ``history``."""
    history: list[dict[str, Any]] = []

    def fun(x):
        params = {**dict(fixed or {}), **{k: float(v) for k, v in zip(free, x)}}
        ev = evaluate(config, params, **kwargs)
        history.append(ev)
        return ev["residuals"]

    fun.history = history
    return fun


def fit_layer(config, start: Mapping[str, float], *, x_scale: Sequence[float] | None = None,
              diff_step: float = 0.08, max_evaluations: int = 60, **kwargs) -> dict[str, Any]:
    """Fit the parameters of ``start`` (names of :data:`LAYER_BOUNDS`) by ``scipy.optimize.least_squares``.

    Trust-region reflective within :data:`LAYER_BOUNDS`, forward differences of ``diff_step`` of each
    value (steps larger than the runs' noise), at most ``max_evaluations`` loss evaluations; ``kwargs``
    go to :func:`evaluate` (``seed``, ``workers``, ``overrides``, ``runner``).  Returns the best
    evaluation (``best``), every evaluation (``history``), the standard errors from the Jacobian at
    the end scaled by the reduced chi-square (``se``; rough where the loss is noisy) and scipy's message.
    """
    from scipy.optimize import least_squares

    free = list(start)
    unknown = sorted(set(free) - set(LAYER_BOUNDS))
    if unknown:
        raise ValueError(f"fit_layer: no bounds for {unknown}; allowed: {sorted(LAYER_BOUNDS)}")
    fun = layer_residuals(config, free, **kwargs)
    lo, hi = zip(*(LAYER_BOUNDS[k] for k in free))
    res = least_squares(fun, [float(start[k]) for k in free], bounds=(lo, hi), method="trf",
                        x_scale=list(x_scale) if x_scale is not None else 1.0, diff_step=diff_step,
                        max_nfev=max_evaluations)
    best = min(fun.history, key=lambda e: e["loss"])
    dof = max(res.fun.size - len(free), 1)
    with np.errstate(invalid="ignore"):
        cov = np.linalg.pinv(res.jac.T @ res.jac) * best["loss"] / dof
    se = dict(zip(free, np.sqrt(np.clip(np.diag(cov), 0.0, None)).tolist()))
    return {"best": best, "history": fun.history, "se": se, "message": str(res.message)}


def _fmt_ratios(r) -> str:
    return ", ".join(f"{x:.2f}" for x in r)


def fit_table_markdown(rows: Sequence[Mapping[str, Any]], free: Sequence[str]) -> str:
    """A markdown table of evaluations: parameters, losses, per-u* Q and zq ratios and zq's change over u*.

    A parameter an evaluation's model does not have (not in its ``params``) is shown as "-".
    """
    head = ["#", *free, "chi2 impact", "chi2 tunnel", "loss", "Q ratio at the six u*", "zq ratio (0-2 cm)",
            "zq change over u*"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, ev in enumerate(rows):
        cells = [str(ev.get("label", i)), *(f"{ev['params'][k]:.4g}" if k in ev["params"] else "-" for k in free),
                 f"{ev['chi2_impact']:.1f}", f"{ev['chi2_tunnel']:.1f}", f"{ev['loss']:.1f}",
                 _fmt_ratios(ev["Q_ratio"]), _fmt_ratios(ev["zq_ratio"]), f"{100 * ev['zq_change']:+.0f} %"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
