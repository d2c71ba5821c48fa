"""A readable summary of a clip: hands, objects, frames, rate, which groups exist."""

from __future__ import annotations

from typing import Any

import numpy as np

from contrack.datasets.clip import Clip


def _groups(clip: Clip) -> list[str]:
    present = ["qpos", "object_tracks"]
    if clip.contacts is not None:
        present.append(f"contacts ({len(clip.contacts.names)} segments)")
    if clip.link_contacts is not None:
        present.append(f"link_contacts ({len(clip.link_contacts.names)} links)")
    if clip.articulations:
        present.append("articulation " + ", ".join(f"{i}-{j}" for i, j in sorted(clip.articulations)))
    if clip.human:
        present.append("human")
    if clip.robot:
        present.append("robot")
    if clip.meta is not None:
        present.append("meta")
    return present


def clip_summary(clip: Clip) -> dict[str, Any]:
    """Facts about a clip as a JSON-friendly dict."""
    hands = [
        {
            "index": h,
            "side": side,
            "base_translation": clip.base_translation[h].astype(np.float64).round(4).tolist(),
            "urdf": clip.urdf_name[h] if h < len(clip.urdf_name) else "",
        }
        for h, side in enumerate(clip.sides)
    ]
    objects = []
    for i, o in enumerate(clip.objects):
        extent = (o.vertices.max(axis=0) - o.vertices.min(axis=0)).astype(np.float64)
        objects.append(
            {
                "index": i,
                "name": o.name,
                "vertices": int(len(o.vertices)),
                "faces": int(len(o.faces)),
                "extent_m": extent.round(4).tolist(),
            }
        )
    summary: dict[str, Any] = {
        "clip": clip.name,
        "frames": clip.num_frames,
        "fps": clip.frame_rate,
        "duration_s": round(clip.duration_s, 4),
        "hands": hands,
        "objects": objects,
        "groups": _groups(clip),
    }
    if clip.meta is not None:
        summary["meta"] = {
            "schema_version": clip.meta.schema_version,
            "source_dataset": clip.meta.source_dataset,
            "sequence_id": clip.meta.sequence_id,
            "frame_range": list(clip.meta.frame_range) if clip.meta.frame_range else None,
            "stages": [s.name for s in clip.meta.stages],
        }
    return summary


def format_summary(summary: dict[str, Any]) -> str:
    lines = [
        f"clip      {summary['clip']}",
        f"frames    {summary['frames']} at {summary['fps']:g} fps ({summary['duration_s']:.2f} s)",
    ]
    for h in summary["hands"]:
        lines.append(f"hand {h['index']}    {h['side']:5s}  base {h['base_translation']}  {h['urdf']}")
    for o in summary["objects"]:
        lines.append(
            f"object {o['index']}  {o['name'] or '-'}  {o['vertices']} vertices, {o['faces']} faces, "
            f"extent {o['extent_m']} m"
        )
    lines.append("groups    " + ", ".join(summary["groups"]))
    meta = summary.get("meta")
    if meta:
        lines.append(
            f"source    {meta['source_dataset'] or '-'} {meta['sequence_id'] or ''} frames {meta['frame_range']}"
        )
        lines.append("stages    " + (" -> ".join(meta["stages"]) or "-"))
    return "\n".join(lines)
