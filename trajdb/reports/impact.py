"""The impact calibration (``trajdb figures impact``): measured impacts against impact models.

:func:`make_impact` runs the default calibrations of :mod:`trajdb.calibration`
and writes the figure (:func:`trajdb.plots.impacts.fig_impact_calibration`,
its model values from :func:`impact_curves`), the fit reports and the fitted
presets.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from trajdb.calibration import (DEFAULT_FREE, DEFAULT_START, ImpactObservation, build_model, calibrate,
                                load_impact_observations, predict, select_observations, write_preset)
from trajdb.io import provenance_attrs, write_text
from trajdb.measurements import measurements_path
from trajdb.plots.impacts import (BEAD, NATURAL_SAND_SOURCES, PANELS, SAND, SPEED_AXIS, SPEED_AXIS_ANGLE, THETA_AXIS,
                                  fig_impact_calibration)
from trajdb.reports.writer import save_figure

__all__ = ["impact_curves", "make_impact"]

#: Monte Carlo impacts per model value (a fixed seed: the same curves every time)
_N_CURVE, _SEED_CURVE = 3000, 1


def _curve(model, quantity, v, theta, d):
    obs = [ImpactObservation("curve", "", quantity, float(vv), float(t), d, 1.0, 1.0)
           for vv, t in np.broadcast(v, theta)]
    return predict(model, obs, n=_N_CURVE, seed=_SEED_CURVE)


def impact_curves(models: Mapping[str, object], fitted: Mapping[str, Sequence[ImpactObservation]] | None = None):
    """The model values :func:`~trajdb.plots.impacts.fig_impact_calibration` draws, panel by panel.

    Parameters
    ----------
    models : mapping label -> impact model
    fitted : mapping label -> sequence of ImpactObservation, optional
        The observations each model was fitted to.

    Returns
    -------
    curves : dict label -> list of (x, y)
        One curve per panel of :data:`~trajdb.plots.impacts.PANELS`: the
        model's mean of the panel's quantity over the impact angle (at the
        panel's speed and grain size) or over the impact speed.
    fitted_points : dict label -> list of lists of (x, y)
        Per panel over the angle, (impact angle, the model's mean) at each
        fitted observation of the panel's quantity and material.
    """
    curves: dict[str, list] = {}
    points: dict[str, list] = {}
    for lab, model in models.items():
        curves[lab], points[lab] = [], []
        for q, sand, xname in PANELS:
            cond = SAND if sand else BEAD
            if xname == "theta":
                curves[lab].append((THETA_AXIS, _curve(model, q, cond["v"], THETA_AXIS, cond["d"])))
            else:
                curves[lab].append((SPEED_AXIS, _curve(model, q, SPEED_AXIS, SPEED_AXIS_ANGLE, cond["d"])))
            points[lab].append([(o.theta_i, predict(model, [o], n=_N_CURVE, seed=_SEED_CURVE)[0])
                                for o in (fitted or {}).get(lab, ())
                                if o.quantity == q and (o.source != "Beladjine2007") == sand and xname == "theta"])
    return curves, points


def make_impact(outdir, measurements=None, *, max_angle: float = 20.0, n_monte_carlo: int = 3000) -> list[Path]:
    """The default calibrations and their figure, reports and presets (``trajdb figures impact``).

    Kok & Renno 2009: restitution mean and rebound angle fitted to the
    natural-sand impacts at most ``max_angle`` steep (saltation impacts are
    10-15 degree from the horizontal); the thesis's model with the
    speed-aware dissipation and e_min in m g d: fitted to the restitution of
    the same impacts and to Beladjine's bead impacts (restitution, ejecta
    count and speed; its angles are Eq. 4.7's and are not fitted).
    """
    mpath = measurements_path(measurements)  # read before any folder is made: a bad file leaves nothing behind
    obs = load_impact_observations(mpath)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    sand = select_observations(obs, sources=[s for s in NATURAL_SAND_SOURCES if any(o.source == s for o in obs)],
                               max_angle=max_angle)
    beads = select_observations(obs, sources=["Beladjine2007"])
    kr = calibrate("kok_renno_2009", sand, DEFAULT_FREE["kok_renno_2009"], fixed=DEFAULT_START["kok_renno_2009"])
    thesis_obs = [o for o in sand if o.quantity == "restitution"] + [o for o in beads if o.quantity != "rebound_angle"]
    th = calibrate("thesis", thesis_obs, DEFAULT_FREE["thesis"], fixed=DEFAULT_START["thesis"],
                   n_monte_carlo=n_monte_carlo)
    published = build_model("kok_renno_2009", {}, DEFAULT_START["kok_renno_2009"])
    models = {"Kok & Renno 2009 (published)": published, "Kok & Renno 2009 (fitted)": kr.model,
              "thesis, speed-aware (fitted)": th.model}
    fitted = {"Kok & Renno 2009 (fitted)": kr.observations, "thesis, speed-aware (fitted)": th.observations}
    prov = provenance_attrs("Impact models against measured impacts", {"measurements": str(mpath),
                                                                       "max_angle_deg": max_angle})
    written = [save_figure(fig_impact_calibration(obs, *impact_curves(models, fitted)), outdir / "fig_impact_calibration.png",
                           title="Impact models against measured impacts", provenance=prov)]
    for stem, res in (("kok_renno_2009", kr), ("thesis_speed_aware", th)):
        note = f"trajdb figures impact: {stem}"
        written.append(write_preset(res, outdir / f"impact_{stem}.toml", note=note))
        written.append(write_text(outdir / f"impact_{stem}.md", f"<!-- {note}; {prov['history']} -->\n\n"
                                  + res.markdown()))
    return written
