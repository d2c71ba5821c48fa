"""Every env kind satisfies the env contract of ``contrack.sim.api``; its drivers probe nothing else.

* each kind of :func:`contrack.sim.factory.make_env` is a :class:`TrackingEnvAPI` (the MuJoCo env also a
  :class:`GuidedEnvAPI`, the point-mass env not), with every method of the protocols taking the declared
  parameters and every property of the declared type and shape;
* a step's ``info`` has the declared layout (:data:`STEP_INFO` for the MuJoCo env: keys in order, shapes,
  dtypes, the fill of envs not stepped, on a full, a partly frozen and an all-frozen step;
  :data:`EPISODE_INFO` with the declared shapes and dtype kinds for every kind);
* ``step_targets(q_ref[f] + clip(a) * action_scale)`` is ``step(a)``, bit for bit, for every kind;
* the packages that drive envs contain no ``hasattr`` probing.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import pytest

from contrack.datasets.toy import make_toy_clip
from contrack.sim.api import EPISODE_INFO, STEP_INFO, GuidedEnvAPI, PerturbableEnvAPI, StepResult, TrackingEnvAPI
from contrack.sim.config import EnvConfig, SimConfig
from contrack.sim.factory import ENV_KINDS, make_env

ROOT = Path(__file__).resolve().parents[1]
DRIVERS = ("train", "evaluation", "baselines", "export", "experiments")
N = 3


@pytest.fixture(scope="module", params=ENV_KINDS)
def kind(request) -> str:
    return request.param


def _make(kind: str) -> TrackingEnvAPI:
    if kind == "toy":
        return make_env("toy", EnvConfig(num_envs=N), kind="toy", toy_frames=20)
    return make_env(make_toy_clip(seconds=1.0), EnvConfig(num_envs=N, sim=SimConfig(nthread=1)), kind=kind)


@pytest.fixture()
def env(kind, tmp_path, monkeypatch):
    monkeypatch.setenv("CONTRACK_CACHE", str(tmp_path / "cache"))
    e = _make(kind)
    yield e
    e.close()


def _members(proto: type) -> dict[str, object]:
    """The protocol's own members (its bases' included): name -> function or property."""
    out: dict[str, object] = {}
    for cls in reversed(proto.__mro__):
        if cls is object or not getattr(cls, "_is_protocol", False):
            continue
        out.update(
            {k: v for k, v in vars(cls).items() if not k.startswith("_") and (callable(v) or isinstance(v, property))}
        )
    return out


def _params(fn: object) -> list[tuple[str, object]]:
    sig = inspect.signature(fn)  # type: ignore[arg-type]
    return [(p.name, p.default) for p in sig.parameters.values() if p.name != "self"]


def test_every_kind_satisfies_the_contract(env, kind):
    assert isinstance(env, TrackingEnvAPI)
    assert isinstance(env, GuidedEnvAPI) == (kind == "mujoco")
    assert isinstance(env, PerturbableEnvAPI) == (kind == "mujoco")
    protos = (TrackingEnvAPI, GuidedEnvAPI, PerturbableEnvAPI) if kind == "mujoco" else (TrackingEnvAPI,)
    for proto in protos:
        for name, member in _members(proto).items():
            if isinstance(member, property):
                assert not callable(getattr(env, name)), f"{kind}: {name} is a method, the contract a value"
            else:
                assert _params(getattr(env, name)) == _params(member), (
                    f"{kind}: {name}{inspect.signature(getattr(env, name))}"
                )
    for name in ("num_envs", "num_frames", "obs_dim", "critic_obs_dim", "action_dim", "state_dim", "unstable_count"):
        assert isinstance(getattr(env, name), int) and getattr(env, name) >= 0, name
    assert env.num_envs == N
    assert env.q_ref.shape == (env.num_frames, env.action_dim)
    assert env.action_scale.shape == (env.action_dim,) and (env.action_scale > 0).all()
    assert set(env.hands) <= {"right", "left"} and (kind == "toy") == (env.hands == ())
    assert isinstance(env.eval_mode, bool) and len(env.thresholds) == 2
    assert env.reference_states().shape == (env.num_frames, env.state_dim)
    obs, critic = env.observations()
    assert obs.shape == (N, env.obs_dim) and critic.shape == (N, env.critic_obs_dim)
    assert env.capture_states().shape == (N, env.state_dim)


def _check_info(res: StepResult, kind: str, sizes: dict[str, int], stepped: np.ndarray) -> None:
    info = res.info
    if kind == "mujoco":
        assert list(info) == list(STEP_INFO)
    assert set(EPISODE_INFO) <= set(info)
    for key, value in info.items():
        spec = STEP_INFO[key]
        assert value.shape == spec.shape(N, sizes), key
        if kind == "mujoco":
            assert value.dtype == spec.dtype, key
            assert (value[~stepped] == spec.fill).all(), key  # envs not stepped show the declared fill
        else:
            assert value.dtype.kind == np.dtype(spec.dtype).kind, key


def test_step_info_has_the_declared_layout(env, kind):
    sizes = {"O": 1, "H": 1, "L": 10 if kind == "mujoco" else 2}
    zero = np.zeros((N, env.action_dim))
    _check_info(env.step(zero), kind, sizes, np.ones(N, bool))
    last = env.num_frames - 1
    env.reset_envs(np.arange(N), np.array([last, 0, 0]))
    assert env.step(zero).truncated.tolist() == [True, False, False]
    if kind == "mujoco":  # the MuJoCo env freezes ended envs until their reset
        res = env.step(zero)
        _check_info(res, kind, sizes, np.array([False, True, True]))
        assert res.info["frozen"].tolist() == [True, False, False]
        env.reset_envs(np.arange(N), np.full(N, last))
        env.step(zero)
        res = env.step(zero)
        _check_info(res, kind, sizes, np.zeros(N, bool))
        assert res.info["frozen"].all() and res.truncated.all()


def test_step_targets_is_step_with_the_residual_applied(kind, tmp_path, monkeypatch):
    monkeypatch.setenv("CONTRACK_CACHE", str(tmp_path / "cache"))
    a_env, b_env = _make(kind), _make(kind)
    try:
        rng = np.random.default_rng(1)
        for _ in range(4):
            a = rng.uniform(-1.5, 1.5, (N, a_env.action_dim))
            ra = a_env.step(a)
            rb = b_env.step_targets(b_env.q_ref[ra.frame] + np.clip(a, -1.0, 1.0) * b_env.action_scale)
            np.testing.assert_array_equal(a_env.capture_states(), b_env.capture_states())
            np.testing.assert_array_equal(ra.frame, rb.frame)
            for g in ra.rewards:
                np.testing.assert_array_equal(ra.rewards[g], rb.rewards[g])
            np.testing.assert_array_equal(ra.obs, rb.obs)
    finally:
        a_env.close()
        b_env.close()


def test_drivers_do_not_probe_envs():
    hits = [
        f"{p.relative_to(ROOT)}:{i}"
        for pkg in DRIVERS
        for p in sorted((ROOT / pkg).rglob("*.py"))
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if "hasattr(" in line
    ]
    assert hits == []
