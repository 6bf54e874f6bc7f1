"""Table rows and Markdown headers shared by the reports.

Every table a report writes (:func:`trajdb.io.write_table`) is a Markdown
text headed by the provenance as HTML comments (:func:`provenance_lines`) and
CSV rows made from a Dataset (:func:`dataset_rows` for one dimension,
:func:`grid_rows` for a map over two).
"""

from __future__ import annotations

from typing import Any, Mapping

import xarray as xr

__all__ = ["provenance_lines", "dataset_rows", "grid_rows"]


def provenance_lines(provenance: Mapping[str, Any]) -> list[str]:
    """One ``<!-- key: value -->`` line per provenance entry, the head of a Markdown table."""
    return [f"<!-- {k}: {v} -->" for k, v in provenance.items()]


def dataset_rows(ds: xr.Dataset, dim: str) -> list[dict]:
    """One row per index of ``dim``: the index, then every data variable over ``dim`` alone."""
    keys = [k for k in ds.data_vars if ds[k].dims == (dim,)]
    return [{dim: i, **{k: ds[k].values[i].item() for k in keys}} for i in range(ds.sizes[dim])]


def grid_rows(ds: xr.Dataset, coords: dict, columns: dict) -> list[dict]:
    """One table row per cell of a map over two dimensions: ``coords`` {column: dimension} then ``columns``
    {column: (variable, cast)}, in the order of the cells (first dimension slowest)."""
    (ca, da), (cb, db) = coords.items()
    rows = []
    for i, a in enumerate(ds[da].values):
        for j, b in enumerate(ds[db].values):
            rows.append({ca: float(a), cb: float(b),
                         **{c: cast(ds[v].values[i, j]) for c, (v, cast) in columns.items()}})
    return rows
