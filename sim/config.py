"""Configuration of the tracking environment, as dataclasses holding the spec / release defaults.

Every number here is the release's setting or the paper's, as ``docs/simulation.md`` records them; the
comment next to a field says where it comes from when it is a choice of ours.

* :class:`SceneConfig`: how a clip becomes a MuJoCo model (objects, friction, contact detection).
* :class:`SimConfig`: timing, action scaling, threads, the physics backend (and its :class:`WarpConfig`),
  instability thresholds.
* :class:`~contrack.sim.rewards.RewardConfig`: weight and kernel width of every reward term, keyed by the
  term's name (generated from the reward table :data:`contrack.sim.rewards.TERMS`).
* :class:`TerminationConfig`: pose-break thresholds and the optional threshold curriculum.
* :class:`VirtualObjectConfig`: the virtual object controller (guidance wrench; off unless a driver sets gains).
* :class:`EnvSettings`: all of the above plus observation options: everything but the batch size and seed
  (what a training run records as its ``env`` settings, :mod:`contrack.train.config`).
* :class:`EnvConfig`: :class:`EnvSettings` plus ``num_envs`` and ``seed``, what :class:`~contrack.sim.env.
  TrackingEnv` takes.

Every command that builds an env reaches these fields with ``--set env.<group>.<field>=VALUE``
(:mod:`contrack.core.config_tree`), e.g. ``--set env.scene.object_friction=2`` or
``--set env.obs.delay_steps=0,2``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, fields
from typing import Any

from contrack.core.config_tree import Flag
from contrack.core.errors import UserError
from contrack.datasets.hulls import HullConfig
from contrack.sim.rewards import RewardConfig


@dataclass(frozen=True)
class SceneConfig:
    """Objects and contact parameters of the clip scene.

    Friction. The release multiplies materials (2.0 x 2.0 = 4.0 hand-object and object-object,
    2.0 x 0.5 = 1.0 against the ground). MuJoCo instead takes the element-wise **max** of the two geoms'
    friction, unless their ``priority`` differs, in which case the higher-priority geom's friction is used.
    We set hand and object geoms to ``object_friction`` (4.0) and give the ground ``priority = 1`` with
    ``ground_friction`` (1.0): hand-object = max(4, 4) = 4.0, object-object = 4.0, object-ground = 1.0 and
    hand-ground = 1.0 exactly, the release's four values (checked by a test on ``data.contact.friction``).

    Contact detection and force (``docs/contact_physics.md``). Since MuJoCo 3.9 a geom's ``margin`` inflates
    its surface (force once the distance is below it) and its ``gap`` widens detection beyond that (contacts
    reported, no force). The object geoms get ``gap = sensing_distance`` and ``margin = object_margin``:
    by default a hand link closer than 5 mm to an object yields a MuJoCo contact that the contact sensors
    report but that exerts no force until the surfaces touch. 5 mm is the reference labels' threshold (a
    MANO vertex within 5 mm of the surface is in contact), so sim and reference contacts mean the same
    thing; the release's PhysX sensors likewise report points within the contact offset (1 cm on objects)
    before touching. ``multiccd`` is MuJoCo's multi-contact convex collision; it is off because MuJoCo
    4.1 (C and Warp) then reports capsule / box vs hull contacts at wrong distances (up to several mm; the
    reproduction is in ``docs/upstream/multiccd_margin_gap``), with it off every contact's distance is the
    true signed distance. Each geom pair then has one contact. The MuJoCo ``margin = gap = 5 mm`` used
    before meant, under MuJoCo >= 3.9, a 5 mm inflation of the objects with contacts sensed up to 10 mm.
    """

    density: float = 200.0  # kg / m^3
    object_friction: float = 4.0  # hand and object geoms (hand-object = 4.0)
    ground_friction: float = 1.0  # ground, priority 1 (object-ground = hand-ground = 1.0)
    torsional_friction: float = 0.005  # MuJoCo defaults; unused at condim 3
    rolling_friction: float = 0.0001
    condim: int = 3
    sensing_distance: float = 0.005  # m (= the reference contact threshold): MuJoCo gap of the object geoms
    object_margin: float = 0.0  # m: MuJoCo margin (inflation) of the object geoms; 0 = force only on touching
    multiccd: bool = False  # MuJoCo multi-contact convex collision (wrong distances in MuJoCo 4.1, C and Warp)
    contact_slots: int = 4  # contact-sensor slots per (link, object): the point is the mean of these
    hinge_damping: float = 0.0  # release: no drive, no damping
    hulls: HullConfig = field(default_factory=HullConfig)


PHYSICS_BACKENDS = ("mujoco", "warp")
"""The physics backends (:mod:`contrack.sim.backends`): C MuJoCo (``mujoco.rollout``) and MuJoCo Warp."""

PHYSICS_FLAG = Flag(
    "physics",
    "physics backend: mujoco (C MuJoCo on CPU threads) or warp (MuJoCo Warp on the first CUDA GPU, else Warp's "
    "CPU device; the gpu extra; commands with --set env.*: env.sim.warp.device=cpu|cuda picks it)",
)  # no argparse choices: the setting's own check refuses other names in one line
"""``--physics mujoco|warp`` (= ``--set env.sim.physics=...``) of every command that simulates."""
PHYSICS_PATH: tuple[str, ...] = ("env", "sim", "physics")


@dataclass(frozen=True)
class WarpConfig:
    """MuJoCo Warp settings (``env.sim.physics = "warp"``, :mod:`contrack.sim.warp_physics`).

    Attributes:
        device: Warp device: ``auto`` (the first CUDA GPU Warp sees, else ``cpu``), ``cpu``, ``cuda`` or
            ``cuda:N``.
        nconmax: contacts per world (one shared pool of ``nconmax * envs``); at most 13 at the reference
            states of the release clips (docs/warp_physics.md#sizing).
        njmax: constraint rows per world (a strict per-world limit).
        graph: capture one env step (all its physics sub-steps) as a graph and replay it (CUDA graphs;
            Warp also captures on its CPU device).
    """

    device: str = "auto"
    nconmax: int = 64
    njmax: int = 256
    graph: bool = True


@dataclass(frozen=True)
class SimConfig:
    """Timing, actions, threads, the physics backend and instability detection."""

    physics: str = "mujoco"  # one of PHYSICS_BACKENDS (checked by EnvSettings.check), docs/warp_physics.md
    physics_dt: float = 1.0 / 120.0
    decimation: int = 2  # action rate 60 Hz
    arm_action_scale: float = 0.01  # rad
    finger_action_scale: float = 0.25  # rad
    nthread: int = 0  # rollout worker threads; 0 = the cores this process may use (contrack.core.cores)
    chunk_size: int = 0  # envs per rollout job; 0 = auto (about 16 jobs per thread)
    solver_iterations: int = 100  # MuJoCo defaults
    solver_tolerance: float = 1e-8
    # An env is unstable when MuJoCo raised a warning during the step (bad qpos / qvel / qacc, full
    # contact or constraint buffers: the rollout stops that env's clock), when its state is non-finite,
    # or when a velocity component (qvel entry) exceeds these bounds.
    max_joint_speed: float = 100.0  # rad/s, robot joints and hinges (the XHAND's fastest limit is 14.4 rad/s)
    max_object_speed: float = 20.0  # m/s, per component of an object's linear velocity
    max_object_angular_speed: float = 200.0  # rad/s, per component of an object's angular velocity
    warp: WarpConfig = field(default_factory=WarpConfig)  # used when physics = "warp"

    @property
    def control_dt(self) -> float:
        return self.physics_dt * self.decimation


@dataclass(frozen=True)
class TerminationConfig:
    """Pose break and the release's threshold curriculum (docs/simulation.md#terminations-and-curriculum).

    With ``curriculum`` on, an EMA (``ema_alpha``) of the ending episodes' success, starting at 0, sets
    ``w = clip((sr - sr_low) / (sr_high - sr_low), 0, 1)`` and the thresholds
    ``(1 - w) * start + w * final``. Evaluation always uses the start values (0.10 m / 1.00 rad).
    """

    pos_threshold: float = 0.10  # m
    rot_threshold: float = 1.00  # rad
    curriculum: bool = True  # release default (training); updated only by update_curriculum, off in eval mode
    final_pos_threshold: float = 0.05
    final_rot_threshold: float = 0.5
    ema_alpha: float = 0.05
    sr_low: float = 0.9
    sr_high: float = 0.999


@dataclass(frozen=True)
class ObsConfig:
    """Observation options.

    Default: the release, K = 5 future reference frames (6 in all), actor = critic, no delay, no noise.
    ``actor = "compact"`` gives the paper's compact actor ``[z_{t-d}; v_{t-d}]`` (pose and velocity parts
    only, 2 D + 13 O values) while the critic keeps the full vector. ``delay_steps`` (inclusive range,
    drawn per env at each reset from the env's seeded RNG) delays, and ``qpos_noise_std`` /
    ``qvel_noise_std`` add zero-mean Gaussian noise to, the actor's pose / velocity parts (either layout;
    the critic is never corrupted). The release ships all of these at zero.
    """

    num_future: int = 5
    actor: str = field(default="full", metadata={"choices": ("full", "compact")})  # full: release, compact: paper
    delay_steps: tuple[int, int] = (0, 0)
    qpos_noise_std: float = 0.0
    qvel_noise_std: float = 0.0


@dataclass(frozen=True)
class VirtualObjectConfig:
    """The virtual object controller (:mod:`contrack.sim.virtual_object`); per-env gains are set at run time
    with :meth:`contrack.sim.env.TrackingEnv.set_virtual_gain` (default 0: off).

    Attributes:
        damping_ratio: ``k_d = 2 * damping_ratio * sqrt(k_p)`` when no damping is given.
        max_linear_accel: cap on ``|F| / m`` (m/s^2); limits the wrench when the object is far off.
        max_angular_accel: cap on the norm of the commanded angular acceleration (rad/s^2).
    """

    damping_ratio: float = 1.0
    max_linear_accel: float = 100.0
    max_angular_accel: float = 1000.0


@dataclass(frozen=True)
class EnvSettings:
    """Everything the batched tracking environment needs besides the clip, its batch size and its seed."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    virtual_object: VirtualObjectConfig = field(default_factory=VirtualObjectConfig)

    def env_config(self, num_envs: int, seed: int) -> EnvConfig:
        """These settings as the :class:`EnvConfig` of ``num_envs`` envs seeded with ``seed``."""
        return EnvConfig(num_envs=num_envs, seed=seed, **{f.name: getattr(self, f.name) for f in fields(EnvSettings)})

    def check(self, prefix: str = "env.") -> None:
        """Raise :class:`UserError` naming the setting (``prefix`` + its path) for a value the env cannot use."""
        s, t, o, v = self.sim, self.termination, self.obs, self.virtual_object
        lo, hi = o.delay_steps
        checks: list[tuple[bool, str, Any, str]] = [
            (s.physics_dt > 0, "sim.physics_dt", s.physics_dt, "> 0"),
            (s.decimation >= 1, "sim.decimation", s.decimation, ">= 1"),
            (s.nthread >= 0 and s.chunk_size >= 0, "sim.nthread / sim.chunk_size", (s.nthread, s.chunk_size), ">= 0"),
            (s.solver_iterations >= 1, "sim.solver_iterations", s.solver_iterations, ">= 1"),
            (s.physics in PHYSICS_BACKENDS, "sim.physics", s.physics, " or ".join(PHYSICS_BACKENDS)),
            (
                s.warp.nconmax >= 1 and s.warp.njmax >= 1,
                "sim.warp.nconmax / njmax",
                (s.warp.nconmax, s.warp.njmax),
                ">= 1",
            ),
            (
                s.warp.device in ("auto", "cpu", "cuda") or bool(re.fullmatch(r"cuda:\d+", s.warp.device)),
                "sim.warp.device",
                s.warp.device,
                "auto, cpu, cuda or cuda:N",
            ),
            (
                min(s.max_joint_speed, s.max_object_speed, s.max_object_angular_speed) > 0,
                "sim.max_*_speed",
                (s.max_joint_speed, s.max_object_speed, s.max_object_angular_speed),
                "> 0",
            ),
            (
                self.scene.density > 0 and self.scene.condim in (1, 3, 4, 6),
                "scene.density / scene.condim",
                (self.scene.density, self.scene.condim),
                "density > 0, condim 1, 3, 4 or 6",
            ),
            (self.scene.contact_slots >= 1, "scene.contact_slots", self.scene.contact_slots, ">= 1"),
            (
                min(t.pos_threshold, t.rot_threshold, t.final_pos_threshold, t.final_rot_threshold) > 0,
                "termination thresholds",
                (t.pos_threshold, t.rot_threshold),
                "> 0",
            ),
            (
                0 < t.ema_alpha <= 1 and t.sr_low < t.sr_high,
                "termination.ema_alpha / sr_low / sr_high",
                (t.ema_alpha, t.sr_low, t.sr_high),
                "ema_alpha in (0, 1], sr_low < sr_high",
            ),
            (o.num_future >= 0, "obs.num_future", o.num_future, ">= 0"),
            (0 <= lo <= hi, "obs.delay_steps", f"{lo},{hi}", "0 <= first <= second"),
            (
                o.qpos_noise_std >= 0 and o.qvel_noise_std >= 0,
                "obs.qpos_noise_std / qvel_noise_std",
                (o.qpos_noise_std, o.qvel_noise_std),
                ">= 0",
            ),
            (
                v.damping_ratio >= 0 and v.max_linear_accel > 0 and v.max_angular_accel > 0,
                "virtual_object",
                (v.damping_ratio, v.max_linear_accel, v.max_angular_accel),
                "damping_ratio >= 0, accelerations > 0",
            ),
        ]
        for ok, name, value, expected in checks:
            if not ok:
                raise UserError(f"{prefix}{name}: {value} (expected {expected})")


@dataclass(frozen=True)
class EnvConfig(EnvSettings):
    """:class:`EnvSettings` plus the number of parallel envs and the seed of the env's RNG."""

    num_envs: int = 64
    seed: int = 0


@dataclass(frozen=True)
class EnvTree:
    """The env settings as a command's configuration tree: ``--set env.<group>.<field>=VALUE``
    (the commands that build an env without a configuration of their own: ``replay``, ``bench sim``)."""

    env: EnvSettings = field(default_factory=EnvSettings)
