"""contrack.experiments: studies that orchestrate the stages (the top library layer, under ``cli``).

* :mod:`~contrack.experiments.report`: the benchmark report (``contrack bench report``): the paper's main
  table over methods (reference replay, the sampling baseline, trained presets and variants) and clips;
* :mod:`~contrack.experiments.ablation`: the ablation study (``contrack ablate``).

They train (:mod:`contrack.train`), sample (:mod:`contrack.baselines`) and evaluate
(:mod:`contrack.evaluation`), so they sit above all three; nothing below imports them.
"""
