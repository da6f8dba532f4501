"""Presentation: the figures of every study (:mod:`.sweep_figures`, :mod:`.explore_figures`,
:mod:`.pareto_figure`), their one style (:mod:`.style`) and the top-view movies (:mod:`.animation`).
Figures are drawn from records and results only; nothing here simulates a study."""
