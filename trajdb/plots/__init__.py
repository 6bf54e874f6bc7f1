"""Figures of the reference thesis: functions that take data and return matplotlib Figures.

The only place in trajdb that draws with matplotlib (never pyplot), and it
only draws: no module here runs a study, a simulation or an integration, or
reads or writes a file; :mod:`trajdb.reports` does that and calls these
functions.  One module per chapter (``chapter2``: trajectories, ``chapter4``:
impact models, ``chapter5_salt`` and ``chapter5_sim``: the simulators), and
``fluxes``, ``impacts``, ``study_maps`` and ``validation`` for the studies
beyond the thesis.  Chapter 2's figures live by subject in ``trajectories``,
``maps`` and ``fields``, with their shared look in ``style``.
"""
