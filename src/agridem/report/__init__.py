"""The study report: what ``agridem paper`` ran, set beside the paper, on one page.

Layer ``report`` (between ``calibrate`` and ``cli``, docs/architecture.md):

* :mod:`agridem.report.study` - a study directory read back (``study.json`` and the
  lab results, sensitivity tables and calibrations it names);
* :mod:`agridem.report.paper_data` - the paper's Tables 1-8 (from the data file);
* :mod:`agridem.report.tables`, :mod:`agridem.report.figures`,
  :mod:`agridem.report.checks` - the tables (paper beside agridem), the figures, the
  warnings;
* :mod:`agridem.report.content`, :mod:`agridem.report.render`,
  :mod:`agridem.report.build` - the page's content, its HTML and Markdown, the files;
* :mod:`agridem.report.paper` - the job itself: the campaign of sensitivity,
  calibration and validation runs that produces a study directory.

The report reads files only: :func:`~agridem.report.build.write_report` rebuilds a
page from a study directory without running anything.
"""
