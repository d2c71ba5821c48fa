"""The benchmark report (``contrack bench report``): the paper's main table (methods x metrics, mean +- std
over clips), orchestrating the trainer, the sampling baseline and the reference replay.

Each (method, clip) result comes from disk when it is there, else it is computed now when the caller
allows it (``run_missing``) with the given budget, and stored, so a report can be built up over several
calls. Methods are named in :data:`METHODS` (replay, spider, spider-contact, contrack, contrack-plan,
maniptrans, dexmachina) or are ablation variants of ConTrack. With a time budget (``Budget.minutes``)
every trained method trains for the same wall-clock minutes; the minutes each result used are recorded
(the sampler's too, and for ``contrack-plan`` those of the plan it was trained on). Layout of the results
folder::

    RESULTS/replay/<clip>.json                  reference replay metrics (cheap: always computed)
    RESULTS/<method>/<clip>/                    a training run folder (contrack, contrack-plan, maniptrans,
                                                dexmachina, or an ablation variant): its eval.json (evaluated
                                                if absent); an unfinished run (interrupted) counts as
                                                missing, and ``run_missing`` continues it (``overwrite``:
                                                starts it again); contrack-plan trains on spider's trajectory
    RESULTS/spider/<clip>.traj.h5               a sampling-baseline trajectory (+ <clip>.json metrics and
                                                its wall time); spider-contact likewise in its own folder

A result that is neither on disk nor computed is reported as missing, plainly, and left out of the means.

With a :class:`~contrack.evaluation.perturbation_config.PerturbationConfig` (``--perturb``) every result
found also gets its perturbed evaluation (docs/evaluation.md#perturbed-evaluation: the same seeded
episodes for policies, trajectories and the replay), a second table of the same columns; they are stored
next to the nominal ones (``RESULTS/replay/<clip>.perturbed.json``, ``RESULTS/spider/<clip>.perturbed.json``
(spider-contact likewise), ``RUN/eval_perturbed.json``) and reused while their recorded perturbation
settings and protocol version are the same. A run trained on a plan (contrack-plan: on spider-contact's
trajectory, contrack-object-plan: on spider's) is evaluated on its plan, whose targets are delayed with its
residual.

``Budget.checkpoint`` (``--checkpoint best``) reports every trained run's best checkpoint instead of its last
(:data:`CHECKPOINTS`); its metrics are stored as ``eval_best.json`` / ``eval_perturbed_best.json``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from contrack.baselines.config import SpiderConfig, WindowGuidanceSchedule
from contrack.baselines.spider import run_spider
from contrack.core.atomic import atomic_path, write_text_atomic
from contrack.core.errors import UserError
from contrack.evaluation.perturbation import PROTOCOL as PERTURBED_PROTOCOL
from contrack.evaluation.perturbation import evaluate_replay_perturbed, evaluate_trajectory_perturbed
from contrack.evaluation.perturbation_config import PerturbationConfig
from contrack.evaluation.replay import replay_clip
from contrack.evaluation.tables import aggregate, markdown_table
from contrack.evaluation.trajectory_eval import evaluate_trajectory
from contrack.train.checkpointing import checkpoint_path, load_checkpoint
from contrack.train.config import TrainConfig, preset_config, with_overrides
from contrack.train.evaluate_run import evaluate_run, evaluation_file_name, train_run
from contrack.train.run_folder import config_differences
from contrack.train.variants import variant_overrides


@dataclass(frozen=True)
class Method:
    """How the report gets one method's result on a clip.

    ``kind``: ``replay`` (the reference replay), ``sampling`` (the SPIDER-like sampler, trajectory in
    ``RESULTS/<name>/<clip>.traj.h5``; ``guidance`` its guidance mode) or ``trained`` (``contrack train``
    with ``preset`` and ``overrides``, run folder ``RESULTS/<name>/<clip>/``; ``plan``: on the trajectory of
    the sampling method of that name, ``--plan``).
    """

    kind: str
    label: str
    preset: str = "contrack"
    overrides: dict[tuple[str, ...], Any] = field(default_factory=dict)
    guidance: str = "object"
    plan: str | None = None


PLAN_RECIPE: dict[tuple[str, ...], Any] = {("ppo", "init_output_scale"): 0.01, ("dual", "j_star"): "running_max"}
"""The recipe of ConTrack on a plan (docs/training.md#training-on-a-plan): the residual starts near zero, so
training starts from the plan's own result, and J* is the running maximum, so the task weight does not drain
to style while the task return stays near its early best."""

METHODS: dict[str, Method] = {
    "replay": Method("replay", "Reference replay"),
    "spider": Method("sampling", "SPIDER-like"),
    "spider-contact": Method("sampling", "SPIDER-like (contact guidance)", guidance="contact"),
    "contrack": Method("trained", "ConTrack (ours)"),
    "contrack-plan": Method(
        "trained", "ConTrack on the SPIDER-like plan", overrides=dict(PLAN_RECIPE), plan="spider-contact"
    ),
    "contrack-object-plan": Method(
        "trained", "ConTrack on the SPIDER-like plan (object guidance)", overrides=dict(PLAN_RECIPE), plan="spider"
    ),
    "maniptrans": Method("trained", "ManipTrans-like", preset="maniptrans"),
    "dexmachina": Method("trained", "DexMachina-like", preset="dexmachina"),
}
"""The report's methods by name; add an entry to add a method. Any other name is a ConTrack ablation
variant (:mod:`contrack.train.variants`)."""
TRAINED_METHODS = tuple(name for name, m in METHODS.items() if m.kind == "trained" and m.plan is None)
LABELS = {name: m.label for name, m in METHODS.items()}


def method_spec(name: str) -> Method:
    """The :class:`Method` of a name: a :data:`METHODS` entry or an ablation variant (refused when unknown)."""
    if name in METHODS:
        return METHODS[name]
    return Method("trained", name, overrides=variant_overrides(name))


def guidance_modes() -> tuple[str, ...]:
    """The sampler's guidance modes in this build (``object`` = the virtual object controller)."""
    names = {f.name: f for f in dataclasses.fields(WindowGuidanceSchedule)}
    return tuple(names["mode"].metadata.get("choices", ("object",))) if "mode" in names else ("object",)


def check_methods(names: list[str]) -> list[Method]:
    """The methods of ``names``; one line for a name that is unknown or needs what this build lacks."""
    specs = [method_spec(n) for n in names]
    for name, spec in zip(names, specs):
        if spec.kind == "sampling" and spec.guidance not in guidance_modes():
            raise UserError(
                f"--methods {name}: this build's sampler has no {spec.guidance} guidance "
                f"(contrack spider --guidance {spec.guidance}; modes here: {', '.join(guidance_modes())})"
            )
    return specs


@dataclass
class Budget:
    """What a missing result may cost when it is computed now.

    ``minutes`` > 0: every trained method gets that wall-clock budget (``--max-minutes``; ``updates`` is
    then only a cap); the sampler runs its ``spider_samples`` x ``spider_iterations`` and its minutes are
    recorded beside the others'.
    """

    updates: int = 200
    envs: int = 64
    seed: int = 0
    spider_samples: int = 128
    spider_iterations: int = 16
    train_overrides: dict[tuple[str, ...], Any] = field(default_factory=dict)  # e.g. {("ppo", "init_std"): 0.5}
    minutes: float = 0.0
    checkpoint: str = "last"
    eval_every: int = 50

    def __post_init__(self) -> None:
        if self.checkpoint not in CHECKPOINTS:
            raise UserError(f"--checkpoint: {self.checkpoint!r}, expected one of {', '.join(CHECKPOINTS)}")
        if self.checkpoint == "best" and self.eval_every < 1:
            raise UserError(f"--eval-every: {self.eval_every}, --checkpoint best needs periodic evaluations (>= 1)")


CHECKPOINTS = ("last", "best")
"""Which checkpoint of a trained run the report evaluates: ``last`` (the end of its budget) or ``best`` (its
best periodic evaluation from frame 0, on progress then contact F1; every trained method then trains with
``--eval-every``, whose evaluations are not counted in its minutes)."""


@dataclass
class Report:
    rows: list[dict[str, Any]]  # {"method", "clip", "metrics", "source", "minutes", "plan_minutes"}
    missing: list[tuple[str, str]]  # (method, clip)
    table: dict[str, dict[str, float]]
    minutes: float = 0.0  # the budget of the trained methods (0 = update counts)
    checkpoint: str = "last"  # which checkpoint of the trained runs is reported (CHECKPOINTS)
    perturbation: PerturbationConfig | None = None
    perturbed_rows: list[dict[str, Any]] = field(default_factory=list)  # as ``rows``, perturbed metrics
    perturbed_table: dict[str, dict[str, float]] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "methods": self.table,
            "budget_minutes": self.minutes,
            "checkpoint": self.checkpoint,
            "per_clip": [
                {
                    **r["metrics"],
                    "method": r["method"],
                    "clip": r["clip"],
                    "source": r["source"],
                    "minutes": r["minutes"],
                    "plan_minutes": r.get("plan_minutes"),
                }
                for r in self.rows
            ],
            "missing": [{"method": m, "clip": c} for m, c in self.missing],
        }
        if self.perturbation is not None:
            out["perturbed"] = {
                "perturbation": dataclasses.asdict(self.perturbation),
                "methods": self.perturbed_table,
                "per_clip": [
                    {**r["metrics"], "method": r["method"], "clip": r["clip"], "source": r["source"]}
                    for r in self.perturbed_rows
                ],
            }
        return out

    def markdown(self) -> str:
        methods = list(self.table)
        lines = markdown_table("Main comparison", methods, self.table, LABELS, what="clips")
        if self.minutes > 0:
            lines += [f"Budget: {self.minutes:g} min of training per trained method and clip.", ""]
        if self.checkpoint == "best":
            lines += [
                "Trained methods: the best checkpoint of each run (its best periodic evaluation from frame 0, "
                "progress then contact F1; the evaluations are not counted in its minutes).",
                "",
            ]
        lines += [
            "Minutes: a run's training time (log.csv wall_s: rollouts and updates, evaluations and checkpoints "
            "excluded), the sampler's wall time; plan minutes: the sampler's time for the plan a run trained on.",
            "",
        ]
        if self.perturbation is not None and self.perturbed_table:
            p = self.perturbation
            lines += markdown_table(
                f"Perturbed ({p.episodes} episodes per clip, seed {p.seed}: mass / friction ±{p.mass_scale:g} / "
                f"±{p.friction_scale:g}, kp / kd ±{p.kp_scale:g} / ±{p.kd_scale:g}, {p.action_delay_steps} step "
                f"action delay, object pose noise {1000 * p.object_pos_noise_m:g} mm / {p.object_yaw_noise_deg:g} deg)",
                list(self.perturbed_table),
                self.perturbed_table,
                LABELS,
                what="clips; each run the mean over its episodes",
            )
        if self.missing:
            lines += [
                "Missing (not on disk, not computed; left out of the means): "
                + ", ".join(f"{m} on {c}" for m, c in self.missing),
                "",
            ]
        return "\n".join(lines + per_clip_table(self.rows))


def _fmt(v: Any, digits: int = 3) -> str:
    return "n/a" if v is None or not math.isfinite(float(v)) else f"{float(v):.{digits}f}"


def per_clip_table(rows: list[dict[str, Any]]) -> list[str]:
    """The per-clip table: one line per (method, clip) with its minutes used and where it came from."""
    lines = [
        "## Per clip",
        "",
        "| Method | Clip | Progress | Contact F1 | Obj pos (m) | Minutes | Plan minutes | Source |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        m = r["metrics"]
        lines.append(
            f"| {LABELS.get(r['method'], r['method'])} | {r['clip']} | {_fmt(m.get('progress'))} "
            f"| {_fmt(m.get('contact_f1'))} | {_fmt(m.get('obj_pos_err_m'), 4)} | {_fmt(r['minutes'], 2)} "
            f"| {_fmt(r.get('plan_minutes'), 2)} | {r['source']} |"
        )
    return [*lines, ""]


def write_scatter(rows: list[dict[str, Any]], out: Path) -> Path:
    """A PNG of progress against contact F1, one point per (method, clip), one colour per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.5), dpi=120)
    drawn = 0
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = [(r["metrics"].get("contact_f1"), r["metrics"].get("progress")) for r in rows if r["method"] == method]
        pts = [(float(f1), float(p)) for f1, p in pts if f1 is not None and p is not None]
        if pts:
            f1s, progress = zip(*pts)
            ax.scatter(f1s, progress, label=LABELS.get(method, method), s=36, alpha=0.8)
            drawn += 1
    ax.set_xlabel("contact F1")
    ax.set_ylabel("progress")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    if drawn:
        ax.legend(fontsize=8, loc="lower right")
    else:
        ax.set_title("no result with a defined contact F1", fontsize=9)
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out


def _read_json(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _replay(clip: Path, out: Path) -> dict[str, Any]:
    cached = _read_json(out)
    if cached is not None:
        return cached
    metrics = replay_clip(clip)
    write_text_atomic(out, json.dumps(metrics, indent=2) + "\n")
    return metrics


def _run_minutes(run: Path) -> float | None:
    path = checkpoint_path(run)
    return float(load_checkpoint(path)["wall_s"]) / 60.0 if path.is_file() else None


def _train_config(spec: Method, budget: Budget) -> TrainConfig:
    cfg = with_overrides(preset_config({("run", "preset"): spec.preset}), spec.overrides)
    timed: dict[tuple[str, ...], Any] = {("run", "max_minutes"): budget.minutes} if budget.minutes > 0 else {}
    if budget.checkpoint == "best":
        timed[("run", "eval_every")] = budget.eval_every
    return with_overrides(
        cfg,
        {
            ("run", "updates"): budget.updates,
            ("env", "num_envs"): budget.envs,
            ("run", "seed"): budget.seed,
            ("run", "progress_bar"): False,
            **timed,
            **budget.train_overrides,
        },
    ).validate()


def _trained(
    method: str,
    clip: Path,
    run: Path,
    budget: Budget,
    run_missing: bool,
    log: Callable[[str], None],
    overwrite: bool = False,
    plan: Path | None = None,
) -> tuple[dict | None, str]:
    cfg = _train_config(method_spec(method), budget)
    which = budget.checkpoint
    if checkpoint_path(run).is_file():
        state = load_checkpoint(checkpoint_path(run))
        found = config_differences(state["config"], cfg)
        want_plan = None if plan is None else str(plan.resolve())
        if state.get("plan") != want_plan:
            found.insert(0, f"plan {state.get('plan')} in the run, {want_plan} now")
        has_checkpoint = checkpoint_path(run, which).is_file()
        if not has_checkpoint:
            found.append("no best checkpoint (trained without --eval-every)")
        diffs = "; ".join(found)
        if diffs and run_missing and overwrite:
            log(f"report: {run} was trained with other settings ({diffs}): training it again (--overwrite)")
        elif state["finished"] and has_checkpoint:
            if diffs:
                log(
                    f"report: {run} was trained with other settings than this report's ({diffs}): "
                    "reported as it is (--run-missing --overwrite trains it again)"
                )
            stored = run / evaluation_file_name(which)
            if stored.is_file():
                return _read_json(stored), "disk"
            return evaluate_run(run, checkpoint=which), "disk (evaluated now)"
        elif state["finished"]:
            log(f"report: {run} has no best checkpoint: left out (--run-missing --overwrite trains it again)")
            return None, "missing"
        else:
            log(
                f"report: {run} is unfinished (update {state['update']} of {state['config']['run']['updates']})"
                + ("" if run_missing else ": left out (--run-missing continues it)")
            )
    if not run_missing:
        return None, "missing"
    what = f"{budget.minutes:g} min" if budget.minutes > 0 else f"{budget.updates} updates"
    log(f"report: training {method} on {clip.stem} ({what}, {budget.envs} envs{', on a plan' if plan else ''})")
    train_run(str(clip), cfg, run, overwrite=overwrite, plan=plan)
    return evaluate_run(run, checkpoint=which), "computed now"


def _spider(
    clip: Path, traj: Path, budget: Budget, run_missing: bool, log: Callable[[str], None], guidance: str = "object"
) -> tuple[dict | None, str]:
    metrics_path = traj.with_suffix("").with_suffix(".json")
    if traj.is_file():
        cached = _read_json(metrics_path)
        if cached is None:
            cached = evaluate_trajectory(traj)
            write_text_atomic(metrics_path, json.dumps(cached, indent=2) + "\n")
        return cached, "disk"
    if not run_missing:
        return None, "missing"
    log(
        f"report: sampling spider ({guidance} guidance) on {clip.stem} "
        f"({budget.spider_samples} samples x {budget.spider_iterations} iterations)"
    )
    base = SpiderConfig()
    sampling = dataclasses.replace(
        base.sampling, num_samples=budget.spider_samples, max_iterations=budget.spider_iterations
    )
    extra: dict[str, Any] = {}
    if guidance != "object":  # check_methods made sure the mode exists in this build
        mode: dict[str, Any] = {"mode": guidance}
        extra["guidance"] = dataclasses.replace(base.guidance, **mode)
    cfg = dataclasses.replace(base, sampling=sampling, seed=budget.seed, **extra)
    result = run_spider(clip, cfg, out=traj, progress=False)
    write_text_atomic(metrics_path, json.dumps({**result.metrics, "wall_s": result.wall_s}, indent=2) + "\n")
    return result.metrics, "computed now"


def _spider_minutes(traj: Path) -> float | None:
    cached = _read_json(traj.with_suffix("").with_suffix(".json"))
    wall = None if cached is None else cached.get("wall_s")
    return None if wall is None else float(wall) / 60.0


def build_report(
    clips: list[Path],
    methods: list[str],
    results_dir: Path,
    budget: Budget | None = None,
    run_missing: bool = False,
    log: Callable[[str], None] = lambda s: None,
    overwrite: bool = False,
    perturb: PerturbationConfig | None = None,
) -> Report:
    """Collect (or compute) every (method, clip) result and aggregate mean +- std over clips per method.

    ``overwrite``: unfinished runs are trained again from scratch instead of continued. ``perturb``: also the
    perturbed evaluation of every result found (module docstring).
    """
    budget = budget or Budget()
    specs = check_methods(methods)
    for clip in clips:
        if not clip.is_file():
            raise UserError(f"{clip}: clip file not found (expected an .h5 clip)")
    rows: list[dict[str, Any]] = []
    missing: list[tuple[str, str]] = []
    perturbed: list[dict[str, Any]] = []
    metrics: dict[str, Any] | None
    for method, spec in zip(methods, specs):
        for clip in clips:
            name = clip.stem
            minutes: float | None = None
            plan_minutes: float | None = None
            if spec.kind == "replay":
                metrics, source = _replay(clip, results_dir / "replay" / f"{name}.json"), "computed (replay)"
            elif spec.kind == "sampling":
                traj = results_dir / method / f"{name}.traj.h5"
                metrics, source = _spider(clip, traj, budget, run_missing, log, spec.guidance)
                minutes = _spider_minutes(traj)
            else:
                plan = None
                if spec.plan is not None:
                    plan = results_dir / spec.plan / f"{name}.traj.h5"
                    plan_metrics, _ = _spider(clip, plan, budget, run_missing, log, METHODS[spec.plan].guidance)
                    if plan_metrics is None:
                        missing.append((method, name))
                        continue
                    plan_minutes = _spider_minutes(plan)
                run = results_dir / method / name
                metrics, source = _trained(method, clip, run, budget, run_missing, log, overwrite, plan)
                minutes = _run_minutes(run)
            if metrics is None:
                missing.append((method, name))
                continue
            row = {"method": method, "clip": name, "metrics": metrics, "source": source, "minutes": minutes}
            rows.append({**row, "plan_minutes": plan_minutes})
            if perturb is not None:
                p_metrics, p_source = _perturbed(method, spec, clip, results_dir, perturb, log, budget.checkpoint)
                perturbed.append({"method": method, "clip": name, "metrics": p_metrics, "source": p_source})
    table = aggregate(rows, key="method") if rows else {}
    p_table = aggregate(perturbed, key="method") if perturbed else {}
    return Report(rows, missing, table, budget.minutes, budget.checkpoint, perturb, perturbed, p_table)


def _perturbed(
    method: str,
    spec: Method,
    clip: Path,
    results_dir: Path,
    config: PerturbationConfig,
    log: Callable[[str], None],
    checkpoint: str = "last",
) -> tuple[dict[str, Any], str]:
    """The perturbed metrics of a result that exists (module docstring): from disk when recorded with the
    same settings, else evaluated now and stored."""
    name = clip.stem
    if spec.kind == "replay":
        path = results_dir / "replay" / f"{name}.perturbed.json"
    elif spec.kind == "sampling":
        path = results_dir / method / f"{name}.perturbed.json"
    else:
        path = results_dir / method / name / evaluation_file_name(checkpoint, perturbed=True)
    cached = _read_json(path)
    same_protocol = cached is not None and cached.get("protocol") == PERTURBED_PROTOCOL
    if cached is not None and same_protocol and cached.get("perturbation") == dataclasses.asdict(config):
        return cached, "disk"
    log(f"report: perturbed evaluation of {method} on {name} ({config.episodes} episodes, seed {config.seed})")
    if spec.kind == "replay":
        metrics = evaluate_replay_perturbed(clip, config)
    elif spec.kind == "sampling":
        metrics = evaluate_trajectory_perturbed(results_dir / method / f"{name}.traj.h5", config)
    else:
        run = results_dir / method / name
        return evaluate_run(run, checkpoint=checkpoint, perturb=config), "computed now"  # writes its file
    write_text_atomic(path, json.dumps(metrics, indent=2) + "\n")
    return metrics, "computed now"
