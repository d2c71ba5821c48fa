"""Training configuration: one tree of dataclasses with the spec's defaults, its flags and its JSON form.

:class:`TrainConfig` holds everything a run depends on, the environment included: ``env`` is a
:class:`TrainEnvConfig`, the env's own settings (:class:`contrack.sim.config.EnvSettings`: scene, physics,
the reward table keyed by term name, observations including the compact actor, terminations, virtual
object) plus which env to build and how many copies. The whole tree is written to ``config.json`` and the
checkpoint and restored on ``--resume``.

Every leaf is reachable from the command line (:mod:`contrack.core.config_tree`): by ``--set PATH=VALUE``
with its dotted path (``--set ppo.learning_rate=3e-4``, ``--set env.rewards.contact_reward=0``,
``--set env.rewards.sigma.tracking_arm=0.3``, ``--set env.obs.delay_steps=0,2``), and the common ones by a
named flag (:data:`FLAGS`): each field of the trainer's groups with help metadata (``learning_rate`` ->
``--learning-rate`` unless the metadata sets ``flag``), and a few env settings (``--envs``, ``--env``,
``--env-threads``, ``--curriculum``, ``--actor full|compact``, ``--no-contact-reward``,
``--no-contact-distance-reward``). Flags are unique; booleans get ``--x`` / ``--no-x``, tuples take several
values.

Defaults are the paper's and the release's (docs/training.md#ppo-settings), except the sizes that follow the
machine: ``num_envs`` 64 (release 8000) and ``num_minibatches`` 4 (release 16) on a 2-core CPU; see
:data:`SCALING_NOTE`.

Example:
    >>> parser = argparse.ArgumentParser()
    >>> add_config_arguments(parser, TrainConfig)
    >>> args = parser.parse_args(["--envs", "128", "--alpha", "0.8", "--set", "env.rewards.contact_reward=0"])
    >>> cfg = config_from_args(TrainConfig(), args)
    >>> cfg.env.num_envs, cfg.dual.alpha, cfg.env.rewards.contact_reward
    (128, 0.8, 0.0)
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Any

from contrack.core import config_tree
from contrack.core.config_tree import Flag
from contrack.core.errors import UserError
from contrack.sim.config import PHYSICS_FLAG, PHYSICS_PATH, EnvSettings

SCALING_NOTE = (
    "CPU defaults: 64 envs x 16 steps = 1024 transitions per update, 4 minibatches of 256. "
    "The release uses 8000 envs (128 000 transitions, 16 minibatches of 8000) for 5000 updates; "
    "to scale, raise --envs and --num-minibatches together so a minibatch stays >= 256 transitions."
)


DEVICE_CHOICES = ("cpu", "cuda", "auto")
"""``--device``: the learner's device (:mod:`contrack.train.device`)."""

PRESETS: dict[str, dict[tuple[str, ...], Any]] = {
    "contrack": {},
    # ManipTrans-like: residual RL with fixed reward weights (one return rg + rs + rp), reference-state
    # initialisation at random frames, no adaptive mixing.
    "maniptrans": {("ppo", "advantage_mode"): "single", ("dual", "mode"): "fixed", ("reset", "reset_mode"): "uniform"},
    # DexMachina-like: fixed reward weights, episodes from the start, virtual object controllers whose
    # gains decay as tracking improves (GuidanceConfig).
    "dexmachina": {
        ("ppo", "advantage_mode"): "single",
        ("dual", "mode"): "fixed",
        ("reset", "reset_mode"): "start",
        ("guidance", "gain_init"): 400.0,
    },
}
"""Method presets: config values a preset sets; flags the user gives explicitly still win."""


def _f(default: Any, help: str, **meta: Any) -> Any:
    """A dataclass field with help text (and optional ``flag`` / ``choices``) in its metadata."""
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return field(default_factory=lambda: value, metadata={"help": help, **meta})
    return field(default=default, metadata={"help": help, **meta})


@dataclass
class PPOConfig:
    """PPO with two value heads (docs/training.md#ppo-settings)."""

    actor_hidden: tuple[int, ...] = _f((256, 256, 128), "actor MLP hidden sizes (ELU)")
    critic_hidden: tuple[int, ...] = _f((256, 256, 128), "critic trunk hidden sizes (ELU), one head per channel")
    init_std: float = _f(1.0, "initial action std (a learnable per-dimension std, not its log)")
    min_std: float = _f(1e-6, "numerical floor applied to the std parameter when it is used")
    std_type: str = _f(
        "scalar",
        "parameter of the state-independent action std: scalar = the std itself (release), "
        "log = its logarithm (std = exp(p), multiplicative steps)",
        choices=("scalar", "log"),
    )
    init_output_scale: float = _f(
        1.0,
        "factor on the actor's output-layer initial weights and biases (1 = PyTorch's default init; "
        "small values start the policy near the zero residual)",
    )
    learning_rate: float = _f(5e-4, "Adam learning rate (initial value under the adaptive schedule)")
    schedule: str = _f("adaptive", "learning-rate schedule", choices=("adaptive", "fixed"))
    desired_kl: float = _f(0.01, "adaptive schedule: target KL (lr /1.5 above 2x, x1.5 below 1/2)")
    kl_reduction: str = _f(
        "sum",
        "adaptive schedule: the KL compared with --desired-kl, summed over the action dimensions (release) "
        "or their mean (per-dimension KL: the target no longer shrinks per dimension as the hands add joints)",
        choices=("sum", "mean"),
    )
    lr_factor: float = _f(1.5, "adaptive schedule: multiplicative step")
    lr_min: float = _f(1e-5, "adaptive schedule: lower bound")
    lr_max: float = _f(1e-2, "adaptive schedule: upper bound")
    critic_learning_rate: float = _f(
        0.0,
        "fixed Adam learning rate of the critic (trunk and heads), outside the adaptive schedule; "
        "0 = the critic shares the actor's (scheduled) learning rate (release)",
    )
    clip_param: float = _f(0.2, "PPO ratio clip (also the value-loss clip)")
    entropy_coef: float = _f(0.001, "entropy bonus coefficient (Gaussian entropy summed over action dims)")
    value_loss_coef: float = _f(1.0, "value loss coefficient (loss averaged over the heads)")
    clipped_value_loss: bool = _f(True, "use the clipped value loss")
    max_grad_norm: float = _f(1.0, "global gradient-norm clip")
    reward_scale: float = _f(
        1.0,
        "factor on the channel rewards the critic and GAE see (the logs, J and the dual controller use the "
        "unscaled rewards; the policy sees standardised advantages either way)",
    )
    gamma: float = _f(0.99, "discount")
    lam: float = _f(0.95, "GAE lambda")
    num_epochs: int = _f(10, "epochs per update")
    num_minibatches: int = _f(4, "minibatches per epoch (release: 16 with 8000 envs)")
    steps_per_env: int = _f(16, "rollout steps per env per update")
    advantage_mode: str = _f(
        "two_channel",
        "two_channel: channels rg+rp and rs+rp, A = w A_g + (1-w) A_s (release); "
        "three_channel: channels rg, rs, rp, A = w A_g + (1-w) A_s + A_p (paper); "
        "single: one channel rg + rs + rp, fixed reward weights (ManipTrans / DexMachina presets)",
        choices=("two_channel", "three_channel", "single"),
    )
    timeout_bootstrap: str = _f(
        "current",
        "time-out bootstrap value: 'current' = V of the pre-step obs (release / rsl_rl), "
        "'next' = V of the final post-step obs",
        choices=("current", "next"),
    )
    obs_normalization: bool = _f(True, "running mean/var normalisation of actor and critic observations")
    normalizer_eps: float = _f(0.01, "added to the running std when normalising")


@dataclass
class DualConfig:
    """The task/style dual controller (paper Algorithm 1; docs/training.md#dual-controller)."""

    mode: str = _f(
        "adaptive",
        "adaptive: w = sigmoid(lambda); fixed: w = --fixed-w",
        choices=("adaptive", "fixed"),
        flag="dual-mode",
    )
    fixed_w: float = _f(1.0, "task weight when --mode fixed (1 = fixed task, 0.5 = fixed 1:1)")
    alpha: float = _f(0.9, "target task ratio J/J*")
    eta: float = _f(0.05, "dual step size")
    lambda_init: float = _f(0.0, "initial lambda (w = 0.5)")
    episode_window: int = _f(100, "completed episodes averaged into J")
    update_window: int = _f(20, "updates over which J* is the max of J")
    j_star: str = _f(
        "window",
        "normaliser J*: window = max of J over the last --update-window updates (release, appendix); "
        "running_max = max over all updates, decayed by --j-star-decay per update (Algorithm 1's running "
        "maximum when the decay is 1)",
        choices=("window", "running_max"),
        flag="j-star",
    )
    j_star_decay: float = _f(1.0, "running_max: J* <- max(J, decay * J*) after each update")


@dataclass
class ResetConfig:
    """Reset distribution (paper Algorithm 2; docs/training.md#reset-library)."""

    reset_mode: str = _f(
        "library",
        "library: adaptive reset library; start: frame 0 with the reference state; "
        "uniform: uniform frame with the reference state",
        choices=("library", "start", "uniform"),
    )
    ema: float = _f(0.05, "EMA coefficient of the continuation length (per reset call, batch mean)")
    best_decay: float = _f(0.99999, "decay of the best continuation length per reset call")
    temperature: float = _f(1.0, "softmax temperature over -u_k")
    boundary_prob: float = _f(0.5, "probability of a failure-boundary start instead of the softmax")
    boundary_topk: int = _f(64, "number of largest forward differences of u kept (frame 0 forced in)")
    boundary_shift: int = _f(100, "frames a boundary start is moved earlier (clamped at 0)")


@dataclass(frozen=True)
class TrainEnvConfig(EnvSettings):
    """The environment of a run: its settings (:class:`~contrack.sim.config.EnvSettings`, ``--set env.*``),
    which env to build and how many copies. The threshold curriculum (``termination.curriculum``) applies to
    the training env only; evaluation envs keep the fixed 0.10 m / 1.00 rad."""

    kind: str = _f(
        "mujoco",
        "environment: mujoco (the clip) or toy (analytic test env, clip is a label)",
        flag="env",
        choices=("mujoco", "toy"),
    )
    num_envs: int = _f(64, "parallel environments (release: 8000)", flag="envs")
    toy_frames: int = _f(90, "toy env only: clip length T")


@dataclass
class GuidanceConfig:
    """Virtual object controllers whose gain decays as tracking improves (the DexMachina-like preset).

    A PD wrench per object pulls it toward its reference pose (:mod:`contrack.sim.virtual_object`; gain in
    1/s^2 per unit mass / inertia, critically damped). Training starts at ``gain_init``; every
    ``check_every`` updates after ``wait_updates``, when the mean end progress of the training episodes
    of the last ``check_every`` updates is at least ``progress_threshold``, the gain is multiplied by
    ``decay``; it snaps to 0 below ``min_gain`` and is 0 for the last ``zero_fraction`` of the updates.
    Evaluation always runs without guidance.
    """

    gain_init: float = _f(
        0.0, "initial virtual-object gain (1/s^2 per unit mass; 0 = no guidance)", flag="guidance-gain"
    )
    decay: float = _f(0.8, "factor applied to the gain when tracking is good", flag="guidance-decay")
    check_every: int = _f(10, "updates between decay decisions", flag="guidance-check-every")
    wait_updates: int = _f(20, "updates before the first decay decision", flag="guidance-wait")
    progress_threshold: float = _f(0.8, "mean training-episode end progress needed to decay", flag="guidance-progress")
    min_gain: float = _f(5.0, "the gain snaps to 0 below this", flag="guidance-min-gain")
    zero_fraction: float = _f(
        0.2, "fraction of the final updates trained without guidance", flag="guidance-zero-fraction"
    )


@dataclass
class RunConfig:
    """The training loop, logging and checkpoints."""

    updates: int = _f(200, "total PPO updates (release/paper: 5000)")
    max_minutes: float = _f(0.0, "stop after this much wall-clock time (evaluating and checkpointing), 0 = no limit")
    seed: int = _f(0, "seed of networks, action noise, reset sampling and the env")
    checkpoint_every: int = _f(10, "write the checkpoint every K updates (also at the end and on SIGINT / SIGTERM)")
    checkpoint_minutes: float = _f(
        3.0, "also write the checkpoint when this many minutes passed since the last one (0 = off)"
    )
    keep_checkpoints: bool = _f(False, "also keep a numbered copy of every checkpoint")
    eval_every: int = _f(0, "evaluate from frame 0 every K updates (0 = off); logs the progress curve")
    eval_episodes: int = _f(1, "episodes per periodic evaluation")
    torch_threads: int = _f(
        1,
        "torch intra-op threads (0 = leave torch's default); "
        "1 is fastest for these small networks on a busy 2-core CPU",
    )
    learner_threads: int = _f(
        0,
        "torch threads of the PPO epochs (0 = the faster of 1 and the cores this process may use, timed "
        "while training: the physics threads are idle then; the numbers are the same bit for bit at any "
        "count); acting keeps --torch-threads",
    )
    device: str = _f(
        "cpu",
        "learner device: policy, normalisers, rollout storage and PPO update (cpu: a seed gives the CPU "
        "numbers exactly; cuda: one GPU; auto: cuda when available); the physics stays where env.sim puts it",
        choices=DEVICE_CHOICES,
    )
    progress_bar: bool = _f(True, "show a progress bar")
    plots: bool = _f(True, "redraw the plots in RUN/plots at every checkpoint")
    preset: str = _f(
        "contrack",
        "method preset (sets defaults that explicit flags override): contrack; "
        "maniptrans (fixed reward weights, residual RL, reference-state init at random frames); "
        "dexmachina (fixed reward weights, virtual object controllers with decaying gains)",
        choices=("contrack", "maniptrans", "dexmachina"),
    )


@dataclass
class TrainConfig:
    """Everything ``contrack train`` needs; stored as ``config.json`` in the run folder."""

    ppo: PPOConfig = field(default_factory=PPOConfig)
    dual: DualConfig = field(default_factory=DualConfig)
    reset: ResetConfig = field(default_factory=ResetConfig)
    env: TrainEnvConfig = field(default_factory=TrainEnvConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def validate(self) -> TrainConfig:
        """Raise :class:`UserError` for out-of-range values; return self."""
        checks = [
            (self.env.num_envs >= 1, "--envs must be >= 1"),
            (self.run.updates >= 0, "--updates must be >= 0"),
            (self.ppo.steps_per_env >= 1, "--steps-per-env must be >= 1"),
            (self.ppo.num_epochs >= 1, "--num-epochs must be >= 1"),
            (
                1 <= self.ppo.num_minibatches <= self.env.num_envs * self.ppo.steps_per_env,
                "--num-minibatches must be between 1 and envs x steps-per-env",
            ),
            (0.0 < self.dual.alpha <= 1.0, "--alpha must be in (0, 1]"),
            (0.0 <= self.dual.fixed_w <= 1.0, "--fixed-w must be in [0, 1]"),
            (self.dual.episode_window >= 1 and self.dual.update_window >= 1, "dual windows must be >= 1"),
            (0.0 < self.reset.ema <= 1.0, "--ema must be in (0, 1]"),
            (self.reset.temperature > 0.0, "--temperature must be > 0"),
            (0.0 <= self.reset.boundary_prob <= 1.0, "--boundary-prob must be in [0, 1]"),
            (self.reset.boundary_topk >= 1 and self.reset.boundary_shift >= 0, "bad boundary settings"),
            (self.run.checkpoint_every >= 1, "--checkpoint-every must be >= 1"),
            (self.run.checkpoint_minutes >= 0.0, "--checkpoint-minutes must be >= 0"),
            (self.run.eval_episodes >= 1, "--eval-episodes must be >= 1"),
            (0.0 <= self.ppo.gamma <= 1.0 and 0.0 <= self.ppo.lam <= 1.0, "--gamma/--lam must be in [0, 1]"),
            (self.ppo.init_std > 0.0, "--init-std must be > 0"),
            (self.ppo.init_output_scale > 0.0, "--init-output-scale must be > 0"),
            (self.ppo.critic_learning_rate >= 0.0, "--critic-learning-rate must be >= 0"),
            (self.ppo.reward_scale > 0.0, "--reward-scale must be > 0"),
            (0.0 < self.dual.j_star_decay <= 1.0, "--j-star-decay must be in (0, 1]"),
            (self.env.toy_frames >= 3, "--toy-frames must be >= 3"),
            (
                self.env.kind != "toy" or self.env.sim.physics == "mujoco",
                "--physics warp: the toy env has no MuJoCo physics (expected --env mujoco)",
            ),
            (
                self.guidance.gain_init >= 0.0 and 0.0 < self.guidance.decay <= 1.0,
                "--gain-init must be >= 0, --decay in (0, 1]",
            ),
            (self.guidance.check_every >= 1 and 0.0 <= self.guidance.zero_fraction <= 1.0, "bad guidance schedule"),
        ]
        for ok, message in checks:
            if not ok:
                raise UserError(message)
        self.env.check()
        return self


ENV_FLAGS: dict[config_tree.Path, Flag] = {
    PHYSICS_PATH: PHYSICS_FLAG,
    ("env", "sim", "nthread"): Flag(
        "env-threads", "physics threads (0 = the cores this process may use: affinity mask, cgroup quota)"
    ),
    ("env", "termination", "curriculum"): Flag(
        "curriculum", "threshold curriculum (0.10 m / 1.0 rad -> 0.05 / 0.5 as training success rises)"
    ),
    ("env", "obs", "actor"): Flag(
        "actor",
        "actor observation: full (release: the critic's vector) or compact (paper: [z_{t-d}; v_{t-d}], "
        "joint and object poses and velocities; delay and noise: --set env.obs.delay_steps / qpos_noise_std / "
        "qvel_noise_std); the critic always sees the full vector",
        choices=("full", "compact"),
    ),
    ("env", "rewards", "contact_reward"): Flag(
        "no-contact-reward",
        "contact prior ablation: the contact_reward term's weight 0 (= --set env.rewards.contact_reward=0)",
        const=0.0,
    ),
    ("env", "rewards", "contact_distance_reward"): Flag(
        "no-contact-distance-reward",
        "contact prior ablation: the contact_distance_reward term's weight 0 "
        "(= --set env.rewards.contact_distance_reward=0)",
        const=0.0,
    ),
}
"""Named flags of env settings (every other env setting: ``--set env.<path>=VALUE``)."""

FLAGS: dict[config_tree.Path, Flag] = {**config_tree.flags_from_metadata(TrainConfig), **ENV_FLAGS}
"""Every named flag of ``contrack train`` / ``ablate``, by the path of the setting it sets."""

SET_EXAMPLE = "e.g. --set env.rewards.contact_reward=0.5, --set ppo.learning_rate=3e-4"


def add_config_arguments(parser: argparse.ArgumentParser, cls: type = TrainConfig, skip: tuple[str, ...] = ()) -> None:
    """Add the named flags (:data:`FLAGS`) and ``--set PATH=VALUE`` of the training config to ``parser``.

    Flags default to "not given" so :func:`given_overrides` can tell an explicit value from the default.
    ``skip`` lists flag names to leave out.
    """
    config_tree.add_arguments(parser, cls, FLAGS, skip=skip, set_help=SET_EXAMPLE)


def given_overrides(args: argparse.Namespace) -> dict[tuple[str, ...], Any]:
    """The config values the user gave explicitly (flags and ``--set``), keyed by field path."""
    return config_tree.given(args, TrainConfig, FLAGS)


def with_overrides(config: Any, overrides: dict[tuple[str, ...], Any]) -> Any:
    """A copy of ``config`` with ``overrides`` (field path -> value) applied."""
    return config_tree.replace(config, overrides)


def config_from_args(config: Any, args: argparse.Namespace) -> Any:
    """``config`` with every flag and ``--set`` the user gave applied."""
    return with_overrides(config, given_overrides(args))


def preset_config(overrides: dict[tuple[str, ...], Any]) -> TrainConfig:
    """The default config, then the chosen ``run.preset``'s values, then the user's explicit ``overrides``."""
    preset = overrides.get(("run", "preset"), RunConfig().preset)
    if preset not in PRESETS:
        raise UserError(f"unknown preset {preset!r} (expected one of {', '.join(PRESETS)})")
    return with_overrides(with_overrides(TrainConfig(), {**PRESETS[preset], ("run", "preset"): preset}), overrides)


def config_to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready nested dict (tuples become lists)."""
    return config_tree.to_dict(config)


def config_from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a config dataclass from :func:`config_to_dict` output.

    Strict: an unknown or missing key, a value of the wrong type or a non-finite number raises
    :class:`UserError` naming its path (a run folder written by an incompatible version: a run recorded
    before the env settings were part of the config is refused, not read with today's defaults).
    """
    return config_tree.from_dict(cls, data)


def flag_of(path: tuple[str, ...], cls: type = TrainConfig) -> str:
    """The command-line flag of a field path, e.g. ``("env", "num_envs")`` -> ``--envs``; ``--set a.b`` without one."""
    if config_tree.dotted(path) not in config_tree.leaf_index(cls):
        raise KeyError(path)
    return config_tree.flag_of(path, FLAGS)
