"""Validation reports: the model against measured fluxes, the lookup against direct integration.

* :func:`make_validation` (``trajdb figures validation``): Algorithm 1 with
  wind feedback at every measured point (:mod:`trajdb.studies.measured`),
  written as fig_q_measured.png, fig_zq_measured.png, the tables (Markdown,
  CSV) and NetCDF;
* :func:`write_report` (``trajdb validate``): the lookup errors of
  :func:`trajdb.validation.validate_lookup` as Markdown and CSV tables and a
  PNG of their distributions.
"""

from __future__ import annotations

import os
from pathlib import Path

import xarray as xr

from trajdb.io import atomic_path, provenance_attrs, write_netcdf, write_table
from trajdb.measurements import load_flux_datasets, measurements_path
from trajdb.paths import preset_path
from trajdb.plots.fluxes import fig_q_measured, fig_zq_measured
from trajdb.plots.validation import fig_error_distributions
from trajdb.reports.tables import dataset_rows, provenance_lines
from trajdb.reports.writer import save_figure
from trajdb.setup import load_saltation_config
from trajdb.studies.measured import comparison_markdown, compare_with_measurements, ratio_summary
from trajdb.validation import errors_csv, errors_markdown, summarize_errors

__all__ = ["make_validation", "write_report"]


def make_validation(outdir, measurements=None, config=None, *, workers: int = 1, quick: bool = False,
                    progress: bool = True) -> list[Path]:
    """Run the preset at every measured point and write fig_q_measured, fig_zq_measured, the table and NetCDF."""
    config = config or preset_path("feedback/quartz242.toml")
    # the inputs read before any folder is made: a bad path or file leaves nothing behind
    mpath = measurements_path(measurements)
    sets = load_flux_datasets(mpath)
    load_saltation_config(config)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    over = {"time.t_final": 3.0, "sampling.t_start": 1.5, "sampling.n_samples": 40} if quick else None
    comp = compare_with_measurements(config, mpath, workers=workers, overrides=over,
                                     max_points=2 if quick else None, progress=progress)
    prov = provenance_attrs("Algorithm 1 with wind feedback against measured Q(u*) and zq",
                            {"preset": str(config), "measurements": str(mpath), "quick": int(quick),
                             "rule": "wind-tunnel sets: calibration data; field sets: validation only, never fitted"})
    written = [save_figure(fig_q_measured(comp, sets), outdir / "fig_q_measured.png",
                           title="Q(u*): model, measurements, flux laws", provenance=prov),
               save_figure(fig_zq_measured(comp), outdir / "fig_zq_measured.png",
                           title="zq: model against measurements", provenance=prov)]
    header = provenance_lines(prov)
    md = "\n".join(header) + "\n\n" + comparison_markdown(comp)
    written += write_table(outdir, "q_measured", md, dataset_rows(comp, "point"), prov)
    written += write_table(outdir, "q_measured_summary", "\n".join(header) + "\n\n" + comparison_markdown(comp)
                           .split("\n\n")[-1], ratio_summary(comp), prov)
    written.append(write_netcdf(comp, outdir / "q_measured.nc", title="trajdb: model against measured Q(u*)",
                                extra_attrs={"measurements": str(mpath)}))
    return written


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
