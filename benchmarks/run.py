"""`make bench`: speed and accuracy of trajdb, written to benchmarks/results.md.

Every speed row is a ratio against a baseline measured in the same run, or
an absolute time with the machine named at the top.  Cheap measurements are
repeated and their median quoted; the long Newmark runs (minutes each) are
run once and say so.  Nothing here is part of `make test`.

    python benchmarks/run.py [--quick] [--only lookup] [--repeat N] [--out benchmarks/results.md]

--quick skips the long Newmark runs (whole-grid integration and `make database`); --only lookup runs the
lookup section alone (about a minute) and rewrites that section of the results file, leaving the rest.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

import trajdb  # noqa: E402
from trajdb.grid import load_grid  # noqa: E402
from trajdb.reference import reference_impact  # noqa: E402


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba

    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return (f"{cpu}, {os.cpu_count()} cores, {mem:.0f} GiB; Python {platform.python_version()}, "
            f"numpy {np.__version__}, numba {numba.__version__}")


def timed(fn, repeat):
    times = []
    result = None
    for _ in range(repeat):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), times, result


def timed_cpu(fn, repeat):
    """Like :func:`timed` by the CPU time of this process (one core, so the time other processes on a shared
    machine take is left out): (median CPU time, CPU times, median wall time, result)."""
    cpu, wall = [], []
    result = None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        result = fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - t)
    return statistics.median(cpu), cpu, statistics.median(wall), result


def grid_points(spec):
    G = np.meshgrid(*(spec.axis(a) for a in ("e1", "theta1", "phi1", "d", "ustar", "z0")), indexing="ij")
    return [g.ravel() for g in G]


# Peak RSS of the child itself: VmHWM of /proc/self/status (ru_maxrss would carry over the
# parent's peak through fork + exec on Linux).
_BUILD = ("import sys; from trajdb.cli import main; rc = main(sys.argv[1:]);"
          "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1];"
          "print('MAXRSS_KIB', hwm); sys.exit(rc)")


def run_cli_build(args):
    """Run `trajdb build ...` (the CLI's main) in a child process: wall time, its peak RSS [MiB]."""
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", _BUILD, "build", *args, "--quiet", "--overwrite"],
                       check=True, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    kib = int(r.stdout.split("MAXRSS_KIB")[1].split()[0])
    return wall, kib / 1024


def rel_err(a, b):
    return np.abs(np.asarray(a) / np.asarray(b) - 1)


def accuracy_row(name, got, ref):
    e0 = rel_err(got["e0"], ref["e0"])
    t = rel_err(got["t_impact"], ref["t_impact"])
    hop = rel_err(got["hop_length"], ref["hop_length"])
    th = np.abs(np.asarray(got["theta0"]) - ref["theta0"])
    ph = np.abs(np.asarray(got["phi0"]) - ref["phi0"])
    return (f"| {name} | {np.median(e0):.1e} / {e0.max():.1e} | {np.median(t):.1e} / {t.max():.1e} | "
            f"{np.median(hop):.1e} / {hop.max():.1e} | {th.max():.1e} | {ph.max():.1e} |")


def as_dict(ds):
    return {"e0": ds.e0.values, "t_impact": ds.t_impact.values, "theta0": ds.theta0.values,
            "phi0": ds.phi0.values, "hop_length": np.hypot(ds.x_impact.values, ds.y_impact.values)}


def compile_times():
    """First-call time with an empty numba cache, then with the cache (fresh processes)."""
    code = ("import time, trajdb; t=time.perf_counter();"
            "trajdb.integrate(1e-7, 45, 0, 5e-4, 0.5, 1e-3, method='{m}');"
            "print(time.perf_counter()-t)")
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for m in ("newmark", "adaptive"):
            cold = float(subprocess.run([sys.executable, "-c", code.format(m=m)], env=env, check=True,
                                        capture_output=True, text=True).stdout)
            warm = float(subprocess.run([sys.executable, "-c", code.format(m=m)], env=env, check=True,
                                        capture_output=True, text=True).stdout)
            out[m] = (cold, warm)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the long Newmark runs")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "results.md"))
    ap.add_argument("--only", choices=["lookup"], help="run one section and rewrite it in --out")
    args = ap.parse_args(argv)
    R = args.repeat
    if args.only == "lookup":
        print(f"machine: {machine()}", flush=True)
        t21 = ROOT / "data" / "table21.nc"
        if not t21.exists():
            subprocess.run([sys.executable, "-m", "trajdb.cli", "build", "--grid", "pipelines/table21.toml", "--out",
                            str(t21), "--method", "adaptive", "--quiet"], check=True, cwd=ROOT)
        trajdb.integrate([1e-7], 45, 0, 5e-4, 0.5, 1e-3, method="adaptive", parallel=False)
        write_lookup_section(Path(args.out), bench_lookup(R, t21))
        return
    rows = {}
    spec = load_grid(ROOT / "pipelines" / "table21.toml")
    pts = grid_points(spec)
    print(f"machine: {machine()}", flush=True)

    # warm-up: compile (or load) every kernel before timing
    for m in ("newmark", "adaptive"):
        trajdb.integrate(1e-7, 45, 0, 5e-4, 0.5, 1e-3, method=m)
        trajdb.integrate([1e-7], 45, 0, 5e-4, 0.5, 1e-3, method=m, parallel=False)

    # ---- engine: whole Table 2.1 grid ------------------------------------
    t_ad, ts_ad, ds_ad = timed(lambda: trajdb.integrate(*pts, method="adaptive"), R)
    rows["grid_adaptive"] = (t_ad, ts_ad, int(ds_ad.attrs["total_steps"]), int((ds_ad.status != 0).sum()))
    print("adaptive grid", t_ad, flush=True)
    if not args.quick:
        for rule in ("linear", "log10"):
            t, ts, ds = timed(lambda: trajdb.integrate(*pts, method="newmark", rule=rule), 1)
            rows[f"grid_newmark_{rule}"] = (t, ts, int(ds.attrs["total_steps"]), int((ds.status != 0).sum()))
            print("newmark", rule, t, flush=True)

    # ---- per trajectory against a scipy loop, and accuracy ------------------
    rng = np.random.default_rng(2026)
    idx = rng.choice(spec.size, 500, replace=False)
    sub = {k: p[idx] for k, p in zip(("e1", "theta1", "phi1", "d", "ustar", "z0"), pts)}
    ref = reference_impact(**sub, rtol=1e-13, atol=1e-16)
    t_sp, ts_sp, sp = timed(lambda: reference_impact(**sub, rtol=1e-10, atol=1e-13), max(1, R - 1))
    t_ad1, ts_ad1, ad1 = timed(lambda: trajdb.integrate(**sub, method="adaptive", parallel=False), R)
    t_adp, _, _ = timed(lambda: trajdb.integrate(**sub, method="adaptive"), R)
    t_nm1, _, nm1 = timed(lambda: trajdb.integrate(**sub, method="newmark", parallel=False), 1)
    t_nml, _, nml = timed(lambda: trajdb.integrate(**sub, method="newmark", rule="log10", parallel=False), 1)
    n = len(idx)
    print("scipy", t_sp / n, "adaptive", t_ad1 / n, flush=True)
    comp = compile_times()

    # ---- database builds (CLI, child processes) ---------------------------
    tmp = Path(tempfile.mkdtemp(prefix="trajdb-bench-"))
    builds = {}
    b_ad = [run_cli_build(["--grid", "pipelines/table21.toml", "--out", str(tmp / "ad.nc"),
                           "--method", "adaptive"]) for _ in range(R)]
    builds["adaptive"] = (statistics.median(b[0] for b in b_ad), [b[0] for b in b_ad], b_ad[-1][1],
                          (tmp / "ad.nc").stat().st_size)
    print("build adaptive", builds["adaptive"][:1], flush=True)
    big = ROOT / "pipelines" / "table21x10.toml"
    b_big = run_cli_build(["--grid", str(big), "--out", str(tmp / "big.nc"), "--method", "adaptive"])
    big_spec = load_grid(big)
    builds["big"] = (b_big[0], [b_big[0]], b_big[1], (tmp / "big.nc").stat().st_size)
    print("build 10x", builds["big"][:1], flush=True)
    if not args.quick:
        b_nm = run_cli_build(["--grid", "pipelines/table21.toml", "--out", str(tmp / "nm.nc")])
        builds["newmark"] = (b_nm[0], [b_nm[0]], b_nm[1], (tmp / "nm.nc").stat().st_size)
        print("build newmark", builds["newmark"][:1], flush=True)

    # ---- lookup ---------------------------------------------------------------
    t21 = ROOT / "data" / "table21.nc"
    lookup_lines = bench_lookup(R, t21 if t21.exists() else tmp / "ad.nc")
    print("lookup done", flush=True)

    # ---- optional rows contributed by other modules -----------------------
    extra = []
    for mod in ("bench_impact", "bench_sim", "bench_saltation", "bench_turbulence"):
        try:
            module = __import__(f"benchmarks.{mod}", fromlist=["run"])
        except ImportError:
            continue
        extra += module.run()

    write_results(Path(args.out), machine(), rows, n, t_sp, ts_sp, t_ad1, t_adp, t_nm1, t_nml, ref, sp,
                  ad1, nm1, nml, comp, builds, spec, big_spec, extra, R, lookup_lines)
    for p in tmp.glob("*"):
        p.unlink()
    tmp.rmdir()


def ensure_surrogate():
    path = ROOT / "data" / "surrogate.nc"
    if not path.exists():
        print("building data/surrogate.nc (make surrogate) ...", flush=True)
        subprocess.run([sys.executable, "-m", "trajdb.cli", "build", "--grid", "pipelines/surrogate.toml",
                        "--out", str(path), "--method", "adaptive", "--quiet"], check=True, cwd=ROOT)
    return path


def _lookup_queries(rng, n, ranges, **fixed):
    """n random queries over the whole domain of a lookup (phi1 mirrored: over [-max, max]) at its largest z0
    (the lookup does not interpolate in z0); ``fixed``: axes held at one value."""
    q = {"e1": np.exp(rng.uniform(*np.log(ranges["e1"]), n)), "theta1": rng.uniform(*ranges["theta1"], n),
         "phi1": rng.uniform(*ranges["phi1"], n), "d": rng.uniform(*ranges["d"], n),
         "ustar": rng.uniform(*ranges["ustar"], n), "z0": np.full(n, ranges["z0"][1])}
    q.update({k: np.full(n, v) for k, v in fixed.items()})
    return q


def _rgi_for(lk):
    """scipy's RegularGridInterpolator over the lookup's own table: same transformed axes, same channels (a
    lookup of several z0: its largest z0's, where the benchmark queries it)."""
    from scipy.interpolate import RegularGridInterpolator

    lk = lk._parts[-1] if lk._parts else lk

    keep = [ax for ax, v in lk.axes.items() if len(v) > 1]
    axes = [np.log(lk.axes[ax]) if ax in ("e1", "d", "z0") else lk.axes[ax] for ax in keep]
    shape = [len(v) for v in lk.axes.values()]
    values = lk._table.reshape(*shape, -1).squeeze(axis=tuple(k for k, v in enumerate(shape) if v == 1))
    rgi = RegularGridInterpolator(axes, values, method="linear")

    def query(q):
        cols = {"e1": np.log(q["e1"]), "theta1": q["theta1"], "phi1": np.abs(q["phi1"]), "d": np.log(q["d"]),
                "ustar": q["ustar"], "z0": np.log(q["z0"])}
        return rgi(np.column_stack([cols[ax] for ax in keep]))

    return query


def _synthetic_family(folder, path, d=5e-4, z0=1e-3):
    """A wind-family folder made of slices of a database at one (d, z0): the states are its u* nodes (the
    log-law wind at u* = u*_s), which is how FamilyLookup stacks a family, at the size of the shipped grid."""
    import json

    from trajdb.database import open_database
    from trajdb.family import FAMILY_MANIFEST, WindFamily
    from trajdb.grid import AXES, GridSpec

    with open_database(path) as ds:
        ds = ds.load()
    states = ds.ustar.values
    for k, us in enumerate(states):
        part = ds.sel(d=[d], ustar=[us], z0=[z0])
        spec = GridSpec(**{ax: tuple(float(v) for v in part[ax].values) for ax in AXES}, name="family_slice")
        part.attrs["grid_spec_toml"] = spec.to_toml()
        part.to_netcdf(folder / f"state_{k:03d}.nc")
    fam = WindFamily(d=d, ustar=float(states[-1]), z0=z0, dl=0.1, shape=np.ones(8), states=states,
                     source=f"slices of {Path(path).name}")
    (folder / FAMILY_MANIFEST).write_text(json.dumps(fam.to_json()))
    return folder


_LOOKUP_BEFORE = (
    "Before the lookup rework (commit 2364bb3, this machine, `make bench` of 2026-12-15 06:40): surrogate.nc 9.35e+05 "
    "queries/s random (theta1 in [10, 80], |phi1| <= 80), 3.02e+06 with d and u* fixed; 3x RGI, 26x direct "
    "integration.  FamilyLookup, measured against that commit's code in one process on 2026-12-15: 2.66e+06 "
    "queries/s in batches of 1e6, 2.17e+06 in batches of 256 (the same workloads as the two FamilyLookup rows "
    "above).\n")

_LOOKUP_RANDOM_NOTE = (
    "Random queries against RGI (profiled): the whole-domain query reads 32 corners, one 64-byte line "
    "each, of a 156 MiB table (the slab of one z0).  Measured on 1e6 queries (profiled, one core): the kernel ~160 ns a query, the sort by "
    "cell ~40 ms and the gather back ~29 ms a call; fresh work arrays cost the kernel's page zeroing of ~120 bytes "
    "a query (17 %), now reused between calls (one piece of 2^20 queries, set up when the lookup opens); a "
    "constant-column check scanned every query (16 ms), now stops at the first difference; the sort key now "
    "holds the phi1 cell too (+6 % on 200,000 queries).  Together 14-15x "
    "-> 16-17x RGI: the 20x target stays missed.  Tried without gain: four accumulators for the corner sum, a "
    "branch-free zero-weight skip; the table is on huge pages already (numpy's madvise).\n")


def bench_lookup(R, table21_path):
    """Lookup speed against RegularGridInterpolator and direct integration, same run, same queries; accuracy."""
    from trajdb.family import FamilyLookup
    from trajdb.surrogate import TrajectoryLookup
    from trajdb.validation import summarize_errors, validate_lookup

    L = ["## Trajectory lookup\n"]
    L.append(f"Measured on {machine()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} "
             "(`python benchmarks/run.py --only lookup` rewrites this section alone).\n")
    rng = np.random.default_rng(11)
    n, m, n_dir = 1_000_000, 200_000, 2000
    reps = max(R, 7)
    speed, acc = [], []
    for label, path in (("surrogate.nc (default)", ensure_surrogate()), ("table21.nc", table21_path)):
        lk = TrajectoryLookup(path)
        rgi = _rgi_for(lk)
        r = lk.ranges()
        workloads = (("fixed d = 0.5 mm, u* = 0.5 m/s", _lookup_queries(rng, n, r, d=5e-4, ustar=0.5)),
                     ("random over the whole domain", _lookup_queries(rng, n, r)))
        for wl, q in workloads:
            lk.impact_arrays(**{k: v[:10] for k, v in q.items()})
            t, ts, wall, _ = timed_cpu(lambda: lk.impact_arrays(**q), reps)
            qq = {k: v[:m] for k, v in q.items()}
            t_rgi, _, _, raw = timed_cpu(lambda: rgi(qq), 3)
            t_lk, _, _, res = timed_cpu(lambda: lk.impact_arrays(**qq), reps)
            agree = float(np.max(np.abs(qq["e1"] * np.exp(raw[:, 0]) / res["e0"] - 1)))
            sub = {k: v[:n_dir] for k, v in q.items()}
            t_dir, _, _, _ = timed_cpu(lambda: trajdb.integrate(**sub, method="adaptive", parallel=False), 1)
            speed.append((label, wl, n / t, ts, n / wall, t_rgi / m, t_lk / m, agree, t_dir / n_dir))
        for part in lk._parts or (lk,):  # each z0 apart (the lookup does not interpolate in z0)
            val = validate_lookup(part, 5000, np.random.default_rng(1))
            where = f", z0 = {part.axes['z0'][0]:g} m" if lk._parts else ""
            acc.append((label + where, summarize_errors(val)[0], lk.nbytes, Path(path).stat().st_size))
    # the wind-family lookup (FamilyLookup) on a family of the surrogate grid's size
    with tempfile.TemporaryDirectory() as tmp:
        fl = FamilyLookup(_synthetic_family(Path(tmp), ensure_surrogate()))
    fl.set_wind_state(0.43)  # between two states
    fr = fl.ranges()
    q = _lookup_queries(rng, n, fr)
    fl.impact_arrays(**{k: v[:10] for k, v in q.items()})
    t, ts, wall, _ = timed_cpu(lambda: fl.impact_arrays(**q), reps)
    qq = {k: v[:m] for k, v in q.items()}
    frgi = _rgi_for(fl._lookup)
    t_rgi, _, _, raw = timed_cpu(lambda: frgi({**qq, "ustar": np.full(m, 0.43)}), 3)
    t_lk, _, _, res = timed_cpu(lambda: fl.impact_arrays(**qq), reps)
    agree = float(np.max(np.abs(qq["e1"] * np.exp(raw[:, 0]) / res["e0"] - 1)))
    sub = {k: v[:n_dir] for k, v in q.items()}
    t_dir, _, _, _ = timed_cpu(lambda: trajdb.integrate(**{**sub, "ustar": 0.43}, method="adaptive",
                                                        parallel=False), 1)
    n_states = len(fl.family.states)
    speed.append((f"FamilyLookup, {n_states} states (slices of surrogate.nc at d = 0.5 mm)", "u*_s = 0.43 m/s, random "
                  "(e1, theta1, phi1)", n / t, ts, n / wall, t_rgi / m, t_lk / m, agree, t_dir / n_dir))
    # and in the DES's batches: a few hundred queries, the state moved before each
    batch = 256
    qs = [{k: v[i * batch:(i + 1) * batch] for k, v in q.items()} for i in range(400)]

    def des_like():
        for i, b in enumerate(qs):
            fl.set_wind_state(0.2 + 0.5 * (i % 97) / 97)
            fl.impact_arrays(**b)

    des_like()
    t_b, ts_b, wall_b, _ = timed_cpu(des_like, reps)
    n_b = batch * len(qs)
    speed.append((f"FamilyLookup, {n_states} states", f"batches of {batch}, the state moved before each", n_b / t_b,
                  ts_b, n_b / wall_b, None, None, None, None))

    targets = {"fixed": 1e7, "random": 3e6}
    L.append("Queries per second on one core (`impact_arrays`, 1e6 queries per call; whole domain of each database, "
             "phi1 over [-max, max] by mirror symmetry; the fixed workload holds d, u* and z0 at one value, "
             "which the lookup answers from a table pre-interpolated there, `TrajectoryLookup.fixed`). Against "
             "`scipy.interpolate.RegularGridInterpolator` (linear, the same table, transformed variables and "
             f"queries: the first {m:,}, where the lookup is timed again) and direct adaptive integration (the "
             f"first {n_dir:,}, one core), measured in the same run.  Rates and times by the CPU time of the "
             "process (single-threaded throughout; the machine is shared by other jobs, whose time the wall "
             f"clock would count): medians of {reps} runs (RGI: 3, direct: 1); the wall-clock rate beside.\n")
    L.append("| lookup | workload | queries/s | runs, CPU [s] | target | queries/s, wall clock | RGI [us/query] | "
             "lookup, same queries [us/query] | lookup vs RGI (target >= 20x) | max e0 difference vs RGI | "
             "direct adaptive [us/query] | lookup vs direct |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, wl, qps, ts, qps_wall, t_rgi, t_lk, agree, t_dir in speed:
        kind = "fixed" if wl.startswith("fixed") else "random" if wl.startswith("random") else None
        target = (f">= {targets[kind]:.0e}: {'met' if qps >= targets[kind] else 'MISSED'}"
                  if kind and label.startswith("surrogate") else "")
        if t_rgi is None:
            L.append(f"| {label} | {wl} | {qps:.3g} | {_fmt_times(ts)} | {target} | {qps_wall:.3g} | | | | | | |")
            continue
        ratio = t_rgi / t_lk
        L.append(f"| {label} | {wl} | {qps:.3g} | {_fmt_times(ts)} | {target} | {qps_wall:.3g} | {1e6 * t_rgi:.2f} | "
                 f"{1e6 * t_lk:.3f} | {ratio:.0f}x ({'met' if ratio >= 20 else 'MISSED'}) | {agree:.1e} | "
                 f"{1e6 * t_dir:.1f} | {t_dir / t_lk:.0f}x |")
    L.append("")
    L.append(_LOOKUP_BEFORE)
    L.append("\n" + _LOOKUP_RANDOM_NOTE)
    L.append("Accuracy (`trajdb validate`, 5,000 random ejections of the simulators' domain against direct "
             "integration; targets at the default settings: e0 p99 <= 1%, max <= 3%, theta0 max <= 0.5 degree):\n")
    L.append("| database | e0 median / p95 / p99 / max | t_impact p99 / max | hop p99 / max | theta0 max [deg] | "
             "phi0 max [deg] | table in memory [MiB] | file [MiB] |")
    L.append("|---|---|---|---|---|---|---|---|")
    for label, a, nbytes, fsize in acc:
        L.append(f"| {label} | {a['e0_median']:.2%} / {a['e0_p95']:.2%} / {a['e0_p99']:.2%} / "
                 f"{a['e0_max']:.2%} | {a['t_impact_p99']:.2%} / {a['t_impact_max']:.2%} | "
                 f"{a['hop_length_p99']:.2%} / {a['hop_length_max']:.2%} | {a['theta0_max']:.3f} | "
                 f"{a['phi0_max']:.3f} | {nbytes / 2**20:.0f} | {fsize / 2**20:.0f} |")
    L.append("")
    L += bench_first_call(ensure_surrogate(), R)
    return L


_FIRST_CALL_CODE = """
import resource, sys, time
import numpy as np
from trajdb.surrogate import TrajectoryLookup
t = time.perf_counter()
lk = TrajectoryLookup(sys.argv[1])
t_open = time.perf_counter() - t
r = lk.ranges()
rng = np.random.default_rng(11)
n = 1_000_000
q = dict(e1=np.exp(rng.uniform(*np.log(r["e1"]), n)), theta1=rng.uniform(*r["theta1"], n),
         phi1=rng.uniform(*r["phi1"], n), d=rng.uniform(*r["d"], n), ustar=rng.uniform(*r["ustar"], n),
         z0=np.full(n, r["z0"][1]))
out, sys_time = [t_open], []
for _ in range(2):
    t, c, s = time.perf_counter(), time.thread_time(), resource.getrusage(resource.RUSAGE_SELF).ru_stime
    lk.impact_arrays(**q)
    out += [time.perf_counter() - t, time.thread_time() - c]
    sys_time.append(resource.getrusage(resource.RUSAGE_SELF).ru_stime - s)
print(*out, *sys_time)
"""


def bench_first_call(path, repeat):
    """The first large random call (1e6 queries over the whole domain) on a lookup just opened, in a fresh
    process, against the second (warm) call of the same process: cache off, cache written (the first open of
    a database, as after a build) and cache read; median of ``repeat`` processes each."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, cache in (("cache off (`TRAJDB_CACHE_DIR=none`): table built in memory", "none"),
                             ("first open of the database: table built, cache written", "fresh"),
                             ("later processes: table read from the cache", "read")):
            runs = []
            for i in range(repeat + (cache == "read")):  # "read": a first, untimed process writes the cache
                folder = "none" if cache == "none" else str(Path(tmp) / (f"fresh{i}" if cache == "fresh" else "read"))
                env = {**os.environ, "TRAJDB_CACHE_DIR": folder, "PYTHONPATH": str(ROOT)}
                out = subprocess.run([sys.executable, "-c", _FIRST_CALL_CODE, str(path)], env=env, check=True,
                                     capture_output=True, text=True, cwd=ROOT).stdout.split()
                runs.append([float(x) for x in out])
            runs = runs[-repeat:]
            m = [statistics.median(r[k] for r in runs) for k in range(7)]
            rows.append((label, m, [r[2] / r[4] for r in runs]))
    L = ["First call (target: cold <= 2x warm).  A fresh process per run (median of "
         f"{repeat}): open `{Path(path).name}`, then the first `impact_arrays` of 1e6 random queries over the "
         "whole domain (at z0 = 1e-3 m) against the second, warm call of the same process; CPU time of the "
         "thread (user + system; wall beside).  Before: 5.7 s cold against 0.4 s warm with "
         "`TRAJDB_CACHE_DIR=none`, up to 8.6 s after a build: a table of another writability was another kernel "
         "signature, compiled in the first call; now every table is read-only and the lookup loads its kernels "
         "when opened.  Then the first call's extra time was the operating system's: the sorted path's work "
         "arrays (~121 bytes a query) were fresh memory, and on this machine (a virtual machine whose free "
         "memory is reported back to its host, `page_reporting`) touching fresh transparent huge pages cost "
         "2.5-5.5 ms/MiB of system time against 0.1-0.15 ms/MiB for memory the process had used before: "
         "0.3-0.7 s for the 120 MB of work arrays and the 57 MB of outputs, where the process had freed "
         "nothing before (the cache-read case; opening with the cache off or writing it frees the table's "
         "temporaries, which the first call reuses).  Now a batch is sorted in pieces of 2^20 queries whose "
         "work arrays (~127 MiB a thread) are set up when a lookup of a large table opens (which moves 0.1-0.5 s "
         "of system time into the open: measured alone in fresh processes); what is left is the first touch "
         "of the first call's outputs (57 MB, ~0.1-0.3 s of system time here) and ~0.1 s more user time than "
         "the warm call's.  Smaller pieces would need no set-up but read the table once per piece: pieces of "
         "2^18 made the warm call 6-17 % slower.\n",
         "| case | open [s, wall] | first call CPU [s] | warm call CPU [s] | of which system, first / warm [s] | "
         "first / warm, CPU (runs) | first / warm, wall | target |", "|---|---|---|---|---|---|---|---|"]
    for label, (t_open, w1, c1, w2, c2, s1, s2), ratios in rows:
        ratio = c1 / c2
        verdict = "met" if ratio <= 2 else "MISSED"
        L.append(f"| {label} | {t_open:.2f} | {c1:.3f} | {c2:.3f} | {s1:.3f} / {s2:.3f} | {ratio:.2f} "
                 f"({', '.join(f'{x:.2f}' for x in ratios)}) | {w1 / w2:.2f} | <= 2: {verdict} |")
    L.append("")
    return L


def write_lookup_section(out, lookup_lines):
    """Replace the lookup section of an existing results file (``--only lookup``)."""
    text = out.read_text() if out.exists() else "# trajdb benchmark results\n\n"
    body = text.rstrip("\n")
    ending = text[len(body):] or "\n"
    lines = body.split("\n")
    start = next((i for i, ln in enumerate(lines) if ln.startswith("## Trajectory lookup")), None)
    if start is None:
        lines += [""] + lookup_lines
    else:
        end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
        lines = lines[:start] + lookup_lines + lines[end:]
    out.write_text("\n".join(lines).rstrip("\n") + ending)
    print(f"wrote the lookup section of {out}")


def _fmt_times(ts):
    return ", ".join(f"{t:.2f}" for t in ts)


def write_results(out, mach, rows, n, t_sp, ts_sp, t_ad1, t_adp, t_nm1, t_nml, ref, sp, ad1, nm1, nml,
                  comp, builds, spec, big_spec, extra, R, lookup_lines):
    L = []
    L.append("# trajdb benchmark results\n")
    L.append(f"Machine: {mach}.  Generated by `make bench` on "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.  Times are medians of the runs "
             "listed (seconds); single runs say so.  The machine is shared and noisy.\n")
    L.append("## Trajectory engine: the whole Table 2.1 grid (111,888 ejections, all cores)\n")
    L.append("| method | wall time [s] | runs [s] | target | steps | not landed |")
    L.append("|---|---|---|---|---|---|")
    t, ts, steps, bad = rows["grid_adaptive"]
    L.append(f"| adaptive (DP5(4), rtol 1e-10) | {t:.2f} | {_fmt_times(ts)} | <= 10 s: "
             f"{'met' if t <= 10 else 'MISSED'} | {steps:,} | {bad} |")
    for rule in ("linear", "log10"):
        if f"grid_newmark_{rule}" in rows:
            t, ts, steps, bad = rows[f"grid_newmark_{rule}"]
            target = ("<= 150 s: " + ("met" if t <= 150 else "MISSED")) if rule == "linear" else "(none)"
            L.append(f"| newmark, {rule} time-step rule | {t:.1f} | 1 run | {target} | {steps:,} | {bad} |")
    L.append("")
    L.append(f"## Per trajectory: {n} random Table 2.1 nodes\n")
    L.append("Baseline: a plain `scipy.integrate.solve_ivp` loop (DOP853, rtol 1e-10, atol 1e-13, "
             "terminal event z = 0), measured in this run.\n")
    L.append("| integrator | per trajectory [ms] | speed-up vs scipy loop |")
    L.append("|---|---|---|")
    base = t_sp / n
    L.append(f"| scipy solve_ivp DOP853 loop (baseline, runs {_fmt_times(ts_sp)} s) | {1e3 * base:.3f} | 1 |")
    L.append(f"| trajdb adaptive, one core | {1e3 * t_ad1 / n:.4f} | {base / (t_ad1 / n):.0f}x "
             f"(target >= 50x: {'met' if base / (t_ad1 / n) >= 50 else 'MISSED'}) |")
    L.append(f"| trajdb adaptive, all cores | {1e3 * t_adp / n:.4f} | {base / (t_adp / n):.0f}x |")
    L.append(f"| trajdb newmark linear rule, one core (1 run) | {1e3 * t_nm1 / n:.3f} | {base / (t_nm1 / n):.1f}x |")
    L.append(f"| trajdb newmark log10 rule, one core (1 run) | {1e3 * t_nml / n:.3f} | {base / (t_nml / n):.1f}x |")
    L.append("")
    L.append("Accuracy on the same points against a tight reference (solve_ivp DOP853, rtol 1e-13, "
             "atol 1e-16): median / max relative error of e0, t_impact and hop length; max absolute "
             "error of theta0 and phi0 [degree].\n")
    L.append("| integrator | e0 | t_impact | hop length | theta0 max | phi0 max |")
    L.append("|---|---|---|---|---|---|")
    L.append(accuracy_row("scipy DOP853 rtol 1e-10 (baseline)", sp, ref))
    L.append(accuracy_row("trajdb adaptive (rtol 1e-10)", as_dict(ad1), ref))
    L.append(accuracy_row("trajdb newmark, linear rule", as_dict(nm1), ref))
    L.append(accuracy_row("trajdb newmark, log10 rule", as_dict(nml), ref))
    L.append("")
    L.append("First call in a fresh process (compile), then in a second process (numba cache):\n")
    L.append("| method | first call, empty cache [s] | first call, cached [s] |")
    L.append("|---|---|---|")
    for m, (cold, warm) in comp.items():
        L.append(f"| {m} | {cold:.2f} | {warm:.2f} |")
    L.append("")
    L.append("## Database builds (`trajdb build`, child process, NetCDF write included)\n")
    L.append("| build | ejections | wall time [s] | runs [s] | target | peak RSS [MiB] | file size [MiB] |")
    L.append("|---|---|---|---|---|---|---|")
    if "newmark" in builds:
        t, ts, rss, size = builds["newmark"]
        L.append(f"| `make database` (Table 2.1, newmark, linear rule) | {spec.size:,} | {t:.1f} | 1 run | "
                 f"(none; engine target 150 s) | {rss:.0f} | {size / 2**20:.1f} |")
    t, ts, rss, size = builds["adaptive"]
    L.append(f"| Table 2.1, adaptive (the whole command) | {spec.size:,} | {t:.1f} | {_fmt_times(ts)} | <= 5 s "
             f"(target): {'met' if t <= 5 else 'MISSED'} | {rss:.0f} | {size / 2**20:.1f} |")
    t, ts, rss, size = builds["big"]
    L.append(f"| `pipelines/table21x10.toml`, adaptive | {big_spec.size:,} | {t:.1f} | 1 run | "
             f"peak RSS < 1536 MiB: {'met' if rss < 1536 else 'MISSED'} | {rss:.0f} | {size / 2**20:.1f} |")
    L.append("\nPeak RSS: `VmHWM` of the build process (`/proc/self/status`; default scheduler: "
             "plain threads inside that process, so it covers the workers too).  Before the lookup rework (commit 2364bb3, "
             "dask.distributed threads, NetCDF parts, open_mfdataset assembly): adaptive Table 2.1 9.3-10.9 s, "
             "peak RSS 351-365 MiB; the Newmark build (`make database`) 98.5-138.5 s.\n")
    L += lookup_lines
    if extra:
        L.append("## Other components\n")
        L.append("| benchmark | value | unit | target | notes |")
        L.append("|---|---|---|---|---|")
        for r in extra:
            L.append(f"| {r['benchmark']} | {r['value']:.3g} | {r['unit']} | {r.get('target', '')} | "
                     f"{r.get('notes', '')} |")
        L.append("")
    out.write_text("\n".join(L) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
