"""Default paths, spelt once: the databases and presets that setups and commands use unless told otherwise.

Relative paths are looked up from the working directory first, then from the
root of the source checkout (so ``data/surrogate.nc`` works from any
directory of a checkout).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["REPO_ROOT", "DEFAULT_DATABASE", "TABLE21_DATABASE", "PIPELINES", "resolve_path", "resolve_database",
           "preset_path"]

#: Root of the source checkout this package runs from.
REPO_ROOT = Path(__file__).resolve().parents[1]
#: The database the samplers (and Algorithm 1's validation path) query unless told otherwise.
DEFAULT_DATABASE = "data/surrogate.nc"
#: The Table 2.1 database of ``make database`` (Chapter 2 figures).
TABLE21_DATABASE = "data/table21.nc"
#: Folder of the setups, grids and sweeps.
PIPELINES = "pipelines"


def resolve_path(path) -> Path | None:
    """``path`` as given if it exists, else relative to the repository root if it exists there, else None."""
    p = Path(path)
    if p.exists():
        return p
    if not p.is_absolute() and (REPO_ROOT / p).exists():
        return REPO_ROOT / p
    return None


def resolve_database(path, field: str = "trajectory.database") -> str:
    """A database path that exists (see :func:`resolve_path`), or ``FileNotFoundError`` saying how to get it."""
    p = resolve_path(path)
    if p is None:
        raise FileNotFoundError(f"{field} = {str(path)!r}: the trajectory database does not exist "
                                f"(build it with `make database` or `make surrogate`, or set the trajectory model to 'direct')")
    if p.is_dir():
        raise FileNotFoundError(f"{field} = {str(path)!r} is a directory, not a trajectory database (NetCDF file)")
    return str(p)


def preset_path(name: str) -> Path:
    """A file of ``pipelines/`` by its relative name (``"table51.toml"``), from the working directory
    or the checkout."""
    rel = Path(PIPELINES) / name
    return resolve_path(rel) or (REPO_ROOT / rel)
