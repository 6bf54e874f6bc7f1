"""Figures of the reference thesis: functions that take data and return matplotlib Figures.

The only place in trajdb that imports matplotlib.  One module per chapter
(``chapter4``: impact models); each has a ``make_chapterN(outdir, ...)``
that computes, draws and writes its figures and tables.
"""
