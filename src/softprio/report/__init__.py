"""Figures and the interactive HTML report of a learning run.

- :func:`write_figures` — PNG figures (matplotlib): a 3-D trajectory figure per task, the priorities over time,
  the learning curve and the per-step task errors, in the thesis's colours (:mod:`softprio.report.scene`).
- :func:`write_html_report` — one HTML file (plotly; its JavaScript embedded once, or shared with the other reports
  of a reproduction: ``plotly.min.js`` beside them; either way it opens offline): the animated robot over the
  motion with the trajectories, one 3-D figure per task, the priorities, the errors, the learning curve and a table
  of the result.

matplotlib and plotly are imported only when a figure is drawn.
"""

from softprio.report.figures import write_figures
from softprio.report.html import write_html_report

__all__ = ["write_figures", "write_html_report"]
