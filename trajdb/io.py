"""Files in and out: NetCDF with provenance (written atomically), tables, and TOML text.

Every file trajdb writes says how it was made (CONVENTIONS.md, item 4):
``Conventions``, ``title``, ``history``, ``date_created``, the trajdb
version and git commit, plus whatever the caller adds (method, constants,
setup as TOML text, seed).  Files are written to a temporary name beside the
target and renamed, so a target path never holds a half-written file.
"""

from __future__ import annotations

import datetime as _dt
import errno
import functools
import os
import secrets
import subprocess
import sys
import threading
import tomllib
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import tomli_w
import xarray as xr

from trajdb._version import __version__

__all__ = ["provenance_attrs", "write_netcdf", "write_table", "write_text", "git_commit", "atomic_path", "read_toml", "to_toml",
           "to_toml_line", "check_output_path", "check_output_folder", "clean_stale_temps", "output_error", "prepare_parts_folder",
           "NETCDF_LOCK", "netcdf_locked"]


@functools.lru_cache(maxsize=1)
def git_commit() -> str:
    """Commit of the trajdb source tree, or "unknown" outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def provenance_attrs(title: str, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Global attributes common to every trajdb output file."""
    now = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    attrs: dict[str, Any] = {
        "Conventions": "CF-1.11",
        "title": title,
        "institution": "trajdb",
        "source": f"trajdb {__version__}",
        "history": f"{now} created by: {' '.join(sys.argv) or 'python'}",
        "date_created": now,
        "trajdb_version": __version__,
        "trajdb_git_commit": git_commit(),
        "references": "reference thesis: A Particle-Based Analysis of the Saltation Process",
    }
    for k, v in (extra or {}).items():
        attrs[k] = _attr_value(v)
    return attrs


def _attr_value(v):
    if isinstance(v, bool):
        return int(v)
    if v is None:
        return "none"
    if isinstance(v, (int, float, str, np.integer, np.floating, np.ndarray)):
        return v
    return str(v)


def atomic_path(path: Path) -> Path:
    """A new, empty temporary sibling of ``path`` (same folder, so the final rename is atomic), for the
    caller to write and rename over ``path``.

    Its name, ``.<name>.tmp-<random>-<pid>``, cannot be guessed, and it is created exclusively
    (``O_CREAT | O_EXCL | O_NOFOLLOW``, permissions as the umask allows): a file or a symbolic link
    planted at that name is never opened or followed, another name is drawn.  The folder is created
    when missing.  Temporary siblings left by a process that no longer runs (killed while writing) are
    removed first (:func:`clean_stale_temps`).  Raises ``OSError`` when the folder cannot be written.
    """
    path = Path(path)
    clean_stale_temps(path)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            tmp = path.with_name(f".{path.name}.tmp-{secrets.token_hex(8)}-{os.getpid()}")
            try:
                os.close(os.open(tmp, flags, 0o666))
            except FileExistsError:
                continue
            return tmp
    except OSError as exc:  # named by the target, not by the hidden temporary
        if exc.errno is None:
            raise
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(path))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def clean_stale_temps(path) -> list[Path]:
    """Remove the temporary siblings of ``path`` (``.<name>.tmp-<random>-<pid>``, or ``.<name>.tmp-<pid>``
    of earlier versions) whose process is gone; returns what was removed."""
    path = Path(path)
    removed = []
    try:
        candidates = list(path.parent.glob(f".{path.name}.tmp-*"))
    except OSError:
        return removed
    for f in candidates:
        pid = f.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            try:
                f.unlink()
                removed.append(f)
            except OSError:
                pass
    return removed


def output_error(path, exc: BaseException) -> OSError:
    """An ``OSError`` whose one-line message names ``path`` and the cause (for a failed write)."""
    cause = getattr(exc, "strerror", None) or " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, RuntimeError) and "HDF" in str(exc):
        cause += " (disk full, or the folder not writable?)"
    return OSError(f"cannot write {path}: {cause}")


def _check_writable_folder(folder: Path, option: str, named: Path) -> None:
    """``folder`` is a writable folder or can be made: its nearest existing ancestor is a writable folder."""
    while not folder.exists() and folder.parent != folder:  # False also below a file (ENOTDIR)
        folder = folder.parent
    if not folder.is_dir():
        raise ValueError(f"{option} {str(named)!r}: {str(folder)!r} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PermissionError(f"{option} {str(named)!r}: the folder {str(folder)!r} is not writable")


def check_output_folder(path, option: str = "--out-dir") -> Path:
    """An output folder that can be written: an existing writable folder, or one that can be made (its nearest
    existing ancestor is a writable folder).  Nothing is created.  ``ValueError``/``PermissionError`` naming
    ``option`` otherwise."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {str(path)!r} is a file, not a folder")
    _check_writable_folder(path, option, path)
    return path


def check_output_path(path, option: str = "--out", suffixes: tuple[str, ...] = (".nc",),
                      overwrite: bool = False, exists_ok: bool = False) -> Path:
    """The one output-file policy of every command: a file (not a folder) with one of ``suffixes``, in a
    folder that can be written or made (:func:`check_output_folder`; nothing is created), refused if it
    exists unless ``overwrite`` (or ``exists_ok``: a file read back first, a checkpoint).
    ``ValueError``/``OSError`` naming ``option`` otherwise."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{option} {str(path)!r} is a directory; give a file name ending in {' or '.join(suffixes)}")
    if suffixes and path.suffix not in suffixes:
        raise ValueError(f"{option} {str(path)!r}: use a file name ending in {' or '.join(suffixes)}")
    _check_writable_folder(path.parent, option, path)
    if path.exists() and not (overwrite or exists_ok):
        raise FileExistsError(f"{option} {str(path)!r} already exists; pass --overwrite to replace it")
    return path


def write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (a temporary sibling, then a rename): never a half-written file."""
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = atomic_path(path)
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        raise output_error(path, exc) from None
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
    return path


def _manifest_differences(old, new, prefix: str = "") -> list[str]:
    """The dotted keys at which two manifests differ (nested tables compared key by key)."""
    if not (isinstance(old, dict) and isinstance(new, dict)):
        return [prefix.rstrip(".") or "manifest"]
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if a != b:
            out += (_manifest_differences(a, b, f"{prefix}{k}.") if isinstance(a, dict) and isinstance(b, dict)
                    else [prefix + k])
    return out


def prepare_parts_folder(parts, manifest: Mapping[str, Any], *, made: str = "parts", setup: str = "setup",
                         hint: str = "", then: str | None = None, restart: bool = False, notify=None) -> None:
    """The folder of a resumable job's finished pieces (a build's parts, a sweep's runs), checked or created.

    It holds ``manifest.json`` (what the pieces were made with): an existing folder without one is refused in
    one line; one with another manifest is refused in one line naming the fields that differ (``hint``, then
    ``then``: what to do, by default "Delete <parts> to start again") rather than mixed, or, with ``restart``,
    emptied and started again (said through ``notify``).  A new folder is created with the manifest.
    """
    import json
    import shutil

    parts = Path(parts)
    mpath = parts / "manifest.json"
    want = json.loads(json.dumps(manifest))
    if parts.exists():
        if not mpath.exists():
            raise FileExistsError(f"{parts} exists but holds no manifest.json: it is not a trajdb {made} folder; "
                                  "remove it or choose another output path")
        try:
            old = json.loads(mpath.read_text())
        except (OSError, ValueError):
            old = None
        if old == want:
            return
        diff = _manifest_differences(old, want)
        names = ", ".join(diff[:8]) + (f" and {len(diff) - 8} more" if len(diff) > 8 else "")
        if not restart:
            raise ValueError(f"the finished {made} in {parts} were made with a different {setup} (differs in: "
                             f"{names}); refusing to mix them. {hint}{then or f'Delete {parts} to start again'}")
        if notify is not None:
            notify(f"the finished {made} in {parts} were made with a different {setup} (differs in: {names}): "
                   "discarded, starting again")
        try:
            shutil.rmtree(parts)
        except OSError as exc:
            raise output_error(parts, exc) from None
    try:
        parts.mkdir(parents=True)
        write_text(mpath, json.dumps(want, indent=1, sort_keys=True))
    except OSError as exc:
        raise output_error(parts, exc) from None


# --------------------------------------------------------------------------
# NetCDF under threads
# --------------------------------------------------------------------------

class _ProcessLock:
    """A re-entrant lock shared by every thread of this process; pickled as "this process's lock".

    The HDF5 library under netCDF4 is not thread-safe, and xarray takes its own lock only around the
    data reads of a file it opened, not around opening it, its metadata or another writer.
    """

    _lock = threading.RLock()

    def acquire(self, blocking: bool = True, timeout: float = -1) -> bool:
        return self._lock.acquire(blocking, timeout)

    def release(self) -> None:
        self._lock.release()

    def __enter__(self):
        self._lock.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self._lock.release()

    def __reduce__(self):
        return "NETCDF_LOCK"  # unpickled as the module attribute: the lock of the receiving process


#: Held around every NetCDF open, read, write and close in trajdb (:func:`write_netcdf`,
#: :func:`trajdb.database.open_database` and the reads of the file it returns, the build's database file),
#: so that threads of one process (``--scheduler threads``) never call HDF5 at the same time.
NETCDF_LOCK = _ProcessLock()


def netcdf_locked(fn):
    """``fn`` run holding :data:`NETCDF_LOCK` (also around xarray's first, lazy, imports of dask and
    distributed, which are not thread-safe either)."""
    @functools.wraps(fn)
    def locked(*args, **kwargs):
        with NETCDF_LOCK:
            return fn(*args, **kwargs)
    return locked


@netcdf_locked
def write_netcdf(ds: xr.Dataset, path, *, title: str, extra_attrs: Mapping[str, Any] | None = None,
                 encoding: Mapping[str, Any] | None = None, compute: bool = True) -> Path:
    """Write ``ds`` with provenance to ``path`` atomically (NetCDF4, netCDF4 engine)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(path, exc) from None
    ds = ds.copy()
    ds.attrs = {**{k: _attr_value(v) for k, v in ds.attrs.items()}, **provenance_attrs(title, extra_attrs)}
    _no_fill_on_coordinates(ds)
    tmp = None
    try:
        tmp = atomic_path(path)
        ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=dict(encoding or {}))
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:  # netCDF4 reports a full disk as RuntimeError "NetCDF: HDF error"
        raise output_error(path, exc) from None
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
    return path


def _no_fill_on_coordinates(ds: xr.Dataset) -> None:
    """No ``_FillValue`` on the coordinate variables of ``ds`` (a copy) and on their bounds: CF §2.5.1 and
    §7.1 allow no missing values there, and xarray gives every float variable a NaN ``_FillValue``."""
    coords = [k for k in ds.dims if k in ds.variables]
    for k in list(coords):
        v = ds.variables[k]
        coords += [b for b in (v.encoding.get("bounds"), v.attrs.get("bounds")) if b in ds.variables]
    for k in coords:
        ds.variables[k].encoding["_FillValue"] = None


def write_table(outdir, stem: str, markdown: str, rows: list[dict], provenance: Mapping[str, Any]) -> list[Path]:
    """Write a table as ``<stem>.md`` (the given Markdown) and ``<stem>.csv`` (``rows``,
    preceded by ``# key: value`` provenance lines), each atomically.  Returns both paths."""
    import csv

    outdir = Path(outdir)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(outdir, exc) from None
    md = write_text(outdir / f"{stem}.md", markdown)
    csv_path = outdir / f"{stem}.csv"
    tmp = None
    try:
        tmp = atomic_path(csv_path)
        with open(tmp, "w", newline="") as f:
            for k, v in provenance.items():
                f.write(f"# {k}: {v}\n")
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, csv_path)
    except OSError as exc:
        raise output_error(csv_path, exc) from None
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
    return [md, csv_path]


# --------------------------------------------------------------------------
# TOML: the one reader and writer of setups and grids
# --------------------------------------------------------------------------

#: Deepest nesting of tables and lists a TOML file may have (a setup needs about four levels).
MAX_TOML_DEPTH = 64


def _toml_depth(doc) -> int:
    """How deeply tables and lists nest in ``doc`` (1 for a flat table), counted without recursion."""
    deepest, stack = 0, [(doc, 1)]
    while stack:
        node, depth = stack.pop()
        deepest = max(deepest, depth)
        if depth > MAX_TOML_DEPTH:
            break
        children = node.values() if isinstance(node, dict) else node
        stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))
    return deepest


def read_toml(path, what: str = "setup file") -> dict:
    """The TOML file at ``path`` as a dict; ``FileNotFoundError``/``ValueError`` naming it otherwise
    (also for tables and lists nested deeper than :data:`MAX_TOML_DEPTH`)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} {str(path)!r} does not exist")
    too_deep = f"{path}: nested too deeply (tables and lists more than {MAX_TOML_DEPTH} levels deep)"
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: {exc}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text (TOML) file") from None
    except RecursionError:
        raise ValueError(too_deep) from None
    if _toml_depth(doc) > MAX_TOML_DEPTH:
        raise ValueError(too_deep)
    return doc


def _plain(v):
    """Python scalars, lists and dicts that tomli-w writes (numpy scalars and tuples converted)."""
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if isinstance(v, (str, Path)):
        return str(v)
    raise ValueError(f"cannot write {v!r} ({type(v).__name__}) as a TOML value")


def to_toml(doc: Mapping[str, Any]) -> str:
    """A nested mapping of scalars and lists as TOML text (exact round trip through ``tomllib``).

    Written by the maintained ``tomli-w``; numpy scalars, tuples and paths are
    converted first.
    """
    return tomli_w.dumps(_plain(doc))


def to_toml_line(key: str, value, comment: str | None = None) -> str:
    """``key = value`` as one TOML line (values written by tomli-w), with a trailing ``# comment``."""
    def text(v):
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(text(x) for x in v) + "]"
        return tomli_w.dumps({"v": _plain(v)}).strip()[len("v = "):]

    line = f"{tomli_w.dumps({key: 0}).split(' = ')[0]} = {text(value)}"
    return f"{line}  # {comment}" if comment else line
