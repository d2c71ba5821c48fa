"""``--device``: the learner on a torch device, one batched copy per env step, checkpoints on either device."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from _cli_checks import one_line_error

from contrack.cli.main import main
from contrack.core.errors import UserError
from contrack.train.checkpointing import checkpoint_path
from contrack.train.device import device_name, resolve_device, to_device
from contrack.train.evaluate_run import evaluate_run, load_policy

TOY = ["--env", "toy", "--envs", "8", "--actor-hidden", "16", "16", "--critic-hidden", "16", "16"]
QUIET = ["--no-plots", "--no-progress-bar"]


def test_resolve_device(monkeypatch):
    assert resolve_device("cpu") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    with pytest.raises(UserError, match="--device cuda: no CUDA device is available"):
        resolve_device("cuda")
    with pytest.raises(UserError, match="expected one of cpu, cuda, auto"):
        resolve_device("tpu")
    assert device_name(torch.device("cpu")) == "cpu"


def test_packed_copy_gives_the_same_values():
    rng = np.random.default_rng(0)
    arrays = [rng.normal(size=(5, 3)), rng.random(5) > 0.5, rng.normal(size=(5, 2)).astype(np.float32)]
    cpu = torch.device("cpu")
    one_by_one, packed = to_device(arrays, cpu), to_device(arrays, cpu, pack=True)
    for a, b, src in zip(one_by_one, packed, arrays):
        assert b.shape == src.shape and b.dtype == torch.float32
        assert torch.equal(a, b)
        assert torch.equal(b, torch.from_numpy(np.asarray(src, dtype=np.float32)))


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_cuda_is_one_line(tmp_path, capfd):
    assert main(["train", "toy", "--out", str(tmp_path / "r"), "--device", "cuda", *TOY, *QUIET]) == 1
    one_line_error(capfd, "--device cuda", "no CUDA device")
    assert not checkpoint_path(tmp_path / "r").exists()


def test_device_recorded_and_checkpoint_loads_anywhere(tmp_path, capfd):
    run = tmp_path / "r"
    assert main(["train", "toy", "--out", str(run), "--updates", "2", "--device", "cpu", *TOY, *QUIET]) == 0
    meta = json.loads((run / "config.json").read_text())
    assert meta["device"] == "cpu" and meta["config"]["run"]["device"] == "cpu"
    first = evaluate_run(run, write=False)
    # the same checkpoint through --device auto (the CPU here; a GPU where there is one) and on resume
    policy, _, _ = load_policy(run, device="auto")
    assert next(policy.parameters()).device == resolve_device("auto")
    again = evaluate_run(run, write=False, device="auto")
    if resolve_device("auto").type == "cpu":
        assert again == first
    assert (
        main(["train", "toy", "--out", str(run), "--resume", "--updates", "3", "--device", "auto", *TOY, *QUIET]) == 0
    )
    assert json.loads((run / "config.json").read_text())["config"]["run"]["device"] == "auto"
