"""Speed of two versions of trajdb in the same run: the hot paths, each version in its own process, alternately.

    python benchmarks/compare.py BASE_TREE NEW_TREE [--rounds 3] [--out benchmarks/compare.md]

BASE_TREE and NEW_TREE are checkouts (e.g. ``git worktree add /tmp/base <rev>``); both must see a
``data/surrogate.nc`` (a link to the same file is fine).  Each round runs one child process per tree, in
alternating order (A B, then B A, ...), so that the machine's load falls on both alike; a child measures
every row after an untimed call that compiles or loads every kernel, and prints them as JSON.  The table
gives the median over rounds of each row and the ratio new / base (> 1: the new version is faster).  The
rows use only functions both versions have:

* the DES of Table 5.3 with the lookup, T_final 3 s and 30 s (events/s, one core);
* ImpactModel.impact of Table 5.2's model (Dissipation 1 + Ejection 2) on 1e6 impacts, and
  EjectionSequential.eject_many alone (impacts/s);
* Algorithm 1's box kernel, without and with wind feedback (particle-steps/s);
* the lookup, 1e6 random queries over the whole surrogate database and 1e6 at one (d, u*, z0)
  (queries/s).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

CHILD = r'''
import json, statistics, sys, time
from pathlib import Path
import numpy as np
ROOT = Path.cwd()
sys.path.insert(0, str(ROOT))

def med(fn, n):
    fn()
    ts = []
    for _ in range(n):
        t = time.perf_counter(); fn(); ts.append(time.perf_counter() - t)
    return statistics.median(ts)

out = {}
from trajdb.setup import TrajectoryConfig, load_des_config, trajectory_model
from trajdb.simulate.des import simulate_des
lookup = trajectory_model(TrajectoryConfig(database=str(ROOT / "data" / "surrogate.nc")))
des = load_des_config(ROOT / "pipelines" / "table53.toml")
for name, setup, reps in (("DES 3 s", des, 5), ("DES 30 s", des.replace({"des.t_final": 30.0}), 3)):
    n_ev = simulate_des(setup, lookup, np.random.default_rng(1), record_events=False).attrs["n_events"]
    t = med(lambda: simulate_des(setup, lookup, np.random.default_rng(1), record_events=False), reps)
    out[name + " [events/s]"] = n_ev / t

from trajdb.impact import DissipationUniform, EjectionSequential, ImpactModel
rng = np.random.default_rng(7)
n = 1_000_000
e0 = 10 ** rng.uniform(-8, -6, n); th = rng.uniform(5, 80, n); ph = rng.uniform(-20, 20, n)
m12 = ImpactModel(DissipationUniform(0.4, 0.6), EjectionSequential(5e-9))
out["impact model [impacts/s]"] = n / med(lambda: m12.impact(e0, th, ph, rng), 5)
ej = EjectionSequential(5e-9)
out["Ejection 2 kernel [impacts/s]"] = n / med(lambda: ej.eject_many(0.5 * e0, rng), 5)

sys.path.insert(0, str(ROOT / "benchmarks"))
import bench_saltation
out["Algorithm 1 kernel [particle-steps/s]"] = bench_saltation._kernel_rate(False)[0]
out["Algorithm 1 kernel, feedback [particle-steps/s]"] = bench_saltation._kernel_rate(True)[0]

r = lookup.ranges()
q = {k: rng.uniform(*r[k], n) for k in ("e1", "theta1", "phi1", "d", "ustar")}
q["e1"] = 10 ** rng.uniform(np.log10(r["e1"][0]), np.log10(r["e1"][1]), n)
z0 = r["z0"][0]
out["lookup random [queries/s]"] = n / med(lambda: lookup.impact_arrays(q["e1"], q["theta1"], q["phi1"], q["d"],
                                                                        q["ustar"], np.full(n, z0)), 5)
fx = lookup.fixed(5e-4, 0.5, z0)
out["lookup fixed (d, u*, z0) [queries/s]"] = n / med(lambda: fx.impact_arrays(q["e1"], q["theta1"], q["phi1"],
                                                                               fields=("e0", "theta0", "phi0",
                                                                                       "t_impact")), 5)
print("RESULT " + json.dumps(out))
'''


def _child(tree: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.run([sys.executable, "-c", CHILD], cwd=tree, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"compare: the child in {tree} failed:\n{proc.stderr[-3000:]}")
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=HERE / "compare.md")
    args = ap.parse_args(argv)
    trees = {"base": args.base.resolve(), "new": args.new.resolve()}
    runs: dict[str, list[dict]] = {"base": [], "new": []}
    for r in range(args.rounds):
        order = ("base", "new") if r % 2 == 0 else ("new", "base")
        for k in order:
            t = time.perf_counter()
            runs[k].append(_child(trees[k]))
            print(f"round {r + 1}: {k} {time.perf_counter() - t:.0f} s", flush=True)
    lines = [f"# Speed of two versions, same run\n",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; base `{trees['base']}`, new `{trees['new']}`; "
             f"medians of {args.rounds} rounds (alternating order, one process per version and round).\n",
             "| row | base | new | new / base | rounds base | rounds new |", "|---|---|---|---|---|---|"]
    for row in runs["base"][0]:
        b = [x[row] for x in runs["base"]]
        n = [x[row] for x in runs["new"]]
        mb, mn = statistics.median(b), statistics.median(n)
        lines.append(f"| {row} | {mb:.3g} | {mn:.3g} | {mn / mb:.3f} | {', '.join(f'{x:.3g}' for x in b)} | "
                     f"{', '.join(f'{x:.3g}' for x in n)} |")
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
