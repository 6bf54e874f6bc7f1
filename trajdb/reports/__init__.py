"""Reports: run the studies, draw their figures with :mod:`trajdb.plots` and write the files.

One module per figure group of ``trajdb figures``: :mod:`~trajdb.reports.chapter2`
(trajectories and a database's maps), :mod:`~trajdb.reports.chapter4` (impact
models), :mod:`~trajdb.reports.chapter5` (Algorithms 1-3),
:mod:`~trajdb.reports.feedback` (wind feedback over u*),
:mod:`~trajdb.reports.validation` (the model against measurements, the
lookup's accuracy), :mod:`~trajdb.reports.impact` (the impact calibration)
and :mod:`~trajdb.reports.maps` (the maps of Algorithm 3 and of Q).  Each
``make_*`` function computes the data (through :mod:`trajdb.studies`,
:mod:`trajdb.simulate` or the impact models), calls the ``fig_*`` functions of
:mod:`trajdb.plots`, which only draw, and writes figures
(:func:`trajdb.reports.writer.save_figure`: atomic, provenance in the
metadata), tables (Markdown, CSV) and NetCDF.
"""
