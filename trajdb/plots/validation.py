"""Figures and report of the lookup validation (:mod:`trajdb.validation`).

:func:`fig_error_distributions` takes the Dataset of
:func:`trajdb.validation.validate_lookup` and returns a Figure;
:func:`write_report` writes the Markdown and CSV tables and the PNG.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from trajdb.io import atomic_path, provenance_attrs
from trajdb.plots.writer import save_figure
from trajdb.validation import errors_csv, errors_markdown, summarize_errors

__all__ = ["fig_error_distributions", "write_report"]


def fig_error_distributions(ds) -> Figure:
    """Histograms of the lookup errors from :func:`trajdb.validation.validate_lookup`.

    Relative errors of e0, t_impact and hop length, absolute errors of
    theta0 and phi0 [degree], on log axes, with the p99 and max marked.
    """
    names = [("err_e0", "e0 relative error [1]"), ("err_t_impact", "t_impact relative error [1]"),
             ("err_hop_length", "hop length relative error [1]"), ("err_theta0", "theta0 error [degree]"),
             ("err_phi0", "phi0 error [degree]")]
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    axs = fig.subplots(2, 3)
    for ax, (var, label) in zip(axs.flat, names):
        v = ds[var].values
        v = v[np.isfinite(v) & (v > 0)]
        if v.size == 0:
            ax.set_axis_off()
            continue
        bins = np.logspace(np.log10(max(v.min(), 1e-12)), np.log10(v.max()) + 1e-9, 50)
        ax.hist(v, bins=bins, color="tab:blue", alpha=0.8)
        ax.set_xscale("log")
        p99, vmax = np.percentile(v, 99), v.max()
        ax.axvline(p99, color="tab:orange", ls="--", label=f"p99 {p99:.2g}")
        ax.axvline(vmax, color="tab:red", ls=":", label=f"max {vmax:.2g}")
        ax.set_xlabel(label)
        ax.set_ylabel("count")
        ax.legend(fontsize=8)
    ax = axs.flat[-1]
    ax.loglog(ds.e1.values, ds.err_e0.values, ".", ms=2, alpha=0.5)
    ax.set_xlabel("e1 [J]")
    ax.set_ylabel("e0 relative error [1]")
    fig.suptitle(f"Lookup vs direct integration, {ds.attrs.get('n', ds.sizes['sample'])} random ejections")
    return fig


def _write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary sibling (nothing left behind on failure)."""
    tmp = atomic_path(path)
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_report(ds: xr.Dataset, out_dir, stem: str = "lookup_validation") -> list[Path]:
    """Markdown and CSV tables and a PNG of the error distributions into ``out_dir``.

    ``ds`` is the Dataset of :func:`trajdb.validation.validate_lookup`.  Every
    file is written atomically; the PNG carries the provenance (database,
    number of ejections) in its metadata.  Returns the paths
    ``[<stem>.md, <stem>.csv, <stem>.png]``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = summarize_errors(ds)
    md = out_dir / f"{stem}.md"
    _write_text(md, f"# Lookup accuracy: {ds.attrs.get('database', '')}\n\n{ds.attrs['n']} random ejections "
                "over theta1 in [10, 80], |phi1| <= 80 degrees, against direct adaptive integration "
                "(rtol 1e-10).\n\n" + errors_markdown(rows))
    csv = out_dir / f"{stem}.csv"
    _write_text(csv, errors_csv(rows))
    png = out_dir / f"{stem}.png"
    prov = provenance_attrs("Lookup accuracy against direct integration",
                            {"database": str(ds.attrs.get("database", "")), "n": int(ds.attrs["n"])})
    save_figure(fig_error_distributions(ds), png, title=f"Lookup accuracy: {ds.attrs.get('database', '')}",
                provenance=prov, dpi=110)
    return [md, csv, png]
