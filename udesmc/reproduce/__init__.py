"""Experiment runners: one per paper artifact, called by the command line.

Each runner reads its declarative definition from ``experiments/`` (installed
as :mod:`udesmc.experiments`), runs the batches, and writes a JSON and a
Markdown report (and PNG figures) into an output folder through
:class:`udesmc.reports.ReportWriter`: ``section5`` (with ``section5_runs``,
``section5_analysis``, ``section5_report``, ``section5_figures``), ``section6`` and ``validation``
(``udesmc validate-model``).
"""

__all__: list[str] = []
