"""The impact-threshold protocol, in one place: the verdicts, the steps that move a bracket, and the u*_0 fit.

Every threshold study composes these steps; none has a bracket, a bisection or a fit of its own.  A search is
a :class:`Search`: it runs Algorithm 1 at u* = x * ``scale`` for coordinates x (``scale`` 1: x is u* itself;
``scale`` u*_ft: x is u* / u*_ft) through the caller's runner, judges each run by the caller's verdict and
keeps every run as (u*, summary, sustains, capped, steady).  The steps move a bracket [lo, hi] whose lo does
not sustain saltation and whose hi does:

* :func:`raise_top`: while hi does not sustain it, one rung up (lo = hi, hi = ``up(hi)``) up to ``top``;
* :func:`lower_bottom`: while lo sustains it, one rung down (hi = lo, lo = ``down(lo)``) down to ``bottom``;
* :func:`geometric_middle`: one run at sqrt(lo hi);
* :func:`bisect`: arithmetic bisection until hi - lo <= tol;
* :func:`cut`: ``k`` points log-evenly inside the bracket per round until hi / lo <= ratio;
* :func:`widen_fit` and :func:`fit_u0`: u*_0 of N = c (u*^2 - u*_0^2) by least squares (it does not use n_min),
  over the points the caller picks (:func:`steady_fit_points`: the steady runs near the bracket's top).

The verdicts: :func:`sustains` (steady with >= n_min airborne: the Earth studies) and :func:`sustains_saltation`
(the airborne count not decaying over the window, or stopped at the particle cap: the planets).

How the studies compose them (each keeps its numbers to the bit):

=========================================  ==================  ==================================================
study                                       verdict             steps (coordinate)
=========================================  ==================  ==================================================
flux.impact_threshold                       sustains            lo and hi; raise_top (x ``expand``) unless lo
(thresholds.diameter_threshold, feedback)                       sustains; bisect to tol (u*)
planets.impact_ladder                       sustains_saltation  start; lower_bottom (x step) or raise_top
                                                                (/ step); geometric_middle; bisect (optional);
                                                                widen_fit; fit_u0 of steady_fit_points (u*/u*_ft)
planet_flux.impact_threshold_scan           sustains_saltation  lo and hi; raise_top (x 1.5); cut (u*)
=========================================  ==================  ==================================================
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = ["Search", "sustains", "sustains_saltation", "raise_top", "lower_bottom", "geometric_middle", "bisect",
           "cut", "fit_u0", "steady_fit_points", "widen_fit", "FIT_REACH", "FIT_SPAN"]

#: The u*_0 fit of the ladder takes the steady runs up to FIT_REACH times the bracket's upper end (N = c (u*^2 -
#: u*_0^2) holds near the threshold, not over a factor 10 in u*), spanning at least FIT_SPAN in u* (more runs
#: are made if not).
FIT_REACH, FIT_SPAN = 2.0, 1.25


def sustains(summary: Mapping[str, Any], n_min: float) -> bool:
    """Whether the run of ``summary`` (:func:`trajdb.studies.flux.run_summary`) sustains saltation: steady,
    >= ``n_min`` airborne."""
    return bool(summary["steady_state"] == 1 and summary["n_airborne"] >= n_min)


def sustains_saltation(s: Mapping[str, Any], n_min: float) -> tuple[bool, bool, bool]:
    """(sustains, capped, steady) of a :func:`trajdb.studies.flux.run_once` summary: a run stopped by the
    particle cap sustains saltation (not steady); else it sustains it when the mean airborne count of the second
    half of its statistics window is >= n_min and >= (1 - tolerance) times the first half's, and it is steady
    when the halves are within the tolerance too."""
    if str(s.get("stop_reason", "")) == "particle_cap":
        return True, True, False
    n1, n2, tol = s["n_first"], s["n_second"], s["tolerance"]
    ok = bool(n2 >= n_min and n2 >= (1.0 - tol) * n1)
    return ok, False, bool(ok and abs(n2 - n1) <= tol * max(n1, n2))


class Search:
    """The runs of one threshold search (see the module docstring).

    ``run``: a list of u* [m s-1] -> their run summaries, in order (one call a step: a caller may run them in
    parallel); ``verdict``: a summary -> sustains (a bool) or (sustains, capped, steady); ``scale``: u* of
    coordinate 1.
    """

    def __init__(self, run: Callable[[list[float]], Sequence[Mapping[str, Any]]],
                 verdict: Callable[[Mapping[str, Any]], Any], scale: float = 1.0):
        self.run, self.verdict, self.scale = run, verdict, scale
        self.runs: list[tuple[float, Any, bool, bool, bool]] = []

    def test(self, *xs: float) -> list[bool]:
        """Run u* = x * scale for each of ``xs`` (one call of ``run``); whether each sustains saltation."""
        us = [x * self.scale for x in xs]
        out = []
        for u, s in zip(us, self.run(us)):
            v = self.verdict(s)
            ok, capped, steady = v if isinstance(v, tuple) else (bool(v), False, bool(v))
            self.runs.append((u, s, ok, capped, steady))
            out.append(ok)
        return out


def raise_top(search: Search, lo, hi: float, v_hi: bool, *, up: Callable[[float], float],
              top: float) -> tuple[Any, float, bool]:
    """While ``hi`` does not sustain saltation and ``up(hi) <= top``: lo = hi, hi = up(hi), run hi.
    Returns (lo, hi, whether hi sustains)."""
    while not v_hi and up(hi) <= top:
        lo, hi = hi, up(hi)
        (v_hi,) = search.test(hi)
    return lo, hi, v_hi


def lower_bottom(search: Search, lo: float, hi, v_lo: bool, *, down: Callable[[float], float],
                 bottom: float) -> tuple[float, Any, bool]:
    """While ``lo`` sustains saltation and ``down(lo) >= bottom``: hi = lo, lo = down(lo), run lo.
    Returns (lo, hi, whether lo sustains)."""
    while v_lo and down(lo) >= bottom:
        lo, hi = down(lo), lo
        (v_lo,) = search.test(lo)
    return lo, hi, v_lo


def geometric_middle(search: Search, lo: float, hi: float) -> tuple[float, float]:
    """One run at sqrt(lo hi); the half of the bracket that holds the threshold."""
    mid = math.sqrt(lo * hi)
    (ok,) = search.test(mid)
    return (lo, mid) if ok else (mid, hi)


def bisect(search: Search, lo: float, hi: float, tol: float) -> tuple[float, float]:
    """Arithmetic bisection of [lo, hi] until hi - lo <= ``tol``."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        (ok,) = search.test(mid)
        lo, hi = (lo, mid) if ok else (mid, hi)
    return lo, hi


def cut(search: Search, lo: float, hi: float, *, ratio: float, k: int) -> tuple[float, float]:
    """``k`` runs log-evenly inside [lo, hi] per round (one call of the runner) until hi / lo <= ``ratio``; the
    new bracket is the lowest sustaining point and the point below it."""
    while hi / lo > ratio:
        xs = [lo * (hi / lo) ** ((j + 1) / (k + 1)) for j in range(k)]
        v = search.test(*xs)
        first = next((j for j, ok in enumerate(v) if ok), None)
        if first is None:
            lo = xs[-1]
        else:
            hi, lo = xs[first], (xs[first - 1] if first > 0 else lo)
    return lo, hi


def fit_u0(points: Sequence[tuple[float, float]]) -> float:
    """u*_0 of N = c (u*^2 - u*_0^2), least squares over the (u*, N) ``points`` (nan with fewer than two u*)."""
    pts = list(points)
    if len({u for u, _ in pts}) < 2:
        return math.nan
    u2, n = np.array(pts, float).T
    u2 = u2 ** 2
    c, b = np.polyfit(u2, n, 1)  # n = c u^2 + b, b = -c u0^2
    return math.sqrt(-b / c) if c > 0 and b < 0 else math.nan


def steady_fit_points(search: Search, u_hi: float, reach: float = FIT_REACH) -> list[float]:
    """The u* of the steady runs up to ``reach`` times ``u_hi`` (the bracket's top [m s-1]), sorted; none while
    there is no bracket (``u_hi`` NaN)."""
    if not np.isfinite(u_hi):
        return []
    return sorted({u for u, s, ok, capped, steady in search.runs if steady and u <= reach * u_hi * (1 + 1e-9)})


def widen_fit(search: Search, hi: float, *, step: float, x_max: float, reach: float = FIT_REACH,
              span: float = FIT_SPAN) -> None:
    """Up to two more runs above the bracket's top ``hi`` (at hi / sqrt(step)^k, k = 1, 2: between a ladder's
    rungs, not above ``x_max``) while the steady points of :func:`steady_fit_points` span less than ``span``
    in u*; a u* within 1 % of one already run is not run again."""
    for k in (1, 2):
        pts = steady_fit_points(search, hi * search.scale, reach)
        if (pts and max(pts) / min(pts) >= span) or hi / math.sqrt(step) ** k > x_max:
            break
        f = hi / math.sqrt(step) ** k
        if all(abs(u / (f * search.scale) - 1) > 0.01 for u, *_ in search.runs):
            search.test(f)
