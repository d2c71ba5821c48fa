"""Real-robot export: CSV layout and timing, limits, velocity/effort checks, the TCP stream round trip."""

from __future__ import annotations

import csv
import json
import socket
import threading

import numpy as np
import pytest

from contrack.cli.main import main
from contrack.core.errors import UserError
from contrack.datasets.clip import write_clip
from contrack.datasets.toy import make_toy_clip
from contrack.export.real import ExportConfig, export_joint_commands, inverse_dynamics
from contrack.export.stream import PROTOCOL
from contrack.robot.spec import joint_limits, urdf_joint_names


@pytest.fixture()
def toy_clip_path(tmp_path):
    return write_clip(make_toy_clip(seconds=2.0, fps=30.0), tmp_path / "toy.h5")


def _read_csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=np.float64)


def test_csv_columns_time_and_limits(toy_clip_path, tmp_path):
    out = tmp_path / "csv"
    assert main(["export-real", str(toy_clip_path), "--out", str(out)]) == 0
    header, data = _read_csv(out / "right_arm.csv")
    assert header == ["time_s", *urdf_joint_names("right")] and len(header) == 20
    np.testing.assert_allclose(np.diff(data[:, 0]), 0.15, atol=1e-6)  # monotonic, at the period
    assert data[0, 0] == 0.0 and data[-1, 0] <= 59 / 30 + 1e-9
    lim = joint_limits("right")
    assert (data[:, 1:] >= lim.lower - 1e-6).all() and (data[:, 1:] <= lim.upper + 1e-6).all()
    sidecar = json.loads((out / "export.json").read_text())
    assert sidecar["period_s"] == 0.15 and sidecar["rows"] == len(data)
    assert sidecar["clip"] == str(toy_clip_path) and sidecar["violations"] == []
    assert 0 < sidecar["max_velocity_ratio"] < 1 and 0 < sidecar["max_effort_ratio"] < 1


def test_clamps_out_of_limit_targets(tmp_path):
    q = np.zeros((10, 1, 19))
    q[:, 0, 7 + 4] = 2.2  # index_joint1 above its 1.919 limit
    q[:, 0, 3] = 0.3
    res = export_joint_commands(q, 60.0, ["left"], tmp_path, {"clip": "x"}, ExportConfig(period_s=0.05))
    assert res.clamped == len(res.times)
    assert res.rows[:, 0, 11].max() == pytest.approx(1.919)


def test_velocity_check_fires_on_a_jump(tmp_path):
    q = np.zeros((60, 1, 19))
    q[:, 0, 3] = 0.5
    q[:, 0, 6] = np.clip((np.arange(60) - 30) / 6.0, 0.0, 1.0)  # joint7 turns 1 rad in 0.1 s (0.5 -> 0.6 s)
    with pytest.raises(UserError, match=r"right joint7 needs .* rad/s at t = 0\.60 s \(velocity limit 3\.140 rad/s\)"):
        export_joint_commands(q, 60.0, ["right"], tmp_path / "refused", {}, ExportConfig())
    assert not (tmp_path / "refused").exists()  # nothing written
    res = export_joint_commands(q, 60.0, ["right"], tmp_path / "forced", {}, ExportConfig(force=True))
    assert [v.joint for v in res.violations] == ["joint7"]
    assert json.loads((tmp_path / "forced" / "export.json").read_text())["violations"][0]["kind"] == "velocity"
    # a quarter of the speed is within the limit
    res = export_joint_commands(q, 60.0, ["right"], tmp_path / "slow", {}, ExportConfig(slowdown=4.0))
    assert res.violations == [] and res.max_velocity_ratio < 1.0


def test_inverse_dynamics_gravity_and_effort_check(tmp_path):
    # Pinocchio's RNEA on our model equals MuJoCo's inverse dynamics (M qacc + bias) on the same model.
    import mujoco

    from contrack.robot.mjcf import robot_spec

    rng = np.random.default_rng(3)
    lim = joint_limits("left")
    q = rng.uniform(np.maximum(lim.lower, -2.0), np.minimum(lim.upper, 2.0), size=(7, 19))
    tau = inverse_dynamics(q, 0.15, "left")
    model = robot_spec("left").compile()
    model.body_gravcomp[:] = 0.0  # the reference: rigid-body dynamics only
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_DAMPER | mujoco.mjtDisableBit.mjDSBL_SPRING
    data = mujoco.MjData(model)
    qd = np.gradient(q, 0.15, axis=0)
    qdd = np.gradient(qd, 0.15, axis=0)
    for k in range(len(q)):
        data.qpos[:], data.qvel[:], data.qacc[:] = q[k], qd[k], qdd[k]
        mujoco.mj_inverse(model, data)
        np.testing.assert_allclose(tau[k], data.qfrc_inverse, atol=1e-6 * (1 + np.abs(data.qfrc_inverse).max()))
    assert np.abs(tau[:, 1]).max() > 5.0  # the shoulder carries the arm
    # A violent finger motion needs more than the 0.4 N m distal-joint effort limit.
    t = np.arange(120) / 60.0
    fast = np.zeros((120, 1, 19))
    fast[:, 0, 3] = 0.5
    fast[:, 0, 13] = 0.9 + 0.9 * np.sign(np.sin(2 * np.pi * 2.5 * t))  # mid_joint2 bang-bang
    with pytest.raises(UserError, match="effort limit"):
        export_joint_commands(
            fast, 60.0, ["left"], tmp_path / "x", {}, ExportConfig(period_s=0.01, velocity_scale=100.0)
        )


def test_stream_round_trip(toy_clip_path, tmp_path):
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    received: list[str] = []

    def serve():
        conn, _ = server.accept()
        with conn, conn.makefile("r") as f:
            received.extend(line.rstrip("\n") for line in f)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    assert main(["stream", str(toy_clip_path), "--port", str(port), "--period", "0.02"]) == 0
    thread.join(timeout=10)
    server.close()
    header = json.loads(received[0])
    assert header["protocol"] == PROTOCOL and header["arms"][0]["joints"] == urdf_joint_names("right")
    rows = [json.loads(line) for line in received[1:-1]]
    assert json.loads(received[-1]) == {"end": True, "rows": len(rows)} and len(rows) == header["rows"]
    # the streamed rows are exactly the CSV rows of export-real at the same period
    assert main(["export-real", str(toy_clip_path), "--out", str(tmp_path / "csv"), "--period", "0.02"]) == 0
    _, data = _read_csv(tmp_path / "csv" / "right_arm.csv")
    np.testing.assert_allclose([r["t"] for r in rows], data[:, 0], atol=1e-6)
    np.testing.assert_allclose([r["q"]["right"] for r in rows], data[:, 1:], atol=1e-6)


def test_stream_reports_refused_connection(toy_clip_path, capsys):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    assert main(["stream", str(toy_clip_path), "--port", str(port)]) == 1
    assert f"cannot connect to 127.0.0.1:{port}" in capsys.readouterr().err
