"""The lookup's packed table on disk, memory-mapped: built once per database, shared by every process.

:class:`trajdb.surrogate.TrajectoryLookup` interpolates in a packed table
(eight channels of a node on one 64-byte line, ~100 MB for
``data/surrogate.nc``) computed from the database's outputs.  Computing it
reads and decompresses the whole file (~2 s), and each process that does so
holds its own copy.  So the first process to open a database writes the
table to a cache file (``.npy``, written to a temporary name and renamed),
and every lookup of that database, in this or any other process, maps the
file read-only: the operating system keeps one copy in its page cache for
all of them (the worker processes of a sweep share it), only the pages a
process touches are read (a run at one d and u* reads a few of them), and
opening the database takes ~0.1 s.

The cache file is named by the database's real path, size, modification
time and inode and by :data:`TABLE_FORMAT`, so a rebuilt database gets a new
table (the old one of the same path is removed).  The folder is
``$TRAJDB_CACHE_DIR``, else ``$XDG_CACHE_HOME/trajdb``, else
``~/.cache/trajdb`` (``lookup/`` inside); ``TRAJDB_CACHE_DIR=none`` turns the
cache off (every lookup then builds a private table, as before).  A cache
that cannot be written is reported once and skipped; an unreadable or
foreign cache file is rebuilt.
"""

from __future__ import annotations

import hashlib
import logging
import os
import warnings
from pathlib import Path

import numpy as np

__all__ = ["CACHE_ENV", "TABLE_FORMAT", "cache_dir", "table_path", "load_table", "store_table"]

log = logging.getLogger(__name__)

CACHE_ENV = "TRAJDB_CACHE_DIR"
#: Version of the packed table (its channels, their order and scaling): change it when they change.
TABLE_FORMAT = "trajdb-lookup-table-1"

_warned: set[str] = set()


def _warn_once(key: str, msg: str) -> None:
    if key not in _warned:
        _warned.add(key)
        warnings.warn(msg, RuntimeWarning, stacklevel=3)


def cache_dir() -> Path | None:
    """The folder of the lookup tables, or None when the cache is off (``TRAJDB_CACHE_DIR=none``)."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        if env.strip().lower() in ("", "none", "off", "0"):
            return None
        return Path(env).expanduser() / "lookup"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "trajdb" / "lookup"


def table_path(database) -> Path | None:
    """The cache file of the packed table of the database at ``database`` (None: cache off)."""
    folder = cache_dir()
    if folder is None:
        return None
    real = Path(database).resolve()
    st = real.stat()
    who = hashlib.sha256(str(real).encode()).hexdigest()[:12]
    what = hashlib.sha256(f"{TABLE_FORMAT}|{st.st_size}|{st.st_mtime_ns}|{st.st_ino}".encode()).hexdigest()[:16]
    return folder / f"{who}-{what}.npy"


def load_table(path: Path | None, shape: tuple[int, int]) -> np.ndarray | None:
    """The cached table at ``path`` mapped read-only, if it is there and of ``shape`` (float64, C order);
    else None (a foreign or damaged file is reported and will be replaced)."""
    if path is None or not path.is_file():
        return None
    try:
        table = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as exc:
        _warn_once(str(path), f"lookup cache {path} is unreadable ({exc}); rebuilding it")
        return None
    if table.shape != tuple(shape) or table.dtype != np.float64 or not table.flags.c_contiguous:
        _warn_once(str(path), f"lookup cache {path} holds a {table.dtype} array of shape {table.shape}, "
                              f"not float64 {tuple(shape)}; rebuilding it")
        return None
    if table.ctypes.data % 64:  # the kernels want one node per cache line
        return None
    return table


def store_table(path: Path | None, table: np.ndarray) -> Path | None:
    """Write ``table`` to ``path`` (atomically) and remove the stale tables of the same database.
    Returns the path, or None when the cache is off or cannot be written (reported once)."""
    if path is None:
        return None
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            np.save(f, np.ascontiguousarray(table), allow_pickle=False)
        os.replace(tmp, path)
    except OSError as exc:
        _warn_once(str(path.parent), f"lookup cache folder {path.parent} cannot be written ({exc}); each "
                                     f"process builds its own table (set {CACHE_ENV} to a writable folder, "
                                     f"or to 'none')")
        try:
            tmp.unlink()
        except OSError:
            pass
        return None
    who = path.name.split("-", 1)[0]
    for old in path.parent.glob(f"{who}-*.npy"):
        if old != path:
            try:
                old.unlink()
            except OSError:
                pass
    return path
