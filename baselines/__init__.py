"""contrack.baselines: methods ConTrack is compared with (docs/baselines.md).

* :mod:`contrack.baselines.sampling`: the annealed top-k softmax sampling optimiser over knots
  (SPIDER's update rule, problem-agnostic);
* :mod:`contrack.baselines.spider`: the SPIDER-like physics-based sampling retargeter on the batched
  tracking env (receding horizon, virtual object guidance annealed to zero), ``contrack spider``;
  its settings are :mod:`contrack.baselines.config` (light to import).

The trainer presets (ManipTrans-like, DexMachina-like) live with the trainer; the DexMachina-like virtual
object controllers are the simulator's (:mod:`contrack.sim.virtual_object`).
"""
