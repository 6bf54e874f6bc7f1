"""The 65-cell flux map (``flux_map(shape="des")``) from scratch: wall time, CPU-seconds, phases, held-out ratios.

    python benchmarks/bench_flux_map.py [--workers 2] [--repeat 1] [--out FILE.json] [--nc FILE.nc]

Each repeat runs the whole map with an empty family cache (a fresh temporary folder) on a local dask cluster
of ``--workers`` one-thread processes, as ``trajdb figures fluxmap --family-shape des --workers 2`` does.
Reported: the wall time of the map, the CPU-seconds of the cluster's processes (psutil, summed over the
workers and their nannies before the cluster closes) and of this process, the machine's load average before
and after, where the workers' time went (sums over the cells of the family builds, the DES runs and the
held-out Algorithm 1 runs), the held-out Q ratios with their standard errors and the map's Q (``--nc``: the
map's NetCDF, to compare two versions at the same seed); the time to start the cluster; from the map's task
timeline, per worker process its busy time, CPU-s, first start and last end, and every task's (every chain
cell's) start, end and CPU-s (``--check-box-d none``: the held-out runs on the preset's box, as before;
``--family-rtol 1e-6 --chain-hops 20000``: the chains as before MAP_RTOL and CHAIN_HOPS, the same map to the bit).  Not part
of ``make bench``: it takes minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def _cpu_of(procs) -> float:
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except Exception:  # noqa: BLE001 (a process gone)
            pass
    return total


def timeline_summary(ds) -> dict:
    """Where the workers' time went, from the map's task timeline (trajdb.studies.flux_map_tasks): per worker
    process its busy time (sum of its tasks' wall), CPU-s, first start and last end [s after the tasks were handed
    out]; the first task's start on each worker (process start, imports and numba loads happen before and in it),
    and the tasks' rows."""
    rows = json.loads(ds.attrs["task_timeline"])
    per = {}
    for name, pid, t0, t1, cpu in rows:
        w = per.setdefault(pid, {"busy_s": 0.0, "cpu_s": 0.0, "first_start_s": t0, "last_end_s": t1, "tasks": 0})
        w["busy_s"] += t1 - t0
        w["cpu_s"] += cpu
        w["first_start_s"], w["last_end_s"] = min(w["first_start_s"], t0), max(w["last_end_s"], t1)
        w["tasks"] += 1
    groups = {}
    for name, pid, t0, t1, cpu in rows:
        g = groups.setdefault(name.split(" d=")[0], [0.0, 0.0, 0])
        g[0] += t1 - t0
        g[1] += cpu
        g[2] += 1
    return {"workers_timeline": {str(k): {kk: round(vv, 2) for kk, vv in v.items()} for k, v in per.items()},
            "groups_wall_cpu_n": {k: [round(v[0], 1), round(v[1], 1), v[2]] for k, v in groups.items()},
            "timeline": rows}


def one_map(workers: int, seed: int, nc: str | None, check_box_d="default", **map_kw) -> dict:
    import psutil

    from trajdb.cluster import local_cluster
    from trajdb.studies import flux_map as fm

    me = psutil.Process()
    load0 = os.getloadavg()
    cpu_self0 = _cpu_of([me])
    with tempfile.TemporaryDirectory(prefix="bench_flux_map_") as tmp:
        t_start = time.perf_counter()
        with local_cluster(workers) as (address, note):
            wall_cluster_start = time.perf_counter() - t_start
            kids = me.children(recursive=True)
            cpu_kids0 = _cpu_of(kids)
            t = time.perf_counter()
            ds = fm.flux_map("feedback/quartz242", family_root=tmp, shape="des", seed=seed, scheduler=address,
                             progress=False,
                             **({} if check_box_d == "default" else {"check_box_d": check_box_d}), **map_kw)
            wall = time.perf_counter() - t
            cpu_kids = _cpu_of(kids) - cpu_kids0
    cpu_self = _cpu_of([me]) - cpu_self0
    if nc:
        ds.to_netcdf(nc)
    held = ds["role_alg1"].values == 1
    ratios = ds["Q_ratio"].values[:, held]
    return {"wall_s": round(wall, 2), "cpu_workers_s": round(cpu_kids, 1), "cpu_client_s": round(cpu_self, 1),
            "wall_cluster_start_s": round(wall_cluster_start, 2), **timeline_summary(ds),
            "load_before": [round(x, 2) for x in load0], "load_after": [round(x, 2) for x in os.getloadavg()],
            "sum_wall_family_s": round(float(ds["wall_family"].sum()), 1),
            "sum_wall_des_s": round(float(ds["wall_des"].sum()), 1),
            "sum_wall_alg1_s": round(float(ds["wall_alg1"].sum()), 1),
            "max_wall_alg1_s": round(float(ds["wall_alg1"].max()), 1),
            **{f"sum_wall_shape_{k}_s": round(float(ds[f"wall_shape_{k}"].sum()), 1)
               for k in ("family", "des", "flights") if f"wall_shape_{k}" in ds},
            "shape_iterations": int(ds["shape_iterations"].sum()),
            "shape_converged": int(ds["shape_converged"].sum()), "cells": int(ds["Q"].size),
            "held_out_ratios": [[round(float(r), 4) for r in row] for row in ratios],
            "held_out_ratio_se": [[round(float(r), 4) for r in row] for row in ds["Q_ratio_se"].values[:, held]],
            "alg1_rel_se": [[round(float(r), 4) for r in row]
                            for row in (ds["Q_se_alg1"] / ds["Q_alg1"]).values[:, held]],
            "held_out_median": ds.attrs["held_out_Q_ratio_median"],
            "held_out_range": ds.attrs["held_out_Q_ratio_range"], "cluster": note}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the runs and their medians to this JSON file")
    ap.add_argument("--nc", default=None, help="write the (last) map's NetCDF here")
    ap.add_argument("--check-box-d", default="default", help="the held-out Algorithm 1 runs' check_box_d [m] "
                    "(trajdb.studies.flux_map.CHECK_BOX_D by default; 'none': the preset's box at every d)")
    ap.add_argument("--family-rtol", type=float, default=None, help="the families' rtol (default: "
                    "trajdb.studies.flux_map.MAP_RTOL; 1e-6: the map before it)")
    ap.add_argument("--chain-hops", type=int, default=None, help="launches flown for each next shape (default: "
                    "trajdb.studies.flux_map.CHAIN_HOPS; 20000: the map before it)")
    a = ap.parse_args(argv)
    map_kw = {k: v for k, v in (("family_rtol", a.family_rtol), ("chain_hops", a.chain_hops)) if v is not None}
    runs = []
    for r in range(a.repeat):
        runs.append(one_map(a.workers, a.seed, a.nc, a.check_box_d if a.check_box_d == "default"
                            else None if a.check_box_d == "none" else float(a.check_box_d), **map_kw))
        print(json.dumps(runs[-1]), flush=True)
    summary = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
               "workers": a.workers, "runs": runs,
               "median_wall_s": statistics.median(r["wall_s"] for r in runs),
               "median_cpu_workers_s": statistics.median(r["cpu_workers_s"] for r in runs)}
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}))
    if a.out:
        Path(a.out).write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
