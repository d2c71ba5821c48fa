"""On the synthetic GRAB data, contact occupancy and contacting segments match what the generator placed.

Runs the chain ``contrack synth grab`` -> ``contrack retarget grab`` -> ``contrack contacts`` and compares
with the generator's ``synthetic_truth.json``, whose layout is (see :mod:`contrack.datasets.synthetic`)::

    {"sequences": {"<name>": {"sequence": "<path of the .npz, relative to the json>",
                              "frames": T,
                              "hands": {"left"|"right": {"contact_frames": [t, ...],
                                                         "segments": ["index_distal", ...]}}}}}

``contact_frames``: frames where the generator put the hand's fingers on the object; ``segments``: the
finger segments it placed on the surface then.
"""

from __future__ import annotations

import json

import numpy as np

from contrack.datasets.clip import read_clip


def test_synthetic_grab_contacts_match_generator(tmp_path):
    from contrack.cli.main import main

    data = tmp_path / "grab"
    assert main(["synth", "grab", "--out", str(data)]) == 0
    truth_path = next(data.rglob("synthetic_truth.json"))
    truth = json.loads(truth_path.read_text())
    checked = 0
    for name, seq in truth["sequences"].items():
        clip_path = tmp_path / f"{name}.h5"
        assert main(["retarget", "grab", str(truth_path.parent / seq["sequence"]), "--out", str(clip_path)]) == 0
        assert main(["contacts", str(clip_path)]) == 0
        clip = read_clip(clip_path)
        assert clip.meta.stages[-1].params["source"] == "mano"
        names = clip.contacts.names
        flags = np.logical_or.reduce([t.is_contact.astype(bool) for t in clip.contacts.per_object])  # (T, H, 15)
        for h, side in enumerate(clip.sides):
            placed = seq["hands"].get(side)
            if placed is None:
                continue
            want = np.zeros(clip.num_frames, bool)
            want[np.asarray(placed["contact_frames"], dtype=int)] = True
            got = flags[:, h].any(axis=1)
            agreement = float(np.mean(got == want))
            assert agreement >= 0.95, f"{name} {side}: per-frame contact agreement {agreement:.3f}"
            assert abs(got.mean() - want.mean()) <= 0.05, (
                f"{name} {side}: occupancy {got.mean():.3f} vs {want.mean():.3f}"
            )
            if want.any():
                seg_idx = [names.index(s) for s in placed["segments"]]
                on_placed = flags[want][:, h][:, seg_idx].mean(axis=0)
                assert np.all(on_placed >= 0.9), f"{name} {side}: placed segments flagged {on_placed.round(2).tolist()}"
                others = [i for i in range(len(names)) if i not in seg_idx]
                stray = flags[:, h][:, others].any(axis=1).mean()
                assert stray <= 0.05, (
                    f"{name} {side}: segments the generator did not place touch in {stray:.1%} of frames"
                )
            checked += 1
    assert checked > 0
