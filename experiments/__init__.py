"""contrack.experiments: studies that orchestrate the stages (the top library layer, under ``cli``).

* :mod:`~contrack.experiments.report`: the benchmark report (``contrack bench report``): the paper's main
  table over methods (reference replay, the sampling baseline, trained presets and variants) and clips;
* :mod:`~contrack.experiments.ablation`: the ablation study (``contrack ablate``);
* :mod:`~contrack.experiments.retarget_quality`: the retarget-quality benchmark (``contrack bench
  retarget-quality``): ``refine`` or object-aware retargeting, before / after, with the reference replay.

They train (:mod:`contrack.train`), sample (:mod:`contrack.baselines`), retarget (:mod:`contrack.retarget`)
and evaluate (:mod:`contrack.evaluation`), so they sit above all of them; nothing below imports them.
"""
