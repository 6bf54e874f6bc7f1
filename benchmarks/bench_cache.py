"""Opening a lookup from its cache file, and the lookup's speed, with the checked private read of
:mod:`trajdb.lookup_cache` against the unchecked memory map of an earlier version, in one process.

``python benchmarks/bench_cache.py [DATABASE] [--base REV]`` (default ``data/surrogate.nc``, ``REV``
the git revision whose ``trajdb/lookup_cache.py`` is the baseline, default ``bcc4115``: the memory-mapped
cache).  Both caches live in a temporary folder.  Printed: the checksum candidates over the table
(:func:`trajdb.lookup_cache.checksum`, zlib.crc32, zlib.adler32, hashlib.sha256, a plain numpy sum over the
table viewed as uint64), ``load_table`` alone and a whole
``TrajectoryLookup(path)`` open, then the lookup speed (queries/s, best of ``REPEATS``, after a warm-up
call) at fixed d, u* and over the whole domain for a lookup on each table.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
import time
import types
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 7


def _best(fn, repeats=REPEATS):
    """Best and median wall time, and best CPU time of this thread (less disturbed by other processes)."""
    times, cpu = [], []
    for _ in range(repeats):
        c, t = time.thread_time(), time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - c)
    return min(times), float(np.median(times)), min(cpu)


def _old_module(rev: str) -> types.ModuleType:
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:trajdb/lookup_cache.py"], capture_output=True,
                         text=True, check=True).stdout
    mod = types.ModuleType("old_lookup_cache")
    exec(compile(src, f"{rev}:trajdb/lookup_cache.py", "exec"), mod.__dict__)
    return mod


def _queries(rng, n, r, **fixed):
    q = {"e1": np.exp(rng.uniform(*np.log(r["e1"]), n)), "theta1": rng.uniform(*r["theta1"], n),
         "phi1": rng.uniform(-90, 90, n), "d": rng.uniform(*r["d"], n), "ustar": rng.uniform(*r["ustar"], n),
         "z0": np.full(n, r["z0"][0])}
    for k, v in fixed.items():
        q[k] = np.full(n, v)
    return q


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("database", nargs="?", default=str(ROOT / "data" / "surrogate.nc"))
    p.add_argument("--base", default="bcc4115")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["TRAJDB_CACHE_DIR"] = tmp
        from trajdb import lookup_cache as new
        from trajdb import lookup_kernels as K
        from trajdb.surrogate import TrajectoryLookup

        old = _old_module(args.base)
        lk_new = TrajectoryLookup(args.database)  # writes the checked cache file
        table = np.asarray(lk_new._table)
        shape = table.shape
        print(f"database {args.database}: table {shape}, {table.nbytes / 2**20:.1f} MiB")
        b = memoryview(table.reshape(-1).view(np.uint8))
        u = table.reshape(-1).view(np.uint64)
        for name, fn in (("lookup_cache.checksum", lambda: new.checksum(table)),
                         ("zlib.crc32", lambda: zlib.crc32(b)), ("zlib.adler32", lambda: zlib.adler32(b)),
                         ("hashlib.sha256", lambda: hashlib.sha256(b).digest()),
                         ("numpy uint64 sum", lambda: int(u.sum()))):
            best, _, cpu = _best(fn)
            print(f"  checksum {name:22s} best {best * 1e3:6.1f} ms (CPU {cpu * 1e3:6.1f} ms)")

        path_new = new.table_path(args.database)
        path_old = Path(tmp) / "old" / "table.npy"
        path_old.parent.mkdir()
        old.store_table(path_old, table)
        rows = [("load_table: private read + checksum (now)",
                 lambda: new.load_table(path_new, shape, K.aligned_empty)),
                ("load_table: memory map, unchecked (before)", lambda: old.load_table(path_old, shape))]
        for label, fn in rows:
            best, med, cpu = _best(fn)
            print(f"  {label:46s} best {best * 1e3:6.1f} ms, median {med * 1e3:6.1f} ms (CPU {cpu * 1e3:6.1f} ms)")

        def open_new():
            return TrajectoryLookup(args.database)

        saved = new.table_path, new.load_table, new.store_table

        def open_old():
            new.table_path = lambda db: path_old
            new.load_table = lambda path, shp, empty=None: old.load_table(path, shp)
            new.store_table = old.store_table
            try:
                return TrajectoryLookup(args.database)
            finally:
                new.table_path, new.load_table, new.store_table = saved

        for label, fn in (("TrajectoryLookup(path): now", open_new), ("TrajectoryLookup(path): before", open_old)):
            best, med, cpu = _best(fn)
            print(f"  {label:46s} best {best * 1e3:6.1f} ms, median {med * 1e3:6.1f} ms (CPU {cpu * 1e3:6.1f} ms)")
        lk_old = open_old()
        lk_new = open_new()
        assert isinstance(lk_old._table, np.memmap) and not isinstance(lk_new._table, np.memmap)
        rng = np.random.default_rng(11)
        r = lk_new.ranges()
        n = 1_000_000
        for wl, q in (("fixed d = 0.5 mm, u* = 0.5 m/s", _queries(rng, n, r, d=5e-4, ustar=0.5)),
                      ("random over the whole domain", _queries(rng, n, r))):
            res = {}
            for label, lk in (("now (private)", lk_new), ("before (mapped)", lk_old)):
                lk.impact_arrays(**{k: v[:10] for k, v in q.items()})
                res[label] = lk.impact_arrays(**q)
            for k in res["now (private)"]:
                np.testing.assert_array_equal(res["now (private)"][k], res["before (mapped)"][k])
            times = {"now (private)": [], "before (mapped)": []}
            cpu = {"now (private)": [], "before (mapped)": []}
            pair = [("now (private)", lk_new), ("before (mapped)", lk_old)]
            for i in range(2 * REPEATS):  # interleaved, in turn first, so a change of machine load hits both
                for label, lk in pair[::1 if i % 2 else -1]:
                    c, t = time.thread_time(), time.perf_counter()
                    lk.impact_arrays(**q)
                    times[label].append(time.perf_counter() - t)
                    cpu[label].append(time.thread_time() - c)
            line = ", ".join(f"{label} {n / min(t):.3g}/s" for label, t in times.items())
            ratio = min(times["before (mapped)"]) / min(times["now (private)"])
            ratio_cpu = min(cpu["before (mapped)"]) / min(cpu["now (private)"])
            print(f"  lookup {wl:32s} {line} (speed ratio now/before: wall {ratio:.3f}, CPU {ratio_cpu:.3f})")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
