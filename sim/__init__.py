"""contrack.sim: the batched MuJoCo tracking environment (docs/simulation.md).

* :mod:`contrack.sim.api`: the backend-agnostic contract (``TrackingEnvAPI``, ``GuidedEnvAPI``,
  ``StepResult`` and its info layout ``STEP_INFO``);
* :mod:`contrack.sim.config`: ``EnvSettings`` = ``SceneConfig`` + ``SimConfig`` + ``RewardConfig`` +
  ``TerminationConfig`` + ``ObsConfig`` + ``VirtualObjectConfig``, with the spec / release defaults, and
  ``EnvConfig`` = those + ``num_envs`` and ``seed``;
* :mod:`contrack.sim.env`: ``TrackingEnv``, N environments of one clip, with :mod:`contrack.sim.curriculum`
  (pose-break thresholds and their curriculum) and :mod:`contrack.sim.virtual_object` (guidance wrenches);
* :mod:`contrack.sim.factory`: the one place envs are built (``make_env`` by kind, ``make_replay_env``);
* :mod:`contrack.sim.point_mass_env`: ``PointMassTrackingEnv``, the analytic env of ``--env toy``;
* :mod:`contrack.sim.scene`: the clip's MuJoCo model (robot, object hulls, ARCTIC hinge, contact sensors),
  with the object hulls of :mod:`contrack.datasets.hulls` (coacd, cached) and :mod:`contrack.sim.hinge`
  (joint fit);
* :mod:`contrack.sim.physics`: the physics seam (``PhysicsBackend``; ``MujocoRolloutBackend`` on CPU);
* :mod:`contrack.sim.state`: the state-vector layout; :mod:`contrack.sim.reference`: the 60 Hz reference;
* :mod:`contrack.sim.rewards`, :mod:`contrack.sim.observations`, :mod:`contrack.sim.contacts`: the
  reward table (``TERMS``, ``RewardConfig`` keyed by term name) and its vectorised computation,
  observations and simulated link-group contacts;
* :mod:`contrack.sim.bench`: ``contrack bench sim``.

Import the submodules directly (``from contrack.sim.env import TrackingEnv``); importing this package
loads nothing heavy.
"""
