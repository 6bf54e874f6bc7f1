"""The lookup's packed table on disk: built once per database, checked and read by every process.

:class:`trajdb.surrogate.TrajectoryLookup` interpolates in a packed table
(eight channels of a node on one 64-byte line, ~310 MiB for
``data/surrogate.nc``) computed from the database's outputs.  Computing it
reads and decompresses the whole file (~2 s).  So the first process to open a
database writes the table to a cache file, and every later lookup of that
database, in this or any other process, reads it from there (~0.05 s for
``data/surrogate.nc``, mostly from the operating system's page cache).

The file is an ``.npy`` array followed by a trailer holding its length and
checksum (:data:`TRAILER`, :func:`checksum`: the sum and the position-weighted
sum of the table's 8-byte words, modulo 2**64, in the manner of Fletcher's;
about half the time of ``zlib.crc32``).  On open the whole table is read into
private memory and its checksum compared; a table that does not match
(changed or damaged since it was written), or of another shape or type, is
reported once and rebuilt, never used.  The checksum finds damage and edits;
it is not a signature: what keeps others from planting a matching table is
the folder check below.

The table is read, not memory-mapped: a mapped file truncated while mapped
(by another program, or a cache cleaner) kills the process with a bus error,
and a mapped file edited after the check would be used unchecked.  The price
is that each process holds its own copy (~310 MiB for ``data/surrogate.nc``;
the worker processes of a sweep no longer share one), and that opening reads
the whole table rather than the pages a run touches.

The cache file is named by the database's *content*, not its path
(:func:`content_key`): copies, links and other paths to the same file share one
table.  Hashed (SHA-256, with :data:`TABLE_FORMAT`): the file's size; its global
attributes (the provenance every trajdb database carries: creation time to the
second, command, commit, grid, the build's timings); and 18 blocks of its bytes
-- the first and last MiB (HDF5 superblock, headers, chunk indexes) and 16
blocks of 64 KiB spread evenly between (a few ms).  Enough because a database
is written once, whole, and renamed into place (``trajdb build``): a rebuild
changes its attributes and bytes, another database differs in all of them.
Not a signature of every byte: an edit in place keeping size and attributes and
touching no sampled block would reuse the old table (trajdb never writes so;
``trajdb cache clear`` drops tables).

The tables are kept under a size cap (``$TRAJDB_CACHE_MAX``: bytes, ``500M``, ``2G``; default
:data:`DEFAULT_MAX_BYTES`): after a write the least recently used go first (a table's modification time is its
last use), never the one just written.  A ``.json`` beside each names the database paths it was opened through;
:func:`cache_entries` lists them (``trajdb cache info``), :func:`clear_cache` removes all or one.
The folder is
``$TRAJDB_CACHE_DIR``, else ``$XDG_CACHE_HOME/trajdb``, else
``~/.cache/trajdb`` (``lookup/`` inside); ``TRAJDB_CACHE_DIR=none`` turns the
cache off (every lookup then builds a private table).  The folder and its
``lookup/`` are created private (mode 0o700); one that is not owned by this
user, or that group or others may write, is refused with a warning (each
lookup then builds its own table), as is a cache that cannot be written.
Tables are written to an exclusively created temporary of unpredictable name
(:func:`trajdb.io.atomic_path`) and renamed, and opened without following
symbolic links.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import stat
import struct
import warnings
from pathlib import Path

import numpy as np

from trajdb.io import atomic_path

__all__ = ["CACHE_ENV", "MAX_ENV", "DEFAULT_MAX_BYTES", "TABLE_FORMAT", "TRAILER", "cache_dir", "content_key",
           "table_path", "checksum", "load_table", "store_table", "values_checked", "mark_values_checked",
           "cache_max_bytes", "cache_entries", "clear_cache"]

log = logging.getLogger(__name__)

CACHE_ENV = "TRAJDB_CACHE_DIR"
#: The size cap of the lookup tables: bytes, or a number with K, M, G or T (powers of 1024).
MAX_ENV = "TRAJDB_CACHE_MAX"
DEFAULT_MAX_BYTES = 2 * 1024**3
_TABLE_PREFIX = "table-"
_BLOCK, _N_BLOCKS, _END = 1 << 16, 16, 1 << 20  # content_key: 16 blocks of 64 KiB, and the first and last MiB
#: Version of the cache file (the table's channels, their order and scaling, the order of its rows -- the
#: z0 slabs outermost since version 3 -- and the trailer): change it when they change.
TABLE_FORMAT = "trajdb-lookup-table-3"
#: After the ``.npy`` data: a marker, the number of data bytes and their :func:`checksum`.
TRAILER = struct.Struct("<8sQQQ")
_MARK = b"TRJDBSUM"
_CHUNK = 1 << 19  # words read and summed at a time (4 MiB: they stay in the CPU cache)
_MASK = (1 << 64) - 1
_weights: list[np.ndarray] = []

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


def _private_folder(folder: Path) -> Path | None:
    """``folder`` and its parent (the cache root), created with mode 0o700 when missing, if both are
    folders owned by this user that group and others cannot write; else None (reported once)."""
    off = "; the lookup cache is off in this process (each lookup builds its own table)"
    try:
        folder.parent.parent.mkdir(parents=True, exist_ok=True)
        for f in (folder.parent, folder):
            try:
                f.mkdir(mode=0o700)
            except FileExistsError:
                pass
        sts = [(f, f.stat()) for f in (folder.parent, folder)]
    except OSError as exc:
        _warn_once(str(folder), f"lookup cache folder {folder} cannot be written ({exc}){off} (set {CACHE_ENV} "
                                f"to a writable folder, or to 'none')")
        return None
    for f, st in sts:
        if not stat.S_ISDIR(st.st_mode):
            _warn_once(str(folder), f"lookup cache folder {f} cannot be written (not a folder){off}")
            return None
        if st.st_uid != os.geteuid():
            _warn_once(str(folder), f"lookup cache folder {f} is owned by uid {st.st_uid}, not by this user "
                                    f"(uid {os.geteuid()}): refused{off}")
            return None
        if st.st_mode & 0o022:
            _warn_once(str(folder), f"lookup cache folder {f} has mode {stat.S_IMODE(st.st_mode):#o}: group or "
                                    f"others may write it, refused{off} (allowed: not writable by group and "
                                    f"others, e.g. chmod 700)")
            return None
    return folder


def _cache_name(database, kind: str, fields: str) -> tuple[Path, str, str] | None:
    """(folder, who, what) naming a cache entry of the database at ``database``: ``who`` from its real
    path, ``what`` from ``kind`` and the ``fields`` of its ``os.stat`` (``str.format`` names of
    ``st``); None when the cache is off or refused (the folder is created private when missing)."""
    folder = cache_dir()
    if folder is None:
        return None
    real = Path(database).resolve()
    st = real.stat()
    if _private_folder(folder) is None:
        return None
    who = hashlib.sha256(str(real).encode()).hexdigest()[:12]
    what = hashlib.sha256(f"{kind}|{fields.format(st=st)}".encode()).hexdigest()[:16]
    return folder, who, what


def content_key(database, attrs=None) -> str:
    """32 hex digits naming the database's content (see the module docstring for what is hashed and why);
    ``attrs``: its global attributes when the caller has the file open already (else they are read)."""
    real = Path(database).resolve()
    h = hashlib.sha256(f"{TABLE_FORMAT}|".encode())
    if attrs is None:
        try:
            import netCDF4

            with netCDF4.Dataset(real) as nc:
                attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
        except (OSError, ImportError, RuntimeError):  # not NetCDF (a foreign file): its bytes alone
            attrs = {}
    h.update(json.dumps({str(k): str(v) for k, v in attrs.items()}, sort_keys=True).encode())
    with open(real, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        h.update(f"|{size}|".encode())
        starts = [0, max(0, size - _END)] + [int(i * size / (_N_BLOCKS + 1)) for i in range(1, _N_BLOCKS + 1)]
        for i, start in enumerate(starts):
            f.seek(start)
            h.update(f.read(_END if i < 2 else _BLOCK))
    return h.hexdigest()[:32]


_SOURCES: dict[Path, str] = {}  # table file -> the database path it was named for here (for its .json)


def table_path(database, attrs=None) -> Path | None:
    """The cache file of the table of ``database``, named by its content (:func:`content_key`; ``attrs``: as
    there); None: cache off or refused.  Creates the cache folder (private) when missing."""
    folder = cache_dir()
    if folder is None:
        return None
    key = content_key(database, attrs)
    if _private_folder(folder) is None:
        return None
    path = folder / f"{_TABLE_PREFIX}{key}.npy"
    _SOURCES[path] = str(Path(database).resolve())
    return path


def _checked_marker(database) -> Path | None:
    """The marker file saying that the values of the database at ``database``, as it is now (real path,
    device, inode, size, modification and change times), were checked; None when the cache is off or
    refused."""
    name = _cache_name(database, "values", "{st.st_dev}|{st.st_ino}|{st.st_size}|{st.st_mtime_ns}|{st.st_ctime_ns}")
    return None if name is None else name[0] / f"checked-{name[1]}-{name[2]}"


def values_checked(database) -> bool:
    """Whether :func:`mark_values_checked` was called for the database at ``database`` as it is now
    (any change of the file, even one that keeps its modification time, changes its change time)."""
    marker = _checked_marker(database)
    return marker is not None and marker.is_file() and not marker.is_symlink()


def mark_values_checked(database) -> None:
    """Record in the (private) cache folder that the values of ``database`` as it is now were checked, so
    that other processes need not read the whole file again; the markers of its earlier versions go."""
    marker = _checked_marker(database)
    if marker is None:
        return
    try:
        os.close(os.open(marker, os.O_WRONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o600))
    except OSError:
        return
    who = marker.name.split("-")[1]
    for old in marker.parent.glob(f"checked-{who}-*"):
        if old != marker:
            try:
                old.unlink()
            except OSError:
                pass


def _add_words(sums: tuple[int, int], words: np.ndarray, start: int) -> tuple[int, int]:
    """``sums`` of :func:`checksum` taken on over ``words`` (uint64), the ``start``-th word of the table on."""
    if not _weights:
        _weights.append(np.arange(1, _CHUNK + 1, dtype=np.uint64))
    s1, s2 = sums
    for lo in range(0, words.size, _CHUNK):
        w = words[lo:lo + _CHUNK]
        part = int(w.sum(dtype=np.uint64))  # array arithmetic wraps modulo 2**64
        s1 += part
        s2 += (start + lo) * part + int(np.dot(_weights[0][:w.size], w))
    return s1 & _MASK, s2 & _MASK


def checksum(table: np.ndarray) -> tuple[int, int]:
    """The checksum of a C-contiguous float64 ``table``: with ``u_i`` its bytes read as little-endian
    ``uint64`` words, ``(sum of u_i, sum of (i + 1) u_i)``, both modulo 2**64.

    A change of any one word changes the first; most moves and swaps of words change the second.  About
    twice the speed of ``zlib.crc32`` (``benchmarks/bench_cache.py``); not a cryptographic hash."""
    table = np.ascontiguousarray(table, dtype=np.float64)
    return _add_words((0, 0), table.reshape(-1).view("<u8"), 0)


def load_table(path: Path | None, shape: tuple[int, int], empty=np.empty) -> np.ndarray | None:
    """The cached table at ``path``, read into private memory (made read-only), if it is there, of
    ``shape`` (float64, C order) and matches its checksum; else None (a foreign, damaged or changed file
    is reported once and will be replaced).  ``empty(shape)`` allocates the C-contiguous float64 array it
    is read into (the lookup passes its 64-byte aligned allocator)."""
    if path is None or not path.is_file():
        return None
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        _warn_once(str(path), f"lookup cache {path} is unreadable ({exc}); rebuilding it")
        return None
    with open(fd, "rb", buffering=0) as f:
        try:
            version = np.lib.format.read_magic(f)
            read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                           (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            if read_header is None:
                raise ValueError(f"npy format version {version}")
            header = read_header(f)
        except (OSError, ValueError, SyntaxError) as exc:
            _warn_once(str(path), f"lookup cache {path} is unreadable ({exc}); rebuilding it")
            return None
        file_shape, fortran, dtype = header
        if tuple(file_shape) != tuple(shape) or dtype != np.float64 or fortran:
            _warn_once(str(path), f"lookup cache {path} holds a {dtype} array of shape {tuple(file_shape)}, "
                                  f"not float64 {tuple(shape)}; rebuilding it")
            return None
        table = empty(tuple(shape))
        if table.dtype != np.float64 or not table.flags.c_contiguous:
            raise ValueError("empty() must give a C-contiguous float64 array")
        nbytes = table.nbytes
        size = os.fstat(f.fileno()).st_size
        if size != f.tell() + nbytes + TRAILER.size:
            _warn_once(str(path), f"lookup cache {path} has {size} bytes, not {f.tell() + nbytes + TRAILER.size} "
                                  f"(truncated or foreign); rebuilding it")
            return None
        words = table.reshape(-1).view("<u8")
        view = memoryview(words.view(np.uint8))
        sums, done = (0, 0), 0
        while done < nbytes:  # read a piece, then sum it while it is in the CPU cache
            end = min(done + 8 * _CHUNK, nbytes)
            start = done
            while done < end:
                n = f.readinto(view[done:end])
                if not n:
                    break
                done += n
            if done < end:
                break
            sums = _add_words(sums, words[start // 8:end // 8], start // 8)
        trailer = f.read(TRAILER.size)
    if done != nbytes or len(trailer) != TRAILER.size:
        _warn_once(str(path), f"lookup cache {path} is shorter than its header says (truncated); rebuilding it")
        return None
    mark, n_said, *sums_said = TRAILER.unpack(trailer)
    if mark != _MARK or n_said != nbytes or tuple(sums_said) != sums:
        _warn_once(str(path), f"lookup cache {path} does not match its checksum (changed or damaged since it "
                              f"was written); rebuilding it")
        return None
    table.flags.writeable = False
    _note_use(path)
    return table


def store_table(path: Path | None, table: np.ndarray) -> Path | None:
    """Write ``table`` and its checksum to ``path`` (atomically), then keep the cache under its cap (the least
    recently used tables go, :func:`cache_max_bytes`).  Returns the path, or None when the cache is off or
    cannot be written (reported once)."""
    if path is None:
        return None
    table = np.ascontiguousarray(table, dtype=np.float64)
    trailer = TRAILER.pack(_MARK, table.nbytes, *checksum(table))
    tmp = None
    try:
        tmp = atomic_path(path)
        fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
        with open(fd, "wb") as f:
            np.save(f, table, allow_pickle=False)
            f.write(trailer)
        os.replace(tmp, path)
    except OSError as exc:
        _warn_once(str(path.parent), f"lookup cache folder {path.parent} cannot be written ({exc}); each "
                                     f"process builds its own table (set {CACHE_ENV} to a writable folder, "
                                     f"or to 'none')")
        if tmp is not None:
            try:
                tmp.unlink()
            except OSError:
                pass
        return None
    _note_use(path)
    _evict(path)
    return path


# --------------------------------------------------------------------------
# What is cached: its size cap, the list, clearing
# --------------------------------------------------------------------------

def cache_max_bytes() -> int:
    """The size cap of the tables [bytes]: ``$TRAJDB_CACHE_MAX`` (``2G``, ``500M``, bytes), else 2 GiB;
    a bad value is a ``ValueError`` naming it."""
    text = os.environ.get(MAX_ENV, "").strip()
    scale = {"K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4}
    try:
        value = float(text[:-1]) * scale[text[-1].upper()] if text[-1:].upper() in scale else float(text or "nan")
    except ValueError:
        value = math.nan
    if not text:
        return DEFAULT_MAX_BYTES
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{MAX_ENV} = {text!r} is not a size; allowed: bytes >= 0, or a number with K, M, G or T "
                         "(e.g. 2G)")
    return int(value)


def _sidecar(table: Path) -> Path:
    return table.with_suffix(".json")


def _note_use(path: Path) -> None:
    """Mark ``path`` used now (its modification time) and add the database path it was opened through to its
    ``.json``."""
    try:
        os.utime(path)
    except OSError:
        return
    source = _SOURCES.get(path)
    if source is None:
        return
    side = _sidecar(path)
    try:
        info = json.loads(side.read_text()) if side.is_file() and not side.is_symlink() else {}
    except (OSError, ValueError):
        info = {}
    paths = list(info.get("databases", []))
    if source in paths:
        return
    info.update({"format": TABLE_FORMAT, "databases": paths + [source]})
    try:
        tmp = atomic_path(side)
        tmp.write_text(json.dumps(info, indent=1))
        os.replace(tmp, side)
    except OSError:
        pass


def _tables(folder: Path) -> list[Path]:
    """Every table file in ``folder``: content-named, and those of earlier versions (named by path)."""
    return sorted(p for p in folder.glob("*.npy") if p.is_file() and not p.is_symlink())


def _evict(keep: Path) -> list[Path]:
    """Remove the least recently used tables until they fit the cap; never ``keep``.  Returns what went (a bad
    cap is reported once and nothing is removed)."""
    try:
        cap = cache_max_bytes()
    except ValueError as exc:
        _warn_once(MAX_ENV, f"{exc}; the lookup cache is not trimmed")
        return []
    entries = []
    for p in _tables(keep.parent):
        try:
            st = p.stat()
        except OSError:
            continue
        entries.append((st.st_mtime_ns, st.st_size, p))
    total = sum(s for _, s, _ in entries)
    gone = []
    for _, size, p in sorted(entries):
        if total <= cap:
            break
        if p == keep:
            continue
        try:
            p.unlink()
            _sidecar(p).unlink(missing_ok=True)
        except OSError:
            continue
        total -= size
        gone.append(p)
    if gone:
        log.info("lookup cache over %d bytes: removed %d least recently used table(s)", cap, len(gone))
    return gone


def cache_entries() -> list[dict]:
    """The tables of the cache, least recently used first: ``{"path", "key", "bytes", "last_use" (seconds since
    the epoch), "databases" (the paths it was opened through; [] for a table of an earlier version)}``, and
    the number of markers of checked databases as one entry ``{"path": folder, "markers": n}`` (last)."""
    folder = cache_dir()
    if folder is None or not folder.is_dir():
        return []
    rows = []
    for p in _tables(folder):
        st = p.stat()
        side = _sidecar(p)
        try:
            info = json.loads(side.read_text()) if side.is_file() else {}
        except (OSError, ValueError):
            info = {}
        key = p.stem.removeprefix(_TABLE_PREFIX) if p.name.startswith(_TABLE_PREFIX) else ""
        rows.append({"path": p, "key": key, "bytes": st.st_size, "last_use": st.st_mtime,
                     "databases": list(info.get("databases", []))})
    rows.sort(key=lambda r: r["last_use"])
    markers = len([m for m in folder.glob("checked-*") if m.is_file()])
    return rows + [{"path": folder, "markers": markers}]


def clear_cache(which=None) -> list[Path]:
    """Remove every table and marker of the cache, or (``which``: a database file, or a table's key or its
    first 6+ hex digits as ``cache_entries`` gives it) that one database's table.  Returns the removed tables;
    ``ValueError`` when ``which`` names none."""
    folder = cache_dir()
    if folder is None or not folder.is_dir():
        if which is not None:
            raise ValueError(f"the lookup cache is empty; nothing named {str(which)!r} to clear")
        return []
    tables = _tables(folder)
    if which is None:
        targets = tables
        for m in folder.glob("checked-*"):
            m.unlink(missing_ok=True)
    else:
        text = str(which)
        if Path(text).is_file():
            key = content_key(text)
            targets = [p for p in tables if p.stem == f"{_TABLE_PREFIX}{key}"]
        elif len(text) >= 6 and all(c in "0123456789abcdef" for c in text.lower()):
            targets = [p for p in tables if p.stem.removeprefix(_TABLE_PREFIX).startswith(text.lower())]
        else:
            raise ValueError(f"cache clear {text!r}: give a database file or a table's key (trajdb cache info "
                             "lists them)")
        if not targets:
            raise ValueError(f"cache clear {text!r}: no table of it in {folder} (trajdb cache info lists them)")
    for p in targets:
        p.unlink(missing_ok=True)
        _sidecar(p).unlink(missing_ok=True)
    return targets
