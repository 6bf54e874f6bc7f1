"""Figures 2.4-2.22 of the reference thesis (Chapter 2: trajectories, energy gain, vector field).

The figure functions live by subject in :mod:`trajdb.plots.trajectories`
(Figs. 2.4-2.7, the time-step rule and integrated paths), :mod:`trajdb.plots.maps`
(Figs. 2.8-2.20, contour maps and scatters of a database) and
:mod:`trajdb.plots.fields` (Figs. 2.21, 2.22, the vector field); their shared
style, levels and grid-value selection are in :mod:`trajdb.plots.style`.
They are re-exported here, so ``chapter2.fig_contours(...)`` etc. work.

The ``fig_*`` functions take a trajectory database (the :class:`xarray.Dataset`
of :func:`trajdb.database.open_database`), the paths of
:func:`trajdb.reports.chapter2.trajectory_gallery` (Figs. 2.5-2.7) or plain
parameters (Fig. 2.4), and return a :class:`matplotlib.figure.Figure` built
without pyplot (no global state, no display, no I/O).
:func:`trajdb.reports.chapter2.make_chapter2` opens a database, draws every
figure and writes them into a folder.

Where a database lacks a value a figure asks for (a ``d`` or ``u*`` not on
its grid), the nearest value on the grid is used, a warning is logged and the
title says "nearest to ...".  A figure that cannot be drawn at all from the
database (fewer than two ``e1`` or ``theta1`` values, say) raises
:class:`InsufficientData`; ``make_chapter2`` logs it and skips that figure.
"""

from __future__ import annotations

from trajdb.plots.fields import fig_vector_field
from trajdb.plots.maps import fig_contours, fig_energy_gain, fig_inputs, fig_outputs
from trajdb.plots.style import (
    CMAP,
    COLUMN_WIDTH,
    PAGE_WIDTH,
    RED,
    InsufficientData,
    auto_levels,
    default_levels,
)
from trajdb.plots.trajectories import (
    FIG_2_5_7_E1,
    FIG_2_5_7_PHI1,
    FIG_2_5_7_THETA1,
    fig_timestep_rule,
    fig_trajectories,
)

__all__ = [
    "CMAP",
    "RED",
    "COLUMN_WIDTH",
    "PAGE_WIDTH",
    "InsufficientData",
    "auto_levels",
    "default_levels",
    "FIG_2_5_7_E1",
    "FIG_2_5_7_THETA1",
    "FIG_2_5_7_PHI1",
    "fig_timestep_rule",
    "fig_trajectories",
    "fig_contours",
    "fig_energy_gain",
    "fig_inputs",
    "fig_outputs",
    "fig_vector_field",
]
