"""Figures of the reference thesis: functions that take data and return matplotlib Figures.

The only place in trajdb that imports matplotlib (never pyplot).  One module
per chapter (``chapter2``: trajectories, ``chapter4``: impact models,
``chapter5_salt`` and ``chapter5_sim``: the simulators); each has a
``make_chapterN(outdir, ...)`` that computes, draws and writes its figures
and tables.  Chapter 2's figures live by subject in ``trajectories``,
``maps`` and ``fields``, with their shared look in ``style``; ``validation``
draws and writes the lookup-accuracy report.  Every figure file is written by
:func:`trajdb.plots.writer.save_figure` (atomic, provenance in the metadata).
"""
