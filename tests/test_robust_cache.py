"""Robust cache and temporary files: a cached lookup table is checked before use, a cache folder others may
write is refused, temporaries never follow a planted link, and a cache file truncated under a running
lookup does not crash it."""

from __future__ import annotations

import os
import re
import stat
import subprocess
import sys
import warnings

import numpy as np
import pytest
import xarray as xr

from trajdb import io, lookup_cache
from trajdb.surrogate import TrajectoryLookup

from .test_lookup_cache import _queries as lookup_queries


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TRAJDB_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(lookup_cache, "_warned", set())
    return tmp_path / "cache" / "lookup"


@pytest.fixture
def victim(tmp_path):
    """A file of someone else's that a planted link points to."""
    v = tmp_path / "victim.txt"
    v.write_bytes(b"precious, not a table\n")
    return v


def _queries(lk):
    return lookup_queries(lk, 2000, 3)


def _same(a, b):
    for k in b:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def _cached_file(database, cache):
    TrajectoryLookup(database)
    (path,) = cache.glob("*.npy")
    return path


def _plant_links(target, victim, pids=None):
    """Symbolic links to ``victim`` at the temporary names of ``target`` a writer of this or the next
    processes could use (the old ``.<name>.tmp-<pid>`` and a few of the present scheme)."""
    pids = pids or range(os.getpid(), os.getpid() + 8)
    names = [f".{target.name}.tmp-{p}" for p in pids] + [f".{target.name}.tmp-{p}.npz" for p in pids]
    names += [f".{target.name}.tmp-{'0' * 16}-{os.getpid()}", f".{target.name}.tmp-{'f' * 16}-{os.getpid()}"]
    links = [target.with_name(n) for n in names]
    target.parent.mkdir(parents=True, exist_ok=True)
    for link in links:
        link.symlink_to(victim)
    return links


# --------------------------------------------------------------------------
# The cached table is checked before use
# --------------------------------------------------------------------------

@pytest.mark.parametrize("damage", ["add 0.3 to the non-zero entries", "flip bytes in the middle"])
def test_a_changed_cached_table_is_reported_once_and_rebuilt_never_used(sim_database, cache, damage):
    ref = TrajectoryLookup(sim_database, cache=False)
    path = _cached_file(sim_database, cache)
    size = path.stat().st_size
    t = np.load(path, mmap_mode="r+", allow_pickle=False)
    if damage.startswith("add"):
        t[t != 0] += 0.3
    else:
        b = t.reshape(-1).view(np.uint8)
        mid = b.size // 2
        b[mid:mid + 4096] ^= 0xFF
    t.flush()
    del t
    assert path.stat().st_size == size  # same name, shape and size: only the contents say it changed
    with pytest.warns(RuntimeWarning, match=rf"lookup cache {re.escape(str(path))} .*rebuilding it"):
        lk = TrajectoryLookup(sim_database)
    q = _queries(ref)
    _same(lk.impact_arrays(**q), ref.impact_arrays(**q))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the rebuilt file is good again
        again = TrajectoryLookup(sim_database)
    _same(again.impact_arrays(**q), ref.impact_arrays(**q))


# --------------------------------------------------------------------------
# A cache folder others may write is refused; the folder is made private
# --------------------------------------------------------------------------

def _poisoned_cache(database, cache):
    """The cache file of ``database`` holding a consistent but wrong table (as someone who can write the
    folder could plant it)."""
    path = _cached_file(database, cache)
    bad = np.array(np.load(path, allow_pickle=False))
    bad[bad != 0] += 0.3
    assert lookup_cache.store_table(path, bad) == path
    return path


@pytest.mark.parametrize("folder", ["root", "lookup"])
@pytest.mark.parametrize("how", ["group-writable", "world-writable", "owned by another user"])
def test_a_cache_folder_others_may_write_is_refused_with_one_warning(sim_database, cache, folder, how):
    ref = TrajectoryLookup(sim_database, cache=False)
    path = _poisoned_cache(sim_database, cache)
    f = cache.parent if folder == "root" else cache
    if how == "owned by another user":
        if os.geteuid() != 0:
            pytest.skip("changing a folder's owner needs root")
        os.chown(f, os.geteuid() + 4242, -1)
        want = rf"{re.escape(str(f))} is owned by uid {os.geteuid() + 4242}"
    else:
        os.chmod(f, 0o770 if how == "group-writable" else 0o777)
        want = rf"{re.escape(str(f))} has mode 0o7[0-7][0-7]: group or others may write it"
    planted = path.read_bytes()
    with pytest.warns(RuntimeWarning, match=want + ".*cache is off"):
        lk = TrajectoryLookup(sim_database)
    q = _queries(ref)
    _same(lk.impact_arrays(**q), ref.impact_arrays(**q))  # the planted table is not used
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once
        TrajectoryLookup(sim_database)
    assert path.read_bytes() == planted and sorted(p.name for p in cache.iterdir()) == sorted(
        [path.name, path.with_suffix(".json").name])  # the table and its list of database paths, written before


def test_the_cache_folder_is_created_private(sim_database, tmp_path, monkeypatch):
    root = tmp_path / "new" / "cache"
    monkeypatch.setenv("TRAJDB_CACHE_DIR", str(root))
    old = os.umask(0)
    try:
        TrajectoryLookup(sim_database)
    finally:
        os.umask(old)
    assert [stat.S_IMODE(p.stat().st_mode) for p in (root, root / "lookup")] == [0o700, 0o700]
    assert len(list((root / "lookup").glob("*.npy"))) == 1


# --------------------------------------------------------------------------
# Temporaries: exclusive, unpredictable, never through a planted link
# --------------------------------------------------------------------------

def test_a_lookup_never_writes_through_links_planted_at_temporary_names(sim_database, cache, victim):
    ref = TrajectoryLookup(sim_database, cache=False)
    path = lookup_cache.table_path(sim_database)
    links = _plant_links(path, victim)
    path.symlink_to(victim)  # and at the table's own name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the link at the table's name is reported as unreadable
        lk = TrajectoryLookup(sim_database)
    assert victim.read_bytes() == b"precious, not a table\n"
    assert path.is_file() and not path.is_symlink()
    assert all(link.is_symlink() for link in links if link.name.endswith(f"-{os.getpid()}"))  # left alone
    q = _queries(ref)
    _same(lk.impact_arrays(**q), ref.impact_arrays(**q))
    _same(TrajectoryLookup(sim_database).impact_arrays(**q), ref.impact_arrays(**q))


def test_write_netcdf_never_writes_through_links_planted_at_temporary_names(tmp_path, victim):
    out = tmp_path / "out" / "o.nc"
    _plant_links(out, victim)
    io.write_netcdf(xr.Dataset({"a": ("t", [1.0, 2.0])}), out, title="t")
    assert victim.read_bytes() == b"precious, not a table\n"
    assert out.is_file() and not out.is_symlink()
    with xr.open_dataset(out) as ds:
        assert ds.a.values.tolist() == [1.0, 2.0]


def test_a_kept_flux_map_run_never_writes_through_planted_links(tmp_path, victim, monkeypatch):
    from trajdb.studies import flux_map_tasks

    summary = {"Q": 1.5, "Q_se": 0.01, "n_airborne": np.arange(3.0), "n_airborne_se": 0.1, "ustar_surface": 0.4,
               "steady_state": 1.0, "stop_reason": "t_final", "wall_time": 0.1, "level": 0.0, "tau_p": 0.2}
    monkeypatch.setattr(flux_map_tasks, "run_once", lambda config, overrides, seed: dict(summary))
    kept = tmp_path / "alg1" / "run.npz"
    _plant_links(kept, victim)
    first = flux_map_tasks.alg1_task(None, {}, 0, kept)
    assert victim.read_bytes() == b"precious, not a table\n"
    assert first["reused"] == 0 and kept.is_file() and not kept.is_symlink()
    second = flux_map_tasks.alg1_task(None, {}, 0, kept)
    assert second["reused"] == 1 and second["Q"] == 1.5 and second["stop_reason"] == "t_final"


def test_atomic_path_creates_a_new_file_exclusively_and_skips_a_planted_name(tmp_path, victim, monkeypatch):
    target = tmp_path / "x.nc"
    a, b = io.atomic_path(target), io.atomic_path(target)
    assert a != b and a.is_file() and b.is_file() and not a.is_symlink()
    draws = iter(["0123456789abcdef", "fedcba9876543210"])
    monkeypatch.setattr(io.secrets, "token_hex", lambda n: next(draws))
    planted = tmp_path / f".x.nc.tmp-0123456789abcdef-{os.getpid()}"
    planted.symlink_to(victim)
    c = io.atomic_path(target)
    assert c.name == f".x.nc.tmp-fedcba9876543210-{os.getpid()}" and c.is_file() and not c.is_symlink()
    assert planted.is_symlink() and victim.read_bytes() == b"precious, not a table\n"


def test_stale_temporaries_of_both_name_schemes_are_cleaned(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    target = tmp_path / "x.nc"
    stale = [tmp_path / f".x.nc.tmp-{dead}", tmp_path / f".x.nc.tmp-0a1b2c3d4e5f6a7b-{dead}"]
    alive = tmp_path / f".x.nc.tmp-0a1b2c3d4e5f6a7b-{os.getppid()}"
    for f in stale + [alive]:
        f.write_text("half")
    mine = io.atomic_path(target)
    assert not any(f.exists() for f in stale) and alive.exists() and mine.exists()
    assert io.clean_stale_temps(target) == []


# --------------------------------------------------------------------------
# A cache file truncated under a running lookup
# --------------------------------------------------------------------------

_TRUNCATE_AND_QUERY = """
import os, sys
import numpy as np
from trajdb.surrogate import TrajectoryLookup
db, table, out = sys.argv[1:]
lk = TrajectoryLookup(db)
print(lk.table_source, flush=True)
os.truncate(table, os.path.getsize(table) // 2)  # by someone else, while this lookup has it open
rng = np.random.default_rng(3)
r = lk.ranges()
n = 2000
q = {"e1": np.exp(rng.uniform(*np.log(r["e1"]), n)), "theta1": rng.uniform(*r["theta1"], n),
     "phi1": rng.uniform(-90, 90, n), "d": rng.uniform(*r["d"], n), "ustar": rng.uniform(*r["ustar"], n),
     "z0": np.full(n, r["z0"][0])}
np.savez(out, **lk.impact_arrays(**q))
"""


@pytest.mark.slow  # a fresh process (~6 s)
def test_a_cache_file_truncated_while_in_use_does_not_crash_the_lookup(sim_database, cache, tmp_path):
    ref = TrajectoryLookup(sim_database, cache=False)
    path = _cached_file(sim_database, cache)
    out = tmp_path / "answers.npz"
    proc = subprocess.run([sys.executable, "-c", _TRUNCATE_AND_QUERY, str(sim_database), str(path), str(out)],
                          capture_output=True, text=True, env={**os.environ}, timeout=300)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    with np.load(out) as got:
        _same(dict(got), ref.impact_arrays(**_queries(ref)))
    with pytest.warns(RuntimeWarning, match=rf"lookup cache {re.escape(str(path))} .*rebuilding it"):
        TrajectoryLookup(sim_database)  # the truncated file is found and replaced


def test_the_checksum_is_the_sum_and_the_position_weighted_sum_of_the_words(monkeypatch):
    table = np.random.default_rng(0).standard_normal((40, 8))
    words = [int(w) for w in table.reshape(-1).view("<u8")]
    want = (sum(words) % 2**64, sum((i + 1) * w for i, w in enumerate(words)) % 2**64)
    assert lookup_cache.checksum(table) == want
    monkeypatch.setattr(lookup_cache, "_CHUNK", 7)  # taken on piece by piece, as the file is read
    monkeypatch.setattr(lookup_cache, "_weights", [])
    assert lookup_cache.checksum(table) == want
    swapped = table.copy()
    swapped[3, [2, 3]] = swapped[3, [3, 2]]
    flipped = table.copy()
    flipped.reshape(-1).view("<u8")[100] ^= 1
    assert len({want, lookup_cache.checksum(swapped), lookup_cache.checksum(flipped)}) == 3


def test_a_temporary_that_cannot_be_made_is_reported_by_the_target(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    target = blocker / "sub" / "o.nc"
    with pytest.raises(OSError) as err:
        io.atomic_path(target)
    assert err.value.filename == str(target) and ".tmp-" not in str(err.value)
    assert str(io.output_error(target, err.value)) == f"cannot write {target}: Not a directory"
