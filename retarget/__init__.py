"""contrack.retarget: human hand motion -> xArm7 + XHAND1 joint trajectories (docs/retargeting.md).

* :mod:`~contrack.retarget.config`: :class:`RetargetConfig`, the weights, tolerances and limits;
* :mod:`~contrack.retarget.targets`: :class:`HandTargets` (palm pose + fingertips), checks;
* :mod:`~contrack.retarget.human_map`: palm alignment, hand scale, fingertip targets from MANO keypoints;
* :mod:`~contrack.retarget.placement`: arm bases (release defaults, shifted when out of reach);
* :mod:`~contrack.retarget.ik`: per-frame differential IK with mink (:class:`MinkRetargeter`);
* :mod:`~contrack.retarget.placo_ik`: the same with placo (:class:`PlacoRetargeter`), on
  :mod:`~contrack.retarget.urdf` (a URDF generated from the model data); :mod:`~contrack.retarget.solvers`
  picks one by name (:func:`make_retargeter`);
* :mod:`~contrack.retarget.smooth`: the whole-clip casadi / IPOPT program, on
  :mod:`~contrack.retarget.casadi_fk` (symbolic forward kinematics);
* :mod:`~contrack.retarget.object_model`, :mod:`~contrack.retarget.object_terms`,
  :mod:`~contrack.retarget.object_program`, :mod:`~contrack.retarget.contact_targets`: object-aware
  retargeting: the robot with the objects' hulls, clearance / push-out / contact terms of the per-frame IK
  and of the whole-clip program, contact targets from the contacts stage;
* :mod:`~contrack.retarget.diagnostics`, :mod:`~contrack.retarget.penetration`: per-frame quality
  (tracking, penetration into meshes and hulls, kinematic contact P / R / F1, convergence) and the
  hand-object penetration meter (python-fcl);
* :mod:`~contrack.retarget.pipeline`: the stage end to end (:func:`retarget_motion`);
* :mod:`~contrack.retarget.refine`: ``contrack refine`` on a clip without human data (:func:`refine_clip`);
* :mod:`~contrack.retarget.bench`: ``contrack bench retarget`` against dex-retargeting.
"""
