"""``contrack bench train``: end-to-end steps/s and the physics / rewards+obs / acting / learning split."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout

from _cli_checks import one_line_error
from conftest import release_clip

from contrack.cli.main import main
from contrack.train.bench import PAPER_ENV_STEPS

PARTS = ("physics", "rewards_obs", "acting", "learning", "other")


def test_bench_train_split_on_a_release_clip():
    clip = release_clip("Cuboid_01")
    argv = ["bench", "train", str(clip), "--envs", "4", "--updates", "1", "--warmup", "0"]
    argv += ["--num-minibatches", "2", "--num-epochs", "1", "--actor-hidden", "32", "--critic-hidden", "32", "--json"]
    out = io.StringIO()
    with redirect_stdout(out):
        assert main(argv) == 0
    res = json.loads(out.getvalue().strip().splitlines()[-1])
    assert res["env_steps"] == 4 * 16 and res["physics"] == "mujoco"
    assert res["device"]["learner"] == "cpu" and res["device"]["physics"].startswith("cpu")
    split = res["split"]
    assert set(split) == set(PARTS) and all(split[k]["s"] >= 0 for k in PARTS)
    assert abs(sum(split[k]["share"] for k in PARTS) - 1.0) < 0.01
    assert split["physics"]["s"] > 0 and split["learning"]["s"] > 0
    rate = res["env_steps"] / res["wall_s"]
    assert abs(res["env_steps_per_s"] - rate) <= 0.1 + 1e-3 * rate
    assert abs(res["paper_budget_hours"] - PAPER_ENV_STEPS / rate / 3600) <= 0.01 + 1e-3 * res["paper_budget_hours"]
    assert res["env_only_steps_per_s"] >= res["env_steps_per_s"]


def test_bench_train_unknown_physics_is_one_line(capfd):
    clip = release_clip("Cuboid_01")
    assert main(["bench", "train", str(clip), "--physics", "bogus", "--json"]) == 1
    one_line_error(capfd, "bogus")


def test_gpu_check_script_parses():
    import subprocess
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "gpu_check.sh"
    assert subprocess.run(["bash", "-n", str(script)], capture_output=True).returncode == 0
