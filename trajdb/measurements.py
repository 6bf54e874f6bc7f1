"""Measurements to hold the model against, read from ``experiments.json`` by path (never copied in).

The file (``../shared/reference/experiments.json`` beside a checkout, or any
path given) holds steady-state Q(u*) data sets, e-folding heights zq of the
flux profile and grain-bed impact experiments, each with its source and
notes.  This module reads the Q(u*) sets and the zq values into
:class:`FluxDataset` records with a *role*:

* ``"calibration"``: wind-tunnel sets (Creyssels et al. 2009, Ho et al.
  2011): parameters may be chosen to match them;
* ``"validation"``: field sets (Namikas 2003, Greeley et al. 1996, Farrell et
  al. 2012, Martin & Kok 2017): never fitted to, only reported.

Two copies of one experiment are not independent: the digitization the file
rates best is ``primary`` and the other is kept only as a cross-check.
Martin & Kok's 30-minute bins are kept where transport was active at least
90 % of the time (``fQ >= 0.9``), as the file's notes ask for steady
saltation.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trajdb.paths import REPO_ROOT

__all__ = ["DEFAULT_MEASUREMENTS", "FluxDataset", "load_flux_datasets", "measurements_path", "read_measurements",
           "load_impact_experiments", "load_profiles"]

#: Where the measurements lie beside a checkout.
DEFAULT_MEASUREMENTS = REPO_ROOT.parent / "shared" / "reference" / "experiments.json"
#: Data sets that are a second copy of another (kept for cross-checks only).
_SECONDARY = {"Creyssels2009_windtunnel_Huo", "Ho_fine_windtunnel_Huo_converted"}
#: Minimum fraction of active transport of a Martin & Kok bin (steady saltation).
MIN_ACTIVE_FRACTION = 0.9


@dataclass(frozen=True)
class FluxDataset:
    """A steady-state Q(u*) data set.

    Attributes
    ----------
    name, source, kind, notes : str
    role : {"calibration", "validation"}
    d : float or None [m]
        Grain diameter as the file gives it (None: not reported).
    ustar : array [m s-1]
    Q : array [kg m-1 s-1]
    zq : float or None [m]
        e-folding height of q(z) for the whole set (from the file's
        ``saltation_heights`` or site fits), if known.
    zq_points : array [m] or None
        Per-point e-folding heights where the set has them.
    primary : bool
        False for a second digitization of the same experiment.
    runs : tuple of str or None
        The experiment's run names per point, where the file gives them.
    """

    name: str
    source: str
    kind: str
    role: str
    d: float | None
    ustar: np.ndarray
    Q: np.ndarray
    zq: float | None = None
    zq_points: np.ndarray | None = None
    primary: bool = True
    notes: str = field(default="", repr=False)
    runs: tuple | None = None

    @property
    def label(self) -> str:
        """A short label: author and year (``Creyssels2009``), plus the site for Martin & Kok."""
        parts = self.name.split("_")
        return parts[0] if not parts[0].startswith("MartinKok") else f"{parts[0]} {parts[-1]}"


def measurements_path(path=None) -> Path:
    """``path``, or the default beside the checkout; ``FileNotFoundError`` naming both otherwise."""
    p = Path(path) if path is not None else DEFAULT_MEASUREMENTS
    if not p.is_file():
        raise FileNotFoundError(f"measurements file {str(p)!r} does not exist (give --measurements PATH to "
                                f"experiments.json)")
    return p


def read_measurements(path=None) -> dict:
    """The measurements file as a dict; a file that is not JSON gives one ``ValueError`` line naming it and the
    position: ``FILE: not valid JSON (line L, column C): msg``."""
    p = measurements_path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON (line {exc.lineno}, column {exc.colno}): {exc.msg}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON (byte {exc.start}): not UTF-8 text") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{p}: not a measurements file (its JSON is a {type(doc).__name__}, not an object)")
    return doc


def _zq_table(doc) -> dict[str, float]:
    """e-folding heights [m] the file gives per set: Creyssels/Ho as multiples of d50, field sites in m."""
    out = {}
    for row in doc.get("supplementary", {}).get("saltation_heights", []):
        if "value_m" in row:
            for site, text in row["value_m"].items():
                out[site] = float(str(text).split("+/-")[0])
        elif "zq/d50" in row.get("name", ""):
            ratio = float(re.match(r"\s*([\d.]+)", str(row["value"])).group(1))
            out[row["name"].split()[0] + "/d"] = ratio
    return out


def load_flux_datasets(path=None, *, primary_only: bool = True) -> list[FluxDataset]:
    """The Q(u*) data sets of the measurements file (see the module docstring)."""
    doc = read_measurements(path)
    zq = _zq_table(doc)
    sets = []
    for ds in doc.get("datasets", []):
        name = ds["name"]
        kind = ds.get("kind", "")
        role = "calibration" if "wind tunnel" in kind else "validation"
        pts = list(ds.get("points", []))
        if name.startswith("MartinKok"):
            pts = [q for q in pts if float(q.get("fQ", 1.0)) >= MIN_ACTIVE_FRACTION]
        pts = [q for q in pts if q.get("Q") is not None and float(q["Q"]) > 0]
        d = ds.get("d_m")
        key = name.split("_")[0]
        site = name.split("_")[-1]
        set_zq = None
        if f"{key}/d" in zq and d:
            set_zq = zq[f"{key}/d"] * float(d)
        elif key in ("Namikas2003", "Greeley1996", "Farrell2012") and key in zq:
            set_zq = zq[key]
        elif name.startswith("MartinKok") and site in zq:
            set_zq = zq[site]
        zq_pts = np.array([float(q["zq_m"]) for q in pts]) if pts and all("zq_m" in q for q in pts) else None
        sets.append(FluxDataset(name=name, source=ds.get("source", ""), kind=kind, role=role,
                                d=float(d) if d else None, ustar=np.array([float(q["ustar"]) for q in pts]),
                                Q=np.array([float(q["Q"]) for q in pts]), zq=set_zq, zq_points=zq_pts,
                                primary=name not in _SECONDARY, notes=ds.get("notes", ""),
                                runs=tuple(str(q["run"]) for q in pts) if pts and all("run" in q for q in pts)
                                else None))
    return [s for s in sets if s.primary] if primary_only else sets


def load_impact_experiments(path=None) -> dict:
    """The grain-bed impact experiments of the file (``supplementary.impact_experiments``), as given."""
    doc = read_measurements(path)
    return doc.get("supplementary", {}).get("impact_experiments", {})


def load_profiles(path=None) -> dict[str, list[dict]]:
    """Measured flux profiles q(z) of the file, per data set label: ``[{"run", "ustar", "z", "q"}, ...]``.

    ``z`` [m] and ``q`` [kg m-2 s-1] are arrays from the bed up; ``ustar``
    [m s-1] the run's shear velocity.  Only sets with ``profiles`` appear
    (Greeley et al. 1996 today).
    """
    doc = read_measurements(path)
    out = {}
    for ds in doc.get("datasets", []):
        runs = []
        for run, prof in (ds.get("profiles") or {}).items():
            pts = sorted(prof.get("q_of_z", []), key=lambda p: float(p["z_m"]))
            runs.append({"run": str(run), "ustar": float(prof["ustar"]),
                         "z": np.array([float(p["z_m"]) for p in pts]),
                         "q": np.array([float(p["q_kg_m2_s"]) for p in pts])})
        if runs:
            out[ds["name"].split("_")[0]] = runs
    return out
