"""Speed of the impact models (issue 5: >= 1e6 impacts/s for Dissipation 1 + Ejection 2, vectorised).

``run()`` returns one row per measurement: the median over ``REPEATS`` timed
repetitions, after one untimed call that compiles (or loads from the numba
cache) every kernel.  The pure-Python reference of Ejection Model 2
(:meth:`EjectionSequential.eject`, one impact at a time) is timed in the same
run as the baseline, and the kernel's speed-up over it is reported as a ratio.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from trajdb.impact import (
    DissipationEnergyAngle,
    DissipationUniform,
    EjectionEquipartition,
    EjectionSequential,
    ImpactModel,
    SplashYouXing2019,
)

N_IMPACTS = 1_000_000
N_BASELINE = 20_000
REPEATS = 7
SEED = 20240501


def _impacts(n, rng):
    # Impact states typical of saltation at u* = 0.5 m/s, d = 0.5 mm (Chapter 2):
    # e0 log-uniform on [1e-8, 1e-6] J, theta0 (from the vertical) uniform on [50, 85] degree.
    return 10 ** rng.uniform(-8, -6, n), rng.uniform(50, 85, n), np.zeros(n)


def _median_time(fn, repeats=REPEATS):
    fn()  # compile / warm up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def run() -> list[dict]:
    """Benchmark rows: {"benchmark", "value", "unit", "target", "notes"}."""
    rng = np.random.default_rng(SEED)
    e0, th, ph = _impacts(N_IMPACTS, rng)
    rows = []

    # Table 5.2 setup: alpha in [0.4, 0.6], e_min = 5e-9 J, monodisperse bed.
    m12 = ImpactModel(DissipationUniform(0.4, 0.6), EjectionSequential(5e-9))
    t, res = _median_time(lambda: m12.impact(e0, th, ph, rng))
    grains = len(res) / N_IMPACTS
    rows.append({"benchmark": "impact: Dissipation 1 + Ejection 2", "value": N_IMPACTS / t, "unit": "impacts/s",
                 "target": ">= 1e6",
                 "notes": f"ImpactModel.impact on {N_IMPACTS:.0e} impacts (alpha ~ U(0.4, 0.6), e_min = 5e-9 J, "
                          f"Dirac 5e-4 m; e0 log-uniform 1e-8..1e-6 J), {grains:.2f} grains/impact, "
                          f"energies + angles + diameters; median of {REPEATS}"})

    ej = EjectionSequential(5e-9)
    e_post = 0.5 * e0
    t_kernel, _ = _median_time(lambda: ej.eject_many(e_post, rng))
    rows.append({"benchmark": "impact: Ejection 2 kernel (energies only)", "value": N_IMPACTS / t_kernel,
                 "unit": "impacts/s", "target": "",
                 "notes": f"EjectionSequential.eject_many, numba, e0_post = e0 / 2; median of {REPEATS}"})

    sub = e_post[:N_BASELINE]
    t_ref, _ = _median_time(lambda: [ej.eject(x, rng) for x in sub], repeats=3)
    rows.append({"benchmark": "impact: Ejection 2 pure-Python reference (baseline)", "value": N_BASELINE / t_ref,
                 "unit": "impacts/s", "target": "",
                 "notes": f"EjectionSequential.eject one impact at a time, {N_BASELINE} impacts; median of 3"})
    rows.append({"benchmark": "impact: Ejection 2 kernel / pure-Python reference",
                 "value": (N_IMPACTS / t_kernel) / (N_BASELINE / t_ref), "unit": "ratio", "target": "",
                 "notes": "speed-up of the vectorised kernel over the baseline, same run"})

    m21 = ImpactModel(DissipationEnergyAngle(0.4, 0.9, 1e-8, 1e-8), EjectionEquipartition(5e-9))
    t, res = _median_time(lambda: m21.impact(e0, th, ph, rng))
    rows.append({"benchmark": "impact: Dissipation 2 + Ejection 1", "value": N_IMPACTS / t, "unit": "impacts/s",
                 "target": "",
                 "notes": f"alpha0 = (0.4, 0.9), e_inf = e_sup = 1e-8 J, e_min = 5e-9 J; "
                          f"{len(res) / N_IMPACTS:.2f} grains/impact; median of {REPEATS}"})

    splash = SplashYouXing2019()
    t, res = _median_time(lambda: splash.impact(e0, th, ph, rng))
    rows.append({"benchmark": "impact: SplashYouXing2019", "value": N_IMPACTS / t, "unit": "impacts/s",
                 "target": "", "notes": f"Eqs. (1.8)-(1.12), {len(res) / N_IMPACTS:.2f} grains/impact; "
                                        f"median of {REPEATS}"})
    return rows


if __name__ == "__main__":
    for row in run():
        print(f"{row['benchmark']:55s} {row['value']:12.4g} {row['unit']:10s} {row['target']:8s} {row['notes']}")
