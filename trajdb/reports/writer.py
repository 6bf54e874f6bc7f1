"""The one figure writer of every report: atomic files with provenance in their metadata.

:func:`save_figure` writes a :class:`matplotlib.figure.Figure` as PNG, PDF or
SVG.  The file is first written to a temporary sibling
(:func:`trajdb.io.atomic_path`) and renamed over the target with
:func:`os.replace`, so the target only ever holds a whole image and a failed
write leaves nothing behind.  The provenance (a dict of
:func:`trajdb.io.provenance_attrs`) goes into the file's metadata:

* PNG: text chunks ``Title``, ``Software`` (``provenance["source"]``) and
  ``Comment`` (the provenance as JSON);
* PDF: ``Title``, ``Creator`` (``provenance["source"]``) and ``Subject``
  (the provenance as JSON);
* SVG: ``Title``, ``Creator`` (``provenance["source"]``) and ``Description``
  (the provenance as JSON).

A full-colour PNG larger than :data:`PNG_BUDGET` (dense 3-D scatters, say) is
re-encoded with a 256-colour palette: about a third of the size with the
same look (colour bars get faintly stepped).
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any, Mapping

from matplotlib.figure import Figure

from trajdb.io import atomic_path

__all__ = ["FORMATS", "PNG_BUDGET", "save_figure", "figure_metadata"]

#: File formats :func:`save_figure` writes.
FORMATS = ("png", "pdf", "svg")
#: PNGs larger than this [bytes] are written with a 256-colour palette instead.
PNG_BUDGET = 300_000


def _provenance_json(provenance: Mapping[str, Any]) -> str:
    return json.dumps({str(k): str(v) for k, v in provenance.items()})


def figure_metadata(fmt: str, title: str, provenance: Mapping[str, Any]) -> dict[str, str]:
    """The metadata :func:`save_figure` embeds in a ``fmt`` file (see the module docstring)."""
    software = str(provenance.get("source", "trajdb"))
    text = _provenance_json(provenance)
    if fmt == "png":
        return {"Title": title, "Software": software, "Comment": text}
    if fmt == "pdf":
        return {"Title": title, "Creator": software, "Subject": text}
    if fmt == "svg":
        return {"Title": title, "Creator": software, "Description": text}
    raise ValueError(f"format {fmt!r}: allowed {list(FORMATS)}")


def _write_png(fig: Figure, target: Path, dpi: int, meta: Mapping[str, str]) -> None:
    from PIL import Image, PngImagePlugin

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata=dict(meta))
    if buf.tell() <= PNG_BUDGET:
        target.write_bytes(buf.getvalue())
        return
    buf.seek(0)
    with Image.open(buf) as im:
        pal = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MAXCOVERAGE)
    info = PngImagePlugin.PngInfo()
    for k, v in meta.items():
        info.add_text(k, v)
    pal.save(target, format="png", optimize=True, pnginfo=info)


def save_figure(fig: Figure, path, *, title: str, provenance: Mapping[str, Any], dpi: int = 110,
                fmt: str | None = None) -> Path:
    """Write ``fig`` to ``path`` atomically, with ``title`` and ``provenance`` in its metadata.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
        Target file; its folder is created if missing.
    title : str
        The figure's title in the metadata.
    provenance : mapping
        From :func:`trajdb.io.provenance_attrs`; ``provenance["source"]``
        names the software, the whole mapping is embedded as JSON.
    dpi : int
        Resolution of raster output [dots per inch].
    fmt : {"png", "pdf", "svg"}, optional
        Default: the suffix of ``path``.

    Returns
    -------
    Path
        ``path``.  On failure the exception propagates, and neither ``path``
        (if it did not exist; an existing file is left as it was) nor a
        temporary file is left behind.
    """
    path = Path(path)
    fmt = str(fmt if fmt is not None else path.suffix.lstrip(".")).lower()
    meta = figure_metadata(fmt, title, provenance)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = atomic_path(path)
    try:
        if fmt == "png":
            _write_png(fig, tmp, dpi, meta)
        else:
            fig.savefig(tmp, format=fmt, dpi=dpi, metadata=meta)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
