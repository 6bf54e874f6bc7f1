"""The DES with wind feedback AND turbulence against Algorithm 1 with both, for the same simulated time.

:func:`des_feedback_turbulent_row` (a row of ``make bench``, beside the deterministic one of
:mod:`benchmarks.bench_saltation`): the case of that row (``pipelines/feedback/quartz242.toml``, u* = 0.5 m/s,
6 s simulated) with ``turbulence.model = "langevin"``, in one fresh subprocess: Algorithm 1 with feedback and
turbulence (whose steady tau_p(z) shapes the family), a stochastic wind family built once from it
(:func:`trajdb.studies.stochastic_feedback.turbulent_family`, the default turbulent axes, M = 50 as the
validation against Algorithm 1 uses), then ``RUN_REPEATS`` seeds interleaved of Algorithm 1, the compiled DES
and its Python loop (``engine="reference"``, the same run to the bit): the ratio of the medians.

``python -m benchmarks.bench_des_turbulent`` prints the row alone.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUN_REPEATS = 3
REALISATIONS = 50

_CHILD = textwrap.dedent("""
    import json, statistics, tempfile, time
    import numpy as np
    from trajdb.setup import load_saltation_config
    from trajdb.simulate.des_feedback import simulate_des_feedback
    from trajdb.simulate.saltation import run_saltation
    from trajdb.studies.flux import ustar_sweep
    from trajdb.studies.stochastic_feedback import turbulent_family
    from trajdb.studies.turbulent_family import turbulent_des_setup
    cfg, u, over = "pipelines/feedback/quartz242.toml", 0.5, {"turbulence.model": "langevin"}
    run_saltation(cfg, seed=0, progress=False, overrides={**over, "time.t_final": 0.05, "sampling.t_start": 0.0})
    sweep = ustar_sweep(cfg, [u], overrides=over, progress=False)
    alg1, des, ref, out = [], [], [], None
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        lookup, _, _ = turbulent_family(load_saltation_config(cfg, over), u, sweep.level.values,
                                        sweep.tau_p.values[0], tmp, realisations=REALISATIONS)
        t_family = time.perf_counter() - t
        setup = turbulent_des_setup(cfg, ustar=u, family_folder=lookup.path, overrides=over)
        simulate_des_feedback(setup.replace({"des.t_final": 0.1, "des.t_transient": 0.05}), lookup,
                              np.random.default_rng(0))
        for seed in range(REPEATS):  # interleaved: the three see the same load of a shared machine
            t = time.perf_counter()
            run_saltation(cfg, seed=seed, progress=False, overrides={**over, "flow.ustar": u})
            alg1.append(time.perf_counter() - t)
            t = time.perf_counter()
            out = simulate_des_feedback(setup, lookup, np.random.default_rng(seed))
            des.append(time.perf_counter() - t)
            t = time.perf_counter()
            simulate_des_feedback(setup, lookup, np.random.default_rng(seed), engine="reference")
            ref.append(time.perf_counter() - t)
    a, b, c = statistics.median(alg1), statistics.median(des), statistics.median(ref)
    print(json.dumps({"alg1": a, "des": b, "ref": c, "speedup": a / b, "impacts": out.attrs["n_impacts"],
                      "engine": out.attrs["des_feedback_engine"], "Q_alg1": float(sweep.Q[0]), "Q_des": out.attrs["Q"],
                      "N_alg1": float(sweep.n_airborne[0]), "N_des": out.attrs["mean_N"], "family": t_family,
                      "no_impact": out.attrs["n_without_impact"]}))
""")


def des_feedback_turbulent_row() -> dict:
    code = _CHILD.replace("REPEATS", str(RUN_REPEATS)).replace("REALISATIONS", str(REALISATIONS))
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         timeout=1800)
    d = json.loads(res.stdout.strip().splitlines()[-1])
    return {"benchmark": "DES with feedback and turbulence on a stochastic wind family vs Algorithm 1 with both "
                         "(same 6 s)",
            "value": d["speedup"], "unit": "x", "target": ">= 20",
            "notes": f"quartz 242 um, u* = 0.5 m/s, turbulence.model = langevin, one core, median of {RUN_REPEATS}: "
                     f"Algorithm 1 {d['alg1']:.2f} s, DES ({d['engine']}) {d['des']:.3g} s "
                     f"({d['impacts'] / d['des']:.3g} impacts/s; its Python loop, the same run to the bit, "
                     f"{d['ref']:.2f} s); Q {d['Q_alg1']:.4g} vs {d['Q_des']:.4g} kg/m/s, mean N {d['N_alg1']:.0f} vs "
                     f"{d['N_des']:.0f} ({d['no_impact']} launches given no impact); the DES alone: its stochastic "
                     f"family (Algorithm 1's tau_p(z), M = {REALISATIONS}, default turbulent axes) built once in "
                     f"{d['family']:.1f} s"}


if __name__ == "__main__":
    print(des_feedback_turbulent_row())
