"""Measurement operators: a model's q(z) seen as each experiment of ``experiments.json`` measured it.

An :class:`Operator` is three choices an experiment made, each stated:

* **sampling**: where q(z) was observed, as *points* (optical sensors, at
  their heights), *traps* (compartments, each the mean of q over its height
  interval) or a *span* (a continuous profile, here read in the model's own
  slices inside it);
* **fit**: ordinary (unweighted) least squares of ln q on z over the
  sampled heights, q = q0 exp(-z / zq), as every set here was fitted (Martin &
  Kok's fit weights ln q by its uncertainty, which with one relative
  uncertainty for every sensor is the unweighted fit);
* **Q**: how the total flux was formed, ``"fit"`` (q0 zq, the fitted
  exponential over all heights) or ``"trap_sum"`` (the traps' catch over the
  span plus the fitted exponential below and above it).

A model profile is given as the centres ``z`` [m] of equal slices from the bed
and the mean q [kg m-2 s-1] in each (the ``mass_flux`` of an Algorithm 1
run); the operator reads it as the instrument would (:func:`observe`),
then fits and integrates it (:func:`apply_operator`).  A span or sensor
outside the model's slices, or fewer than three heights with flux, is a
one-line ``ValueError``.  :data:`OPERATORS` holds one operator per data set,
each citing its set and saying what is assumed; :data:`CREYSSELS_SPANS` the
alternative spans for the tunnel's sensitivity and :data:`SENSITIVITY` the
other readings reported beside each assumed operator.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ["Operator", "OperatorResult", "OPERATORS", "CREYSSELS_SPANS", "SENSITIVITY", "observe", "sampling_top",
           "fit_exponential", "apply_operator", "operator_for"]

MIN_HEIGHTS = 3


@dataclass(frozen=True)
class Operator:
    """How one experiment sampled q(z), fitted it and formed Q.

    Attributes
    ----------
    name : str
        Short name of the operator (``"Creyssels2009 0-2 cm"``).
    dataset : str
        Label of the data set it stands for (:attr:`trajdb.measurements.FluxDataset.label`).
    sampling : {"points", "traps", "span"}
    heights : tuple of float [m]
        Sensor heights (points), trap edges from the lowest up (traps,
        contiguous), or the span's bottom and top (span).
    Q_method : {"fit", "trap_sum"}
    source : str
        Where the sampling and the fit come from.
    assumption : str
        What is assumed where the file does not say, for the tables.
    """

    name: str
    dataset: str
    sampling: str
    heights: tuple
    Q_method: str
    source: str
    assumption: str

    @property
    def span(self) -> tuple[float, float]:
        """Lowest and highest height the instrument sees [m]."""
        return float(min(self.heights)), float(max(self.heights))

    @property
    def span_text(self) -> str:
        lo, hi = self.span
        return f"{lo * 100:g}-{hi * 100:g} cm ({self.sampling})"


@dataclass(frozen=True)
class OperatorResult:
    """The operator's view of one profile: the heights and fluxes it saw, the fit and its Q.

    ``zq`` [m], ``q0`` [kg m-2 s-1], ``Q`` [kg m-1 s-1], ``n`` heights used,
    ``zq_se`` [m] the standard error of zq from the scatter of ln q about the
    fit (the model's sampling noise as the instrument sees it; 0 for an
    exact exponential).
    """

    z: np.ndarray
    q: np.ndarray
    q0: float
    zq: float
    Q: float
    n: int
    zq_se: float = float("nan")


def _slices(z):
    z = np.asarray(z, float)
    if z.ndim != 1 or z.size < 2:
        raise ValueError("model profile: need the centres of at least two slices")
    dz = float(z[1] - z[0])
    if not dz > 0 or not np.allclose(np.diff(z), dz, rtol=1e-6, atol=0.0):
        raise ValueError("model profile: slices must be equal and increasing")
    return z, dz


def _cell_means(z, q, lo, hi):
    """Mean of the piecewise-constant q over [lo, hi] (each slice's share weighted by its overlap)."""
    z, dz = _slices(z)
    bot, top = z - dz / 2, z + dz / 2
    ov = np.clip(np.minimum(top[None, :], hi[:, None]) - np.maximum(bot[None, :], lo[:, None]), 0.0, None)
    return ov @ q / (hi - lo)


def observe(op: Operator, z, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The heights [m], fluxes [kg m-2 s-1] and interval widths [m] the instrument sees of a model profile.

    Points: q at each sensor height, log-linear between slice centres (exact
    for an exponential); traps: the mean of q over each trap; span: the
    model's slices whose centres lie inside it, at their centres.  Widths
    are the traps' heights (0 for points, the slice width for a span).  A
    trap edge inside a slice takes the slice's share by overlap (exact where
    the edges fall on slice edges; otherwise good to the slice's curvature).
    """
    z, dz = _slices(z)
    q = np.nan_to_num(np.asarray(q, float))
    if q.shape != z.shape:
        raise ValueError(f"model profile: q has {q.size} values for {z.size} heights")
    lo, hi = op.span
    bottom, top = (z[0], z[-1]) if op.sampling == "points" else (z[0] - dz / 2, z[-1] + dz / 2)
    if lo < bottom - 1e-12 or hi > top + 1e-12:
        raise ValueError(f"{op.name}: its heights {op.span_text} lie outside the model's "
                         f"{bottom * 100:g}-{top * 100:g} cm (sample the run higher: sampling.z_max)")
    if op.sampling == "points":
        h = np.asarray(op.heights, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            lq = np.interp(h, z, np.log(q))
        return h, np.exp(lq), np.zeros_like(h)
    if op.sampling == "traps":
        e = np.asarray(op.heights, float)
        if np.any(np.diff(e) <= 0):
            raise ValueError(f"{op.name}: trap edges must increase")
        if np.min(np.diff(e)) < dz:
            raise ValueError(f"{op.name}: traps of {np.min(np.diff(e)) * 100:g} cm are finer than the model's "
                             f"{dz * 100:g} cm slices")
        return 0.5 * (e[1:] + e[:-1]), _cell_means(z, q, e[:-1], e[1:]), np.diff(e)
    if op.sampling == "span":
        inside = (z >= lo) & (z <= hi)
        if inside.sum() < MIN_HEIGHTS:
            raise ValueError(f"{op.name}: the span {op.span_text} holds {int(inside.sum())} of the model's "
                             f"{dz * 100:g} cm slices, at least {MIN_HEIGHTS} are needed (sample finer slices)")
        return z[inside], q[inside], np.full(int(inside.sum()), dz)
    raise ValueError(f"{op.name}: sampling {op.sampling!r} is not one of points, traps, span")


def _fit(z, q, name):
    z = np.asarray(z, float)
    q = np.asarray(q, float)
    ok = np.isfinite(q) & (q > 0)
    if ok.sum() < MIN_HEIGHTS:
        raise ValueError(f"{name}: {int(ok.sum())} heights with flux, at least {MIN_HEIGHTS} are needed for a fit")
    x, y = z[ok], np.log(q[ok])
    slope, icpt = np.polyfit(x, y, 1)
    ssr = float(np.sum((y - (icpt + slope * x)) ** 2))
    se = float(np.sqrt(ssr / (x.size - 2) / np.sum((x - x.mean()) ** 2)))
    zq = float(-1.0 / slope) if slope < 0 else float("nan")
    return float(np.exp(icpt)), zq, int(ok.sum()), se * zq * zq


def fit_exponential(z, q, name: str = "fit") -> tuple[float, float, int]:
    """q0 [same units as q] and zq [m] of q = q0 exp(-z / zq): ordinary least squares of ln q on z.

    Heights with q <= 0 (no grain seen) are left out; fewer than three left is
    a ``ValueError``.  zq is NaN when ln q does not fall with z.  Returns
    (q0, zq, heights used).
    """
    return _fit(z, q, name)[:3]


def apply_operator(op: Operator, z, q) -> OperatorResult:
    """Observe a model profile as ``op`` does, fit it and form Q (see the module docstring)."""
    h, qh, w = observe(op, z, q)
    q0, zq, n, se = _fit(h, qh, op.name)
    if op.Q_method == "fit":
        Q = q0 * zq
    elif op.Q_method == "trap_sum":
        lo, hi = float(np.min(h - w / 2)), float(np.max(h + w / 2))  # what the traps (or slices) cover
        Q = float(np.sum(qh * w))
        if np.isfinite(zq):
            Q += q0 * zq * (-np.expm1(-lo / zq) + np.exp(-hi / zq))
    else:
        raise ValueError(f"{op.name}: Q_method {op.Q_method!r} is not one of fit, trap_sum")
    return OperatorResult(z=h, q=qh, q0=q0, zq=zq, Q=float(Q), n=n, zq_se=se)


_CM = 0.01
_MK_SOURCE = ("Martin & Kok 2017 (Sci. Adv., PMC5462498): Wenglor optical counters on a vertical mast, 30-min "
              "profiles fitted as ln q on z (raleighmartin/AeolianFieldworkAnalysis qz_profilefit.m), Q = q0 zq")
_MK_ASSUMED = ("sensor heights are not in experiments.json (they vary from window to window); assumed "
               "6 point sensors log-spaced over 2.5-29 cm; Q = q0 zq")


def _mk(site: str) -> Operator:
    return Operator(name=f"MartinKok2017 {site}", dataset=f"MartinKok2017 {site}", sampling="points",
                    heights=tuple(float(h) for h in np.geomspace(2.5 * _CM, 29 * _CM, 6)), Q_method="fit",
                    source=_MK_SOURCE, assumption=_MK_ASSUMED)


#: One operator per data set with a flux profile or zq (keys: the set's label).
OPERATORS: dict[str, Operator] = {
    "Creyssels2009": Operator(
        name="Creyssels2009 0-2 cm", dataset="Creyssels2009", sampling="span", heights=(0.0, 2 * _CM),
        Q_method="fit",
        source="Creyssels et al. 2009 (JFM 625): the tunnel's flux profile near the bed, exponential fit "
               "zq = 40 +/- 2 d, independent of u* (experiments.json, saltation_heights)",
        assumption="span 0-2 cm assumed: the file records only 'exponential fit'; two measured zq (9.7 mm) is "
                   "where a near-bed tunnel profile is resolved; continuous profile read in the model's slices; "
                   "Q = q0 zq (the fitted profile integrated); see the 0-1 / 0-3 cm sensitivity"),
    "Ho2011": Operator(
        name="Ho2011 0-2 cm", dataset="Ho2011", sampling="span", heights=(0.0, 2 * _CM), Q_method="fit",
        source="Ho et al. 2011 (PRL 106): tunnel flux profile near the bed, zq = 50 d (experiments.json, "
               "saltation_heights)",
        assumption="span 0-2 cm assumed as for Creyssels 2009; Q = q0 zq"),
    "Namikas2003": Operator(
        name="Namikas2003 0.5-33 cm", dataset="Namikas2003", sampling="span", heights=(0.5 * _CM, 33 * _CM),
        Q_method="trap_sum",
        source="Namikas 2003 (Sedimentology): vertical trap profiles 0.5-33 cm on a beach; exponential fit "
               "zq = 0.049 m by Martin & Kok",
        assumption="trap compartments not in experiments.json: the span is read in the model's slices; Q = catch "
                   "over the span plus the fitted exponential below and above"),
    "Greeley1996": Operator(
        name="Greeley1996 traps 0.5-44.5 cm", dataset="Greeley1996", sampling="traps",
        heights=tuple(float(e) for e in np.arange(0.5, 44.6, 2.0) * _CM), Q_method="trap_sum",
        source="Greeley et al. 1996: trap profiles, digitised at 1.4-44 cm every 2 cm (experiments.json 'profiles'); "
               "exponential fit zq = 0.050 m by Martin & Kok",
        assumption="22 contiguous 2-cm compartments centred at 1.5-43.5 cm (the digitised heights); Q = catch plus "
                   "the fitted exponential below 0.5 cm and above 44.5 cm"),
    **{f"MartinKok2017 {s}": _mk(s) for s in ("Jericoacoara", "RanchoGuadalupe", "Oceano")},
}

#: The Creyssels tunnel read over other spans (the sensitivity to the assumed 0-2 cm).
CREYSSELS_SPANS: tuple[Operator, ...] = tuple(
    replace(OPERATORS["Creyssels2009"], name=f"Creyssels2009 0-{top:g} cm", heights=(0.0, top * _CM),
            assumption=OPERATORS["Creyssels2009"].assumption if top == 2.0 else
            f"sensitivity: span 0-{top:g} cm in place of the assumed 0-2 cm; otherwise as Creyssels2009 0-2 cm")
    for top in (1.0, 2.0, 3.0))

#: Other readings of a set, to show what the assumed operator decides: other tunnel spans, and the field
#: masts read as a continuous profile over their span instead of at six sensors.
SENSITIVITY: dict[str, tuple[Operator, ...]] = {
    "Creyssels2009": tuple(o for o in CREYSSELS_SPANS if o.span != OPERATORS["Creyssels2009"].span),
    **{k: (replace(op, name=f"{k} span 2.5-29 cm", sampling="span",
                   assumption="sensitivity: the mast's span read in the model's slices instead of 6 sensors"),)
       for k, op in OPERATORS.items() if k.startswith("MartinKok2017")},
}


def sampling_top(step: float = 0.1) -> float:
    """The height [m] a run must sample q(z) to for every operator: the highest top, rounded up to ``step``."""
    top = max(op.span[1] for op in OPERATORS.values())
    return float(np.ceil(top / step - 1e-9) * step)


def operator_for(label: str) -> Operator | None:
    """The operator of the data set ``label``, or None where the set has no profile operator."""
    return OPERATORS.get(label)
