"""Dataset folders and batch stages (issue 15): a synthetic GRAB root of 6 sequences, one corrupted.

* ``retarget grab --all``: 5 ok, 1 failed with the reader's message, exit code 1; a second run skips all of
  them in under 10 % of the first run's time; ``contacts DATASET`` then annotates the 5;
* a changed retarget setting (``--set``) reruns retarget for every clip and marks contacts stale;
* a batch killed (SIGKILL) mid-way finishes the rest when run again, redoing nothing it had finished;
* ``--ray`` (local, 2 CPUs) gives the same index and the same clip contents as ``--workers 2``.

Sequences are cut to 20 frames (``--frames 76:96``, where both kinds of scene have contacts) to stay small.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _synth_data import scratch

from contrack.cli.main import main
from contrack.datasets.clip import read_clip
from contrack.datasets.dataset_index import read_index
from contrack.experiments.batch_bench import bench_batch

FRAMES = "76:96"
BAD = "clips/s1_cubesmall_pass_2.h5"


@pytest.fixture(scope="module", autouse=True)
def _stop_workers():
    yield
    from contrack.experiments.batch import shutdown_pools

    shutdown_pools()  # the worker processes the batches kept


@pytest.fixture(scope="module")
def root() -> Path:
    from contrack.datasets.synth_grab import write_grab

    folder = scratch() / "grab6"
    write_grab(folder, seed=0, sequences=6)
    seq = folder / "grab" / "s1" / "cubesmall_pass_2.npz"
    seq.write_bytes(seq.read_bytes()[:4000])  # truncated: not a zip file any more
    return folder


def retarget(root: Path, out: Path, *extra: str) -> int:
    args = ["retarget", "grab", "--root", str(root / "grab"), "--mano-dir", str(root / "mano"), "--all"]
    return main([*args, "--out", str(out), "--frames", FRAMES, "--no-bar", *extra])


def _stages(records: dict, stage: str) -> dict:
    return {k: {f: v for f, v in r["stages"][stage].items() if f != "seconds"} for k, r in records.items()}


@pytest.fixture(scope="module")
def dataset(root: Path) -> tuple[Path, float]:
    """The batch run once with ``--workers 2`` (retarget + contacts); its retarget seconds."""
    out = scratch() / "ds"
    t0 = time.perf_counter()
    assert retarget(root, out, "--workers", "2") == 1  # one clip failed
    seconds = time.perf_counter() - t0
    assert main(["contacts", str(out), "--workers", "2", "--no-bar"]) == 0
    return out, seconds


def test_retarget_all_records_failures_and_skips_done_clips(root: Path, dataset: tuple[Path, float], capsys) -> None:
    out, first = dataset
    records = read_index(out)
    assert len(records) == 6
    ok = [k for k, r in records.items() if r["status"] == "ok"]
    assert len(ok) == 5 and BAD not in ok
    bad = records[BAD]
    assert bad["status"] == "failed" and "cubesmall_pass_2.npz" in bad["error"] and "not a zip file" in bad["error"]
    assert "\n" not in bad["error"]
    for key in ok:
        r = records[key]
        assert r["frames"] == 20 and r["source"] == {
            "dataset": "grab",
            "sequence": r["source"]["sequence"],
            "frames": [76, 96],
        }
        assert r["hands"] == ["left", "right"] and r["objects"] == ["cubesmall"]
        assert set(r["stages"]) == {"retarget", "contacts"} and (out / key).is_file()
        assert read_clip(out / key).contacts is not None
    mtimes = {k: (out / k).stat().st_mtime_ns for k in ok}
    one, three = read_clip(out / "clips/s1_cubesmall_pass_1.h5"), read_clip(out / "clips/s1_cubesmall_pass_3.h5")
    assert not np.allclose(one.objects[0].translations, three.objects[0].translations, atol=1e-3)  # distinct

    capsys.readouterr()
    t0 = time.perf_counter()
    assert retarget(root, out, "--workers", "2") == 1  # the failure is still reported
    second = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert "0 done, 5 skipped (up to date), 1 failed" in err and "not a zip file" in err
    assert second < 0.1 * first, (second, first)
    assert {k: (out / k).stat().st_mtime_ns for k in ok} == mtimes
    assert read_index(out) == records

    assert main(["contacts", str(out), "--no-bar"]) == 0
    assert "0 done, 5 skipped" in capsys.readouterr().err

    assert main(["inspect", str(out)]) == 1
    text = capsys.readouterr().out
    assert "6 clips, 5 ok, 1 failed" in text and "1 x " in text and "not a zip file" in text
    assert main(["stats", str(out), "--json"]) == 1
    payload = json.loads(capsys.readouterr().out)
    assert payload["totals"]["ok"] == 5 and payload["totals"]["frames"] == 100
    assert len(payload["clips"]) == 6 and all(
        r["contact_occ"] is not None for r in payload["clips"] if r["status"] == "ok"
    )
    assert main(["stats", str(out), "--csv"]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("clip,") and len(lines) == 8 and lines[-1].startswith("TOTAL")


def test_changed_setting_reruns_retarget_and_marks_contacts_stale(
    root: Path, dataset: tuple[Path, float], capsys
) -> None:
    out = scratch() / "ds_set"
    shutil.copytree(dataset[0], out)
    before = read_index(out)
    capsys.readouterr()
    assert retarget(root, out, "--workers", "1", "--set", "tip_cost=2") == 1
    assert "5 done, 0 skipped" in capsys.readouterr().err
    after = read_index(out)
    for key, r in after.items():
        if r["status"] != "ok":
            continue
        assert r["stages"]["retarget"]["config_hash"] != before[key]["stages"]["retarget"]["config_hash"]
        assert r["stages"]["retarget"]["input_hash"] == before[key]["stages"]["retarget"]["input_hash"]
        assert r["stages"]["contacts"]["stale"] is True
        q_new, q_old = read_clip(out / key).qpos, read_clip(dataset[0] / key).qpos
        assert not np.array_equal(q_new, q_old)  # the setting changed the result
    assert main(["contacts", str(out), "--workers", "1", "--no-bar"]) == 0
    assert "5 done, 0 skipped" in capsys.readouterr().err
    assert not any(r["stages"].get("contacts", {}).get("stale") for r in read_index(out).values())


def test_killed_batch_finishes_the_rest_when_run_again(root: Path, capsys) -> None:
    out = scratch() / "ds_kill"
    cmd = [sys.executable, "-m", "contrack.cli.main", "retarget", "grab", "--root", str(root / "grab")]
    cmd += ["--mano-dir", str(root / "mano"), "--all", "--out", str(out), "--frames", FRAMES, "--workers", "1"]
    proc = subprocess.Popen(
        [*cmd, "--no-bar"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if sum(r["status"] == "ok" for r in read_index(out).values()) >= 2:
                    break
            except Exception:  # noqa: BLE001 - the index does not exist yet (it is never half-written)
                pass
            time.sleep(0.05)
        assert proc.poll() is None, "the batch finished before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    finished = {k for k, r in read_index(out).items() if r["status"] == "ok"}
    assert 2 <= len(finished) < 5
    capsys.readouterr()
    assert retarget(root, out, "--workers", "1") == 1
    err = capsys.readouterr().err
    assert f"{5 - len(finished)} done, {len(finished)} skipped" in err, err
    records = read_index(out)
    assert sum(r["status"] == "ok" for r in records.values()) == 5 and records[BAD]["status"] == "failed"
    assert all((out / k).is_file() for k, r in records.items() if r["status"] == "ok")


@pytest.fixture(scope="module")
def local_ray():
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")  # read at import, as contrack's --ray sets it
    ray = pytest.importorskip("ray")
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    ray.shutdown()
    for sig, handler in handlers.items():  # ray.init installs its own in the driver and leaves them
        signal.signal(sig, handler)


def test_ray_gives_the_same_dataset_as_workers(root: Path, dataset: tuple[Path, float], local_ray) -> None:
    out = scratch() / "ds_ray"
    assert retarget(root, out, "--ray", "--workers", "2") == 1
    assert main(["contacts", str(out), "--ray", "--workers", "2", "--no-bar"]) == 0
    ref, got = read_index(dataset[0]), read_index(out)

    def strip(records: dict) -> dict:  # every field but the seconds
        return {k: {**r, "stages": {s: _stages({k: r}, s)[k] for s in r["stages"]}} for k, r in records.items()}

    assert strip(got) == strip(ref)
    for key, r in ref.items():
        if r["status"] != "ok":
            continue
        a, b = read_clip(dataset[0] / key), read_clip(out / key)
        np.testing.assert_array_equal(a.qpos, b.qpos)
        for oa, ob in zip(a.objects, b.objects):
            np.testing.assert_array_equal(oa.translations, ob.translations)
            np.testing.assert_array_equal(oa.orientations_xyzw, ob.orientations_xyzw)
        assert a.contacts is not None and b.contacts is not None and a.link_contacts is not None
        assert b.link_contacts is not None and a.contacts.any_contact().any()  # the frames have contacts
        for ca, cb in zip(a.contacts.per_object, b.contacts.per_object):
            np.testing.assert_array_equal(ca.is_contact, cb.is_contact)
            np.testing.assert_array_equal(ca.points, cb.points)
        for ca, cb in zip(a.link_contacts.per_object, b.link_contacts.per_object):
            np.testing.assert_array_equal(ca.is_contact, cb.is_contact)


def test_train_eval_and_report_over_a_dataset(dataset: tuple[Path, float], capsys) -> None:
    """One run per clip x seed; a longer budget continues the runs (resume); eval RUNS; bench report RUNS."""
    runs = scratch() / "runs"
    train = ["train", str(dataset[0]), "--match", "s1/cubesmall_pass_1", "--seeds", "0,1", "--out", str(runs)]
    train += ["--envs", "4", "--workers", "1", "--no-bar", "--set", "run.plots=false"]
    assert main([*train, "--updates", "1"]) == 0
    assert "2 done, 0 skipped" in capsys.readouterr().err
    assert main([*train, "--updates", "2"]) == 0  # continued from update 1, not started again
    assert "2 done, 0 skipped" in capsys.readouterr().err
    records = json.loads((runs / "runs.json").read_text())["runs"]
    assert [(r["run"], r["seed"], r["status"], r["update"]) for r in records] == [
        ("s1_cubesmall_pass_1/seed0", 0, "ok", 2),
        ("s1_cubesmall_pass_1/seed1", 1, "ok", 2),
    ]
    logs = [(runs / r["run"] / "log.csv").read_text().splitlines() for r in records]
    assert [len(log) for log in logs] == [3, 3]  # header + updates 1 and 2, the first row kept from the first call
    assert main([*train, "--updates", "2"]) == 0
    assert "0 done, 2 skipped" in capsys.readouterr().err
    assert main(["eval", str(runs), "--json", "--workers", "1", "--no-bar"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["run"], r["seed"], r["updates"]) for r in rows] == [(r["run"], r["seed"], 2) for r in records]
    assert all(0.0 <= r["progress"] <= 1.0 for r in rows)
    assert main(["bench", "report", str(runs), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert list(report["methods"]) == ["contrack"] and len(report["per_clip"]) == 2 and not report["missing"]
    mean = sum(r["progress"] for r in rows) / 2
    assert abs(report["methods"]["contrack"]["progress"] - mean) < 1e-9


def test_bench_batch_times_the_same_work_three_ways(local_ray) -> None:
    """``bench batch``: every configuration finishes every clip, the ratios are those of the seconds, and
    the local Ray's start is timed apart from its batch."""
    rec = bench_batch(sequences=2, frames=(0, 20), workers=2, ray=True)
    assert [rec[f"{m}_ok"] for m in ("workers_1", "workers_2", "ray_local_2")] == [2, 2, 2]
    assert rec["speedup_workers_over_1"] == pytest.approx(rec["workers_1_seconds"] / rec["workers_2_seconds"])
    assert rec["ray_over_workers"] == pytest.approx(rec["ray_local_2_seconds"] / rec["workers_2_seconds"])
    with_start = (rec["ray_local_2_seconds"] + rec["ray_start_s"]) / rec["workers_2_seconds"]
    assert rec["ray_over_workers_with_start"] == pytest.approx(with_start)
    assert rec["ray_start_s"] >= 0.0 and rec["meets_ray_target"] == (abs(rec["ray_over_workers"] - 1) <= 0.15)
