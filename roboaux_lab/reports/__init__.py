"""The report generator: the thesis' figures 1-8, Table 1 and final-score statistics from the store.

Layout (compute apart from drawing, as rliable keeps ``metrics``/``library`` apart from ``plot_utils``):

- :mod:`~roboaux_lab.reports.loading`: one study's runs and curves from the store, and the errors shown;
- :mod:`~roboaux_lab.reports.roles`: each arm's figure label, from its stored config;
- :mod:`~roboaux_lab.reports.frames`: tidy pandas frames per figure (mean and band per epoch, which
  cells are missing);
- :mod:`~roboaux_lab.reports.stats`: pure numpy (bands, IQM, stratified bootstrap CIs, probability of
  improvement), randomness only from an explicit ``np.random.Generator``;
- :mod:`~roboaux_lab.reports.palette`: one colour per arm, the same in every figure;
- :mod:`~roboaux_lab.reports.figures`, :mod:`~roboaux_lab.reports.architecture`,
  :mod:`~roboaux_lab.reports.render`: drawing (frames in, Axes/Figures out);
- :mod:`~roboaux_lab.reports.tables`: Table 1; :mod:`~roboaux_lab.reports.scores`: the statistics table;
- :mod:`~roboaux_lab.reports.make`, :mod:`~roboaux_lab.reports.index`: the files that the ``roboaux
  report`` commands (:mod:`roboaux_lab.commands.report`) write.

Nothing here imports torch or the trainer: reports read only the store. See docs/reports.md.
"""

from __future__ import annotations

from roboaux_lab.reports.errors import ReportError

__all__ = ["ReportError"]
