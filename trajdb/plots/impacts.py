"""Figures of the impact calibration: measured grain-bed impacts against impact models, per observation.

* :func:`fig_impact_calibration`: restitution and rebound angle against the
  impact angle (natural sand), ejecta count against the impact speed, and the
  Beladjine et al. (2007) bead impacts (restitution, number and speed of
  ejecta against the impact angle).  Measured: filled markers, one per
  observation; every model: a curve, and its value at each fitted
  observation (open markers), so the residual of each is seen.
* :func:`make_impact`: run the default calibrations of
  :mod:`trajdb.calibration` (``trajdb figures impact``) and write the figure,
  the fit reports and the fitted presets.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from trajdb.calibration import ImpactObservation, predict

__all__ = ["fig_impact_calibration", "make_impact", "NATURAL_SAND_SOURCES"]

#: Natural-sand impact experiments of the measurements file (Beladjine 2007 are glass beads, You-Xing 2019 fits)
NATURAL_SAND_SOURCES = ("Rice1995", "Willetts1989", "Zhou2006", "Chen2018", "Rioual2020", "Gordon2009", "Gordon2021")
_MARKERS = dict(zip(NATURAL_SAND_SOURCES + ("YouXing2019",), "osD^v<>P"))
_SAND = dict(v=3.5, d=2.42e-4)  # conditions of the natural-sand model curves (a typical saltation impact)
_BEAD = dict(v=26.0, d=6.0e-3)  # Beladjine et al. 2007


def _curve(model, quantity, v, theta, d):
    obs = [ImpactObservation("curve", "", quantity, float(vv), float(t), d, 1.0, 1.0)
           for vv, t in np.broadcast(v, theta)]
    return predict(model, obs, n=3000, seed=1)


def fig_impact_calibration(observations: Sequence[ImpactObservation], models: Mapping[str, object],
                           fitted: Mapping[str, Sequence[ImpactObservation]] | None = None) -> Figure:
    """Measured impacts against ``models`` (label -> impact model); ``fitted`` (label -> the observations the
    model was fitted to) marks each fitted observation's model value."""
    fig = Figure(figsize=(12.5, 7.2), layout="constrained")
    ax = fig.subplots(2, 3)
    colors = {lab: f"C{i}" for i, lab in enumerate(models)}
    th = np.linspace(4.0, 60.0, 40)
    panels = [  # (axis, quantity, natural sand?, x name)
        (ax[0, 0], "restitution", True, "theta"), (ax[0, 1], "rebound_angle", True, "theta"),
        (ax[0, 2], "n_ejecta", True, "v"),
        (ax[1, 0], "restitution", False, "theta"), (ax[1, 1], "n_ejecta", False, "theta"),
        (ax[1, 2], "ejecta_speed", False, "theta")]
    labels = {"restitution": "restitution e = V_r / V_i", "rebound_angle": "rebound angle [deg from horizontal]",
              "n_ejecta": "ejecta per impact", "ejecta_speed": "ejecta speed [m/s]"}
    for a, q, sand, xname in panels:
        cond = _SAND if sand else _BEAD
        for lab, model in models.items():
            if xname == "theta":
                a.plot(th, _curve(model, q, cond["v"], th, cond["d"]), color=colors[lab], lw=1.3, label=lab)
            else:
                vv = np.linspace(0.5, 6.0, 30)
                a.plot(vv, _curve(model, q, vv, 12.0, cond["d"]), color=colors[lab], lw=1.3, label=lab)
            for o in (fitted or {}).get(lab, ()):
                if o.quantity == q and (o.source != "Beladjine2007") == sand and (xname == "theta"):
                    a.plot(o.theta_i, predict(model, [o], n=3000, seed=1)[0], ls="none", marker="o", mfc="none",
                           mec=colors[lab], ms=5)
        for o in observations:
            if o.quantity != q or (o.source != "Beladjine2007") != sand:
                continue
            x = o.theta_i if xname == "theta" else o.v_i
            a.plot(x, o.value, ls="none", marker=_MARKERS.get(o.source, "s"), color="k", ms=4.5, alpha=0.8,
                   label=o.source)
        if q == "n_ejecta" and sand:  # Rice 1995 counts: the file gives no grain size, so no model is fitted to them
            a.set_title("ejecta vs impact speed (models at d = 242 um, 12 deg;\nRice 1995: grain size not given, "
                        "not fitted)", fontsize=8)
        elif sand:
            a.set_title(f"natural sand (models at {cond['v']:g} m/s, d = 242 um)", fontsize=8)
        else:
            a.set_title("Beladjine et al. 2007: 6 mm beads at 26 m/s", fontsize=8)
        a.set_xlabel("impact speed [m/s]" if xname == "v" else "impact angle [deg from horizontal]")
        a.set_ylabel(labels[q])
        h, lab_ = a.get_legend_handles_labels()
        uniq = dict(zip(lab_, h))
        a.legend(uniq.values(), uniq.keys(), fontsize=6, loc="best")
    fig.suptitle("Impact models against measured grain-bed impacts (filled: measured; open: model at each fitted "
                 "observation)", fontsize=10)
    return fig


def make_impact(outdir, measurements=None, *, max_angle: float = 20.0, n_monte_carlo: int = 3000) -> list[Path]:
    """The default calibrations and their figure, reports and presets (``trajdb figures impact``).

    Kok & Renno 2009: restitution mean and rebound angle fitted to the
    natural-sand impacts at most ``max_angle`` steep (saltation impacts are
    10-15 degree from the horizontal); the thesis's model with the
    speed-aware dissipation and e_min in m g d: fitted to the restitution of
    the same impacts and to Beladjine's bead impacts (restitution, ejecta
    count and speed; its angles are Eq. 4.7's and are not fitted).
    """
    from trajdb.calibration import (DEFAULT_FREE, DEFAULT_START, build_model, calibrate, load_impact_observations,
                                    select_observations, write_preset)
    from trajdb.io import provenance_attrs, write_text
    from trajdb.measurements import measurements_path
    from trajdb.plots.writer import save_figure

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
    written = [save_figure(fig_impact_calibration(obs, models, fitted), outdir / "fig_impact_calibration.png",
                           title="Impact models against measured impacts", provenance=prov)]
    for stem, res in (("kok_renno_2009", kr), ("thesis_speed_aware", th)):
        note = f"trajdb figures impact: {stem}"
        written.append(write_preset(res, outdir / f"impact_{stem}.toml", note=note))
        written.append(write_text(outdir / f"impact_{stem}.md", f"<!-- {note}; {prov['history']} -->\n\n"
                                  + res.markdown()))
    return written
