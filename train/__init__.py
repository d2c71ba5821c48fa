"""contrack.train: PPO with the ConTrack dual controller, reset library and contact priors (docs/training.md).

Modules (rsl_rl-style separation; each readable on its own):

* :mod:`~contrack.train.config`: the dataclass configuration and its command-line / JSON forms;
* :mod:`~contrack.train.networks`, :mod:`~contrack.train.normalizer`: actor (tanh mean, learnable std),
  two-head critic, running observation normalisers;
* :mod:`~contrack.train.rollout_storage`: rollout buffers, time-out bootstrap, per-channel GAE,
  standardisation and advantage mixing;
* :mod:`~contrack.train.ppo`: the clipped PPO update with the adaptive-KL learning rate (Adam over one flat
  buffer, :mod:`~contrack.train.flat_adam`);
* :mod:`~contrack.train.device`: the learner's device (``--device``) and the batched host-to-device copy;
* :mod:`~contrack.train.dual`: the task/style dual controller (Algorithm 1);
* :mod:`~contrack.train.reset_library`: the adaptive mid-trajectory reset library (Algorithm 2);
* :mod:`~contrack.train.runner`: the training loop (one update read top to bottom) and exact resume, over
  :mod:`~contrack.train.collector` (rollout collection under the reset library),
  :mod:`~contrack.train.episode_stats` (an update's statistics, its ``log.csv`` columns),
  :mod:`~contrack.train.evaluator` (periodic evaluation, best tracking), :mod:`~contrack.train.checkpointing`
  (checkpoint schedule, run files, resume checks; file format :mod:`~contrack.train.checkpoint`),
  :mod:`~contrack.train.guidance` (the guidance gain schedule) and :mod:`~contrack.train.interrupt`
  (SIGINT / SIGTERM);
* :mod:`~contrack.train.envs`: the trainer's env settings as the simulator's config (envs are built by
  :mod:`contrack.sim.factory`); :mod:`~contrack.train.evaluate_run`, :mod:`~contrack.train.rollout`:
  run-folder helpers (train, load, evaluate from frame 0 with :mod:`contrack.evaluation.episodes`, record);
* :mod:`~contrack.train.variants`: the named ablation variants and the method name of a config;
* :mod:`~contrack.train.plots`, :mod:`~contrack.train.logger`: plots and CSV / TensorBoard logs;
* :mod:`~contrack.train.bench`: ``contrack bench train`` (end-to-end steps/s and where the time goes).

The ablation study that trains the variants is :mod:`contrack.experiments.ablation`.
"""
