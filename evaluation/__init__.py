"""contrack.evaluation: the paper's metrics and the one episode runner (depends on ``sim`` and below only).

* :mod:`~contrack.evaluation.metrics`: per-episode metrics and their aggregation (docs/evaluation.md#metrics);
* :mod:`~contrack.evaluation.episodes`: the episode runner (policy or open-loop targets -> records ->
  metrics and / or a recording);
* :mod:`~contrack.evaluation.replay`: the reference replay;
* :mod:`~contrack.evaluation.trajectory_eval`: re-simulation and metrics of trajectory files;
* :mod:`~contrack.evaluation.tables`: result tables in the paper's shape.

The trainer and the sampling baseline import it; the benchmark report that runs them is
:mod:`contrack.experiments.report`.
"""
