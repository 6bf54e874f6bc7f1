"""Figure of the impact calibration: measured grain-bed impacts against impact models, per observation.

:func:`fig_impact_calibration` draws restitution and rebound angle against
the impact angle (natural sand), ejecta count against the impact speed, and
the Beladjine et al. (2007) bead impacts (restitution, number and speed of
ejecta against the impact angle).  Measured: filled markers, one per
observation; every model: a curve, and its value at each fitted observation
(open markers), so the residual of each is seen.  The model values are
computed beforehand (:func:`trajdb.reports.impact.impact_curves`, over the
panels of :data:`PANELS`); :func:`trajdb.reports.impact.make_impact` runs the
default calibrations and writes the figure, the fit reports and the presets.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

__all__ = ["fig_impact_calibration", "NATURAL_SAND_SOURCES", "PANELS", "SAND", "BEAD", "THETA_AXIS", "SPEED_AXIS",
           "SPEED_AXIS_ANGLE"]

#: Natural-sand impact experiments of the measurements file (Beladjine 2007 are glass beads, You-Xing 2019 fits)
NATURAL_SAND_SOURCES = ("Rice1995", "Willetts1989", "Zhou2006", "Chen2018", "Rioual2020", "Gordon2009", "Gordon2021")
_MARKERS = dict(zip(NATURAL_SAND_SOURCES + ("YouXing2019",), "osD^v<>P"))
#: Conditions of the natural-sand model curves (a typical saltation impact): speed [m s-1], diameter [m]
SAND = dict(v=3.5, d=2.42e-4)
#: Conditions of the bead model curves (Beladjine et al. 2007)
BEAD = dict(v=26.0, d=6.0e-3)
#: The six panels, row by row: (quantity, natural sand?, x: "theta" impact angle or "v" impact speed)
PANELS = (("restitution", True, "theta"), ("rebound_angle", True, "theta"), ("n_ejecta", True, "v"),
          ("restitution", False, "theta"), ("n_ejecta", False, "theta"), ("ejecta_speed", False, "theta"))
#: Impact angles [degree from the horizontal] of the curves over the angle
THETA_AXIS = np.linspace(4.0, 60.0, 40)
#: Impact speeds [m s-1] of the curves over the speed, at the angle SPEED_AXIS_ANGLE [degree]
SPEED_AXIS = np.linspace(0.5, 6.0, 30)
SPEED_AXIS_ANGLE = 12.0


def fig_impact_calibration(observations: Sequence, curves: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]],
                           fitted: Mapping[str, Sequence[Sequence[tuple[float, float]]]] | None = None) -> Figure:
    """Measured impacts against the models' curves.

    Parameters
    ----------
    observations : sequence of ImpactObservation
        The measured impacts (:func:`trajdb.calibration.load_impact_observations`).
    curves : mapping label -> sequence of (x, y)
        Per model, one curve per panel of :data:`PANELS` (x: :data:`THETA_AXIS`
        or :data:`SPEED_AXIS`; y: the model's mean of the panel's quantity).
    fitted : mapping label -> sequence of sequences of (x, y), optional
        Per model and panel, the model's value at each observation it was
        fitted to (open markers).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(12.5, 7.2), layout="constrained")
    ax = fig.subplots(2, 3)
    colors = {lab: f"C{i}" for i, lab in enumerate(curves)}
    labels = {"restitution": "restitution e = V_r / V_i", "rebound_angle": "rebound angle [deg from horizontal]",
              "n_ejecta": "ejecta per impact", "ejecta_speed": "ejecta speed [m/s]"}
    for k, (a, (q, sand, xname)) in enumerate(zip(ax.ravel(), PANELS)):
        cond = SAND if sand else BEAD
        for lab, per_panel in curves.items():
            x, y = per_panel[k]
            a.plot(x, y, color=colors[lab], lw=1.3, label=lab)
            points = (fitted or {}).get(lab)
            for xo, yo in (points[k] if points else ()):
                a.plot(xo, yo, ls="none", marker="o", mfc="none", mec=colors[lab], ms=5)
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
