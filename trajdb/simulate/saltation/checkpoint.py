"""Checkpoints of Algorithm 1 in a data format: a NumPy ``.npz`` archive with a format tag, no pickles.

A checkpoint holds a run's whole state (:meth:`SaltationSimulation.state_dict`):
the arrays (particle table, records, accumulators, recorded flights) as
arrays, everything else (step index, counters, the Generator's state, the
setup as TOML text, the seed) as one JSON text entry ``meta`` that starts
with ``"format": "trajdb-saltation-checkpoint"``.  Loading never executes
anything (``allow_pickle=False``); a file that is not such an archive, or one
of another format version, is refused with one line.  Files are written to a
temporary sibling, flushed to disk and renamed, so a checkpoint path only
ever holds a whole checkpoint.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from trajdb.io import atomic_path, output_error

__all__ = ["FORMAT", "FORMAT_VERSION", "save_checkpoint", "load_checkpoint"]

FORMAT = "trajdb-saltation-checkpoint"
FORMAT_VERSION = 2
_ARRAYS = ("S", "acc", "accd")
_GROUPS = ("records", "flights", "ejections", "feedback")


def _pack(state: dict, seed: int) -> dict[str, np.ndarray]:
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "seed": int(seed)}
    arrays: dict[str, np.ndarray] = {}
    for k, v in state.items():
        if k in _ARRAYS:
            arrays[k] = np.asarray(v)
        elif k in _GROUPS:
            for name, value in v.items():
                if isinstance(value, list):  # lists of batches: stored concatenated (same content)
                    value = np.concatenate(value) if value else np.empty(0)
                arrays[f"{k}/{name}"] = np.asarray(value)
        else:
            meta[k] = v
    arrays["meta"] = np.array(json.dumps(meta))
    return arrays


def save_checkpoint(path, state: dict, seed: int) -> Path:
    """Write ``state`` (a :meth:`SaltationSimulation.state_dict`) and the run's seed to ``path``."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"checkpoint {str(path)!r} is a directory")
    tmp = atomic_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as fh:
            np.savez(fh, **_pack(state, seed))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise output_error(path, exc) from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def load_checkpoint(path, seed: int | None = None) -> dict:
    """The state written by :func:`save_checkpoint` (lists of batches come back as one-element lists).

    Raises ``ValueError`` if the file is not a trajdb checkpoint (of this
    format version) or was written with another seed than ``seed``.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"][()]))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise KeyError("format")
            state = {k: v for k, v in meta.items() if k not in ("format", "format_version")}
            groups: dict[str, dict] = {g: {} for g in _GROUPS}
            for name in z.files:
                if name in _ARRAYS:
                    state[name] = z[name]
                elif "/" in name:
                    g, key = name.split("/", 1)
                    groups[g][key] = z[name]
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError, EOFError):
        raise ValueError(f"{str(path)!r} is not a trajdb checkpoint") from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"checkpoint {str(path)!r} has format version {meta.get('format_version')!r}; "
                         f"this trajdb reads {FORMAT_VERSION}")
    state["records"] = groups["records"]
    state["flights"] = {k: [v] if v.size else [] for k, v in groups["flights"].items()}
    state["ejections"] = {k: [v] if v.size else [] for k, v in groups["ejections"].items()}
    state["feedback"] = groups["feedback"]
    if seed is not None and state.get("seed") != seed:
        raise ValueError(f"checkpoint {str(path)!r} was written with seed {state.get('seed')!r}, not {seed!r}")
    return state
