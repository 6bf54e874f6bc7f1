"""Speed of Algorithm 1 (issue 7, item 6: >= 5e6 particle-steps/s on one core).

``run()`` returns rows {"benchmark", "value", "unit", "target", "notes"}:

* the predictor/impact kernel alone (:func:`trajdb.simulate.saltation._advance`,
  serial numba, so one core), on ``N_KERNEL`` airborne grains, the median of
  ``REPEATS`` timed steps after a warm-up call;
* the whole Table 5.1 run (input, predictor, impact model, corrector,
  records, samples) in a fresh subprocess: median wall time of
  ``RUN_REPEATS`` runs, its effective particle-steps/s, and the peak
  resident memory of that whole process, interpreter, numpy, xarray and numba
  included (``VmHWM`` of ``/proc/self/status``; ru_maxrss would carry the
  parent's peak over fork + exec on Linux);
* with feedback: the DES on an Algorithm 1-shaped family against Algorithm 1
  (:func:`des_feedback_row`; with turbulence on both: :mod:`benchmarks.bench_des_turbulent`), and a new case end
  to end, ``trajdb des`` with an
  empty family cache against ``trajdb saltation`` (:func:`end_to_end_rows`;
  alone: ``python -m benchmarks.bench_saltation end_to_end``), and the same with turbulence on one
  Creyssels case (:func:`turbulent_end_to_end_row`; alone: ``... end_to_end_turbulent``).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
N_KERNEL = 200_000
REPEATS = 7
RUN_REPEATS = 3
SEED = 7


def _kernel_rate(feedback: bool = False) -> tuple[float, float]:
    from trajdb.setup import load_saltation_config
    from trajdb.simulate.saltation import kernels as s
    from trajdb.simulate.saltation import SaltationSimulation

    cfg = load_saltation_config(ROOT / "pipelines" / "table51.toml",
                                {"initial.n0": 0, "entrainment.P": 0.0,
                                 "flow.feedback": "kok2009" if feedback else "none"})
    sim = SaltationSimulation(cfg, np.random.default_rng(SEED))
    rng = np.random.default_rng(SEED)
    n = N_KERNEL
    # airborne grains typical of the saltation layer: z in (1 mm, 20 cm), speeds of a few m/s
    R = sim._rows(rng.uniform(0, 0.05, n), rng.uniform(0, 0.05, n), rng.uniform(1e-3, 0.2, n),
                  rng.uniform(0.0, 4.0, n), rng.normal(0.0, 0.3, n), rng.uniform(-2.0, 2.0, n),
                  np.full(n, 5e-4), 1.0, -1.0, 0.0)
    imp = np.empty((n, s.NIMP))
    p = sim._p
    args = (cfg.time.dt, 0.0, *p, cfg.box.lx, cfg.box.ly, cfg.box.lz, imp, sim.lev, sim.flux, cfg.physics.rho_sand)
    s.advance(R.copy(), n, *args)  # compile / load from cache
    times, landed = [], 0
    for _ in range(REPEATS):
        S = R.copy()
        t = time.perf_counter()
        _, nimp, _ = s.advance(S, n, *args)
        times.append(time.perf_counter() - t)
        landed = nimp
    return n / statistics.median(times), landed / n


_CHILD = textwrap.dedent("""
    import json, resource, time, statistics
    from trajdb.simulate.saltation import run_saltation
    run_saltation("pipelines/table51.toml", seed=0, progress=False, overrides={"time.t_final": 0.05,
                  "sampling.t_start": 0.0})  # compile / load the kernels
    walls, rates, info = [], [], {}
    for seed in range(REPEATS):
        t = time.perf_counter()
        ds = run_saltation("pipelines/table51.toml", seed=seed, progress=False)
        w = time.perf_counter() - t
        walls.append(w)
        rates.append(ds.attrs["particle_steps"] / ds.attrs["wall_time_s"])
        info = {"Q": ds.attrs["Q"], "h": ds.attrs["saltation_height"], "steady": ds.attrs["steady_state"]}
    print(json.dumps({"wall": statistics.median(walls), "rate": statistics.median(rates),
                      "maxrss_kib": int([l for l in open("/proc/self/status")
                                         if l.startswith("VmHWM")][0].split()[1]), **info}))
""")


_FEEDBACK_CHILD = textwrap.dedent("""
    import json, time, statistics
    from trajdb.simulate.saltation import run_saltation
    cfg = "pipelines/feedback/quartz242.toml"
    run_saltation(cfg, seed=0, progress=False, overrides={"time.t_final": 0.05, "sampling.t_start": 0.0})
    walls, rates, info = [], [], {}
    for seed in range(REPEATS):
        t = time.perf_counter()
        ds = run_saltation(cfg, seed=seed, progress=False, overrides={"flow.ustar": 0.7})
        walls.append(time.perf_counter() - t)
        rates.append(ds.attrs["particle_steps"] / ds.attrs["wall_time_s"])
        n = ds.n_airborne.values
        info = {"Q": ds.attrs["Q"], "steady": ds.attrs["steady_state"], "n": float(n[len(n) // 2:].mean()),
                "ustar_s": ds.attrs["ustar_surface"]}
    print(json.dumps({"wall": statistics.median(walls), "rate": statistics.median(rates), **info}))
""")


_DES_FEEDBACK_CHILD = textwrap.dedent("""
    import json, statistics, tempfile, time
    import numpy as np
    from trajdb.family import FamilyLookup
    from trajdb.simulate.des_feedback import simulate_des_feedback
    from trajdb.simulate.saltation import run_saltation
    from trajdb.studies.flux import ustar_sweep
    from trajdb.studies.lookup_feedback import _ensure_family, des_setup_from_saltation
    from trajdb.setup import load_saltation_config
    cfg = "pipelines/feedback/quartz242.toml"
    run_saltation(cfg, seed=0, progress=False, overrides={"time.t_final": 0.05, "sampling.t_start": 0.0})
    sweep = ustar_sweep(cfg, [0.5], progress=False)
    alg1, des, ref, out = [], [], [], None
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        folder = _ensure_family(sweep, 0, load_saltation_config(cfg), __import__("pathlib").Path(tmp) / "f", True)
        t_family = time.perf_counter() - t
        model = FamilyLookup(folder)
        setup = des_setup_from_saltation(cfg, ustar=0.5, family_folder=folder)
        simulate_des_feedback(setup.replace({"des.t_final": 0.1, "des.t_transient": 0.05}), model,
                              np.random.default_rng(0))
        for seed in range(REPEATS):  # interleaved: the three see the same load of a shared machine
            t = time.perf_counter()
            run_saltation(cfg, seed=seed, progress=False, overrides={"flow.ustar": 0.5})
            alg1.append(time.perf_counter() - t)
            t = time.perf_counter()
            out = simulate_des_feedback(setup, model, np.random.default_rng(seed))
            des.append(time.perf_counter() - t)
            t = time.perf_counter()
            simulate_des_feedback(setup, model, np.random.default_rng(seed), engine="reference")
            ref.append(time.perf_counter() - t)
    a, b, c = statistics.median(alg1), statistics.median(des), statistics.median(ref)
    print(json.dumps({"alg1": a, "des": b, "ref": c, "speedup": a / b, "impacts": out.attrs["n_impacts"],
                      "engine": out.attrs["des_feedback_engine"], "Q_alg1": float(sweep.Q[0]), "Q_des": out.attrs["Q"],
                      "N_alg1": float(sweep.n_airborne[0]), "N_des": out.attrs["mean_N"], "family": t_family}))
""")


_CALIBRATED_CHILD = textwrap.dedent("""
    import json, statistics, time
    from trajdb.simulate.saltation import run_saltation
    cfg = "pipelines/calibrated/creyssels242_qonly.toml"
    run_saltation(cfg, seed=0, progress=False, overrides={"time.t_final": 0.05, "sampling.t_start": 0.0})
    walls, Q = [], []
    for seed in range(REPEATS):
        t = time.perf_counter()
        ds = run_saltation(cfg, seed=seed, progress=False, overrides={"flow.ustar": 0.49282})
        walls.append(time.perf_counter() - t)
        Q.append(ds.attrs["Q_total"])
    print(json.dumps({"wall": statistics.median(walls), "Q": statistics.median(Q)}))
""")


def _child(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code.replace("REPEATS", str(RUN_REPEATS))], cwd=ROOT,
                         capture_output=True, text=True, check=True, timeout=1200)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _table51_run() -> dict:
    code = _CHILD.replace("REPEATS", str(RUN_REPEATS))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         timeout=1200)
    return json.loads(out.stdout.strip().splitlines()[-1])


def des_feedback_row() -> dict:
    """The row "DES with feedback vs Algorithm 1 with feedback" alone (one subprocess: Algorithm 1, the family
    built once, the compiled DES and its Python loop, ``engine="reference"``, the same seeds)."""
    d = _child(_DES_FEEDBACK_CHILD)
    return {"benchmark": "DES with feedback on a wind family vs Algorithm 1 with feedback (same 6 s)",
            "value": d["speedup"], "unit": "x", "target": ">= 20",
            "notes": f"quartz 242 um, u* = 0.5 m/s, one core, median of {RUN_REPEATS}: Algorithm 1 {d['alg1']:.2f} s, "
                     f"DES ({d['engine']}) {d['des']:.3g} s ({d['impacts'] / d['des']:.3g} impacts/s; its Python loop, "
                     f"the same run to the bit, {d['ref']:.2f} s); Q {d['Q_alg1']:.4g} vs {d['Q_des']:.4g} kg/m/s, "
                     f"mean N {d['N_alg1']:.0f} vs {d['N_des']:.0f}; the DES alone, its family not counted: an "
                     f"Algorithm 1-shaped family (the steady tau_p(z) of the Algorithm 1 run, "
                     f"lookup_feedback.FAMILY_AXES, 11 states) built once in {d['family']:.1f} s. A new case end to end "
                     f"(the family's shape iterated on the DES, no Algorithm 1): the rows below"}


#: The cases of the end-to-end rows: (preset, u* [m s-1]).
END_TO_END_CASES = (("pipelines/feedback/quartz242.toml", 0.4), ("pipelines/feedback/quartz242.toml", 0.5),
                    ("pipelines/feedback/quartz242.toml", 0.7), ("pipelines/feedback/quartz500.toml", 0.6))

_SUMMARY_CHILD = textwrap.dedent("""
    import json, sys
    import xarray as xr
    with xr.open_dataset(sys.argv[1]) as ds:
        a = ds.attrs
        if "Q_total" in a:  # Algorithm 1: the sweep's summary (trajdb.studies.flux.run_summary)
            win = ds.time.values >= float(sys.argv[2])
            print(json.dumps({"Q": float(a["Q_total"]), "N": float(ds.n_airborne.values[win].mean()),
                              "ustar_s": float(a["ustar_surface"])}))
        else:
            print(json.dumps({"Q": float(a["Q"]), "N": float(a["mean_N"]), "ustar_s": float(a["ustar_surface"]),
                              "iterations": int(a["shape_iterations"]), "converged": int(a["shape_converged"]),
                              "wall_family": float(a["wall_family_s"]), "no_impact": int(a["n_without_impact"]),
                              "engine": a.get("des_feedback_engine", "")}))
""")


def _timed_cli(args, env) -> tuple[float, float]:
    """Wall and CPU (user + system, the child's) seconds of ``python -m trajdb.cli ARGS`` in a fresh process."""
    import os
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "trajdb.cli", *args], cwd=ROOT, env={**os.environ, **env},
                   capture_output=True, text=True, check=True, timeout=1200)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _summary(path, t_start) -> dict:
    out = subprocess.run([sys.executable, "-c", _SUMMARY_CHILD, str(path), str(t_start)], cwd=ROOT,
                         capture_output=True, text=True, check=True, timeout=600)
    return json.loads(out.stdout.strip().splitlines()[-1])


def end_to_end_case(config: str, ustar: float, repeats: int = RUN_REPEATS, tmp=None) -> dict:
    """A new case (preset, u*) end to end, ``repeats`` times interleaved: ``trajdb des --config P --set
    flow.ustar=U`` (each time in a fresh process with an empty family cache, ``TRAJDB_CACHE_DIR`` a new folder:
    the family's shape iterated on the DES, its families built, the DES run) against ``trajdb saltation`` of the
    same preset and u* (the same simulated time), seeds 0, 1, ...; medians of the wall and CPU times, means of Q
    and mean N over the seeds."""
    import tempfile

    from trajdb.setup import load_saltation_config

    t_start = load_saltation_config(ROOT / config).sampling.t_start
    rows = {"des": [], "alg1": []}
    with tempfile.TemporaryDirectory(dir=tmp) as work:
        work = Path(work)
        for k in range(repeats):
            cache = work / f"cache{k}"
            common = ["--config", config, "--set", f"flow.ustar={ustar:g}", "--seed", str(k)]
            for path, cmd in (("des", "des"), ("alg1", "saltation")):
                out = work / f"{path}{k}.nc"
                wall, cpu = _timed_cli([cmd, *common, "--out", str(out), "--quiet"], {"TRAJDB_CACHE_DIR": str(cache)})
                rows[path].append({"wall": wall, "cpu": cpu, **_summary(out, t_start)})
    res = {"config": config, "ustar": ustar, "repeats": repeats}
    for path, rs in rows.items():
        for key in ("wall", "cpu"):
            res[f"{key}_{path}"] = statistics.median(r[key] for r in rs)
        for key in ("Q", "N"):
            res[f"{key}_{path}"] = statistics.fmean(r[key] for r in rs)
    res["iterations"] = [r["iterations"] for r in rows["des"]]
    res["converged"] = [r["converged"] for r in rows["des"]]
    res["wall_family"] = statistics.median(r["wall_family"] for r in rows["des"])
    res["no_impact"] = sum(r["no_impact"] for r in rows["des"])
    res["engine"] = rows["des"][0]["engine"]
    return res


def end_to_end_rows(cases=END_TO_END_CASES, repeats: int = RUN_REPEATS) -> list[dict]:
    """The rows "a new case end to end on the fast path vs one Algorithm 1 run" (:func:`end_to_end_case`), after
    one short run of each command (the compiled kernels loaded from numba's cache, as in any later process)."""
    import tempfile

    with tempfile.TemporaryDirectory() as warm:  # compile / load the kernels once, outside the timings
        for cmd in ("des", "saltation"):
            _timed_cli([cmd, "--config", cases[0][0], "--set", "time.t_final=0.4", "--set", "sampling.t_start=0.2",
                        "--quiet"], {"TRAJDB_CACHE_DIR": warm})
    rows = []
    for config, ustar in cases:
        r = end_to_end_case(config, ustar, repeats)
        name = Path(config).stem
        rows.append({
            "benchmark": f"a new case end to end: trajdb des vs trajdb saltation, {name} u* = {ustar:g} m/s (wall)",
            "value": r["wall_des"] / r["wall_alg1"], "unit": "x", "target": "< 1",
            "notes": f"fresh processes, median of {repeats} (seeds 0-{repeats - 1}), interleaved; empty family cache "
                     f"(TRAJDB_CACHE_DIR a new folder each time: the family's shape iterated on the DES, no "
                     f"Algorithm 1; the lookup cache is not used on this path, the families' tables are packed in "
                     f"memory), numba's kernel cache warm; the same simulated time. Wall {r['wall_des']:.2f} s vs "
                     f"{r['wall_alg1']:.2f} s, CPU {r['cpu_des']:.2f} s vs {r['cpu_alg1']:.2f} s (ratio "
                     f"{r['cpu_des'] / r['cpu_alg1']:.2f}); family {r['wall_family']:.2f} s, shape iterations "
                     f"{r['iterations']} (converged {r['converged']}); mean over seeds Q {r['Q_des']:.4g} vs "
                     f"{r['Q_alg1']:.4g} kg/m/s ({r['Q_des'] / r['Q_alg1']:.3f}), mean N {r['N_des']:.0f} vs "
                     f"{r['N_alg1']:.0f} ({r['N_des'] / r['N_alg1']:.3f})"})
    return rows


#: The case of the end-to-end row with turbulence: (preset, u* [m s-1]), one Creyssels u*, and its repeats.
TURBULENT_END_TO_END_CASE = ("pipelines/calibrated/creyssels242.toml", 0.49282)
TURBULENT_REPEATS = 2

#: Compiles (or loads from numba's cache) the kernels of both turbulent paths outside the timings: a stochastic
#: family on small axes with M = 20 and a short turbulent DES and Algorithm 1 run on it.
_TURBULENT_WARM_CHILD = textwrap.dedent("""
    import sys, tempfile
    import numpy as np
    import trajdb.studies.turbulent_family as tf
    from trajdb.studies.family_shape import self_consistent_family
    from trajdb.studies.flux import ustar_sweep
    small = {"e1": tuple(np.geomspace(1e-11, 3e-6, 4)), "theta1": (10.0, 50.0, 85.0), "phi1": (0.0, 180.0)}
    tf.FAMILY_AXES_TURBULENT, tf.CENTER_AXES_TURBULENT, tf.ITERATION_REALISATIONS = small, small, 20
    over = {"time.t_final": 0.4, "sampling.t_start": 0.2, "box.lx": 0.02, "box.ly": 0.02}
    with tempfile.TemporaryDirectory() as root:
        self_consistent_family(sys.argv[1], float(sys.argv[2]), root, overrides=over, max_iter=2, max_coarse=0,
                               state_step=0.25)
    ustar_sweep(sys.argv[1], [float(sys.argv[2])], overrides=over, progress=False)
    print("{}")
""")


def turbulent_end_to_end_row(case=TURBULENT_END_TO_END_CASE, repeats: int = TURBULENT_REPEATS) -> dict:
    """The row "a new case end to end WITH turbulence": :func:`end_to_end_case` on a preset with turbulence
    (``trajdb des``: the shape iterated on the deterministic DES, then one turbulent step on a stochastic family,
    the turbulent DES; against ``trajdb saltation`` with turbulence), after :data:`_TURBULENT_WARM_CHILD`."""
    import trajdb.studies.turbulent_family as tf

    config, ustar = case
    subprocess.run([sys.executable, "-c", _TURBULENT_WARM_CHILD, config, str(ustar)], cwd=ROOT, capture_output=True,
                   text=True, check=True, timeout=1200)
    r = end_to_end_case(config, ustar, repeats)
    return {
        "benchmark": f"a new case end to end WITH turbulence: trajdb des vs trajdb saltation, {Path(config).stem} "
                     f"u* = {ustar:g} m/s (wall)",
        "value": r["wall_des"] / r["wall_alg1"], "unit": "x", "target": "< 1",
        "notes": f"fresh processes, median of {repeats} runs a side (seeds 0-{repeats - 1}, one seed a run), "
                 f"interleaved, empty family cache; the fast path: the shape iterated on the deterministic DES "
                 f"(wind families, hops flown with the turbulence), then one turbulent step (a stochastic family, "
                 f"M = {tf.ITERATION_REALISATIONS}, its e1 axis cut above {tf.E1_TOP_MARGIN:g}x the deterministic "
                 f"DES's largest launch; {r['no_impact']} launches given no impact), and the turbulent DES, "
                 f"its {r['engine']} engine), no Algorithm 1; numba's kernel cache warm. Wall {r['wall_des']:.2f} s vs "
                 f"{r['wall_alg1']:.2f} s, CPU {r['cpu_des']:.2f} s vs {r['cpu_alg1']:.2f} s (ratio "
                 f"{r['cpu_des'] / r['cpu_alg1']:.2f}); families {r['wall_family']:.2f} s, shape iterations "
                 f"{r['iterations']} (converged {r['converged']}); Q {r['Q_des']:.4g} vs {r['Q_alg1']:.4g} kg/m/s "
                 f"({r['Q_des'] / r['Q_alg1']:.3f}), mean N {r['N_des']:.0f} vs {r['N_alg1']:.0f} "
                 f"({r['N_des'] / r['N_alg1']:.3f}), means over {repeats} seeds a side (the accuracy at three u* "
                 f"with its errors: trajdb.studies.turbulent_end_to_end)"}


def run() -> list[dict]:
    rate, landed = _kernel_rate()
    rows = [{"benchmark": "saltation kernel (predictor + impact detection), 1 core",
             "value": rate, "unit": "particle-steps/s", "target": ">= 5e6",
             "notes": f"{N_KERNEL} grains, dt = 1e-3 s, serial numba, median of {REPEATS}; "
                      f"{landed:.1%} of grains land in the step"}]
    r = _table51_run()
    rows.append({"benchmark": "Table 5.1 run, effective rate (whole Algorithm 1 step)", "value": r["rate"],
                 "unit": "particle-steps/s", "target": "",
                 "notes": f"median of {RUN_REPEATS} seeds; includes fluid input, impact model and records"})
    rows.append({"benchmark": "Table 5.1 run wall time", "value": r["wall"], "unit": "s", "target": "",
                 "notes": f"T_final = 3 s, median of {RUN_REPEATS} seeds; Q = {r['Q']:.4g} kg/m/s, "
                          f"saltation height = {r['h'] * 100:.3g} cm, steady = {r['steady']}"})
    rows.append({"benchmark": "Table 5.1 run peak memory", "value": r["maxrss_kib"] / 1024.0, "unit": "MiB",
                 "target": "", "notes": "VmHWM of the subprocess (whole Python process, flights recorded)"})
    rate_fb, _ = _kernel_rate(feedback=True)
    rows.append({"benchmark": "saltation kernel with wind feedback (stress levels counted, tabulated wind), 1 core",
                 "value": rate_fb, "unit": "particle-steps/s", "target": "",
                 "notes": f"the same {N_KERNEL} grains and step as the row above without feedback"})
    rows.append({"benchmark": "feedback kernel rate / no-feedback kernel rate (same run)", "value": rate_fb / rate,
                 "unit": "1", "target": ">= 0.77 (feedback costs <= 30%)",
                 "notes": "the extra work: each grain-step checks its stress level against the level table (a log only when it crossed one), the crossings, the tabulated wind"})
    f = _child(_FEEDBACK_CHILD)
    rows.append({"benchmark": "Algorithm 1 with feedback, quartz 242 um, u* = 0.7 m/s, wall time", "value": f["wall"],
                 "unit": "s", "target": "seconds",
                 "notes": f"pipelines/feedback/quartz242.toml, T_final = 6 s (steady after ~1 s), median of "
                          f"{RUN_REPEATS} seeds, one core; Q = {f['Q']:.3g} kg/m/s, {f['n']:.0f} grains airborne, "
                          f"u*_s = {f['ustar_s']:.3f} m/s, steady = {f['steady']}"})
    rows.append({"benchmark": "Algorithm 1 with feedback, effective rate (whole step)", "value": f["rate"],
                 "unit": "particle-steps/s", "target": "",
                 "notes": f"compare: {r['rate']:.3g} for the Table 5.1 run without feedback above"})
    rows.append(des_feedback_row())
    from benchmarks.bench_des_turbulent import des_feedback_turbulent_row

    rows.append(des_feedback_turbulent_row())
    rows += end_to_end_rows()
    rows.append(turbulent_end_to_end_row())
    c = _child(_CALIBRATED_CHILD)
    rows.append({"benchmark": "calibrated preset, one Creyssels case (u* = 0.49 m/s, 6 s simulated)", "value": c["wall"],
                 "unit": "s", "target": "seconds (COMSALT: ~8 min a case, published)",
                 "notes": f"pipelines/calibrated/creyssels242_qonly.toml, one core, median of {RUN_REPEATS} seeds; "
                          f"Q_total {c['Q']:.4g} kg/m/s against 0.0316 measured"})
    return rows


if __name__ == "__main__":
    # python -m benchmarks.bench_saltation [end_to_end | end_to_end_turbulent | des_feedback]: one group of rows alone
    which = sys.argv[1] if len(sys.argv) > 1 else "all"
    for row in {"end_to_end": end_to_end_rows, "des_feedback": lambda: [des_feedback_row()],
                "end_to_end_turbulent": lambda: [turbulent_end_to_end_row()]}.get(which, run)():
        print(row)
