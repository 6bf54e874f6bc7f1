"""Figure of the lookup validation (:mod:`trajdb.validation`).

:func:`fig_error_distributions` takes the Dataset of
:func:`trajdb.validation.validate_lookup` and returns a Figure;
:func:`trajdb.reports.validation.write_report` writes it with the Markdown and
CSV tables.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["fig_error_distributions"]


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
