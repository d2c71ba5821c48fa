"""``contrack export-real`` (CSV per arm) and ``contrack stream`` (the same rows over TCP)."""

from __future__ import annotations

import argparse

from contrack.export.real import ExportConfig, export_joint_commands
from contrack.export.sources import load_joint_source
from contrack.train.run_folder import CLIP_HELP


def _config(args: argparse.Namespace) -> ExportConfig:
    return ExportConfig(period_s=args.period, slowdown=args.slowdown, force=args.force)


def _export(args: argparse.Namespace) -> int:
    src = load_joint_source(args.source, args.checkpoint, args.clip)
    res = export_joint_commands(src.q, src.rate_hz, src.sides, args.out, src.provenance, _config(args))
    print(
        f"wrote {', '.join(str(f) for f in res.files)}: {len(res.times)} rows every {args.period:g} s, "
        f"{res.clamped} values clamped, max velocity {100 * res.max_velocity_ratio:.0f}% and "
        f"max effort {100 * res.max_effort_ratio:.0f}% of the limits"
    )
    for v in res.violations:
        print(f"  forced past a limit: {v}")
    return 0


def _stream(args: argparse.Namespace) -> int:
    import tempfile

    from contrack.export.stream import send_rows

    src = load_joint_source(args.source, args.checkpoint, args.clip)
    with tempfile.TemporaryDirectory() as tmp:  # the same checks as export-real; the CSVs are discarded
        res = export_joint_commands(src.q, src.rate_hz, src.sides, tmp, src.provenance, _config(args))
    print(f"streaming {len(res.times)} rows to {args.host}:{args.port} every {args.period:g} s ...", flush=True)
    sent = send_rows(res.times, res.rows, src.sides, args.period, args.host, args.port)
    print(f"sent {sent} rows")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", help="run folder, trajectory file (.h5) or clip file (its reference qpos)")
    p.add_argument("--period", type=float, default=ExportConfig.period_s, help="controller update period in s (default 0.15)")
    p.add_argument("--slowdown", type=float, default=ExportConfig.slowdown, help="play the motion this many times slower (default 1)")
    p.add_argument("--force", action="store_true", help="write even when a velocity or effort check fails")
    p.add_argument("--checkpoint", choices=("last", "best"), default="last", help="which checkpoint of a run folder (default last)")
    p.add_argument("--clip", default=None, metavar="CLIP", help=CLIP_HELP)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-real", help="joint-command CSV per arm for the real robot (+ export.json sidecar)")
    _common(p)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=_export)

    p = sub.add_parser("stream", help="send the export rows to a controller over TCP (newline-delimited JSON)")
    _common(p)
    p.add_argument("--host", default="127.0.0.1", help="controller host (default 127.0.0.1)")
    p.add_argument("--port", type=int, required=True, help="controller TCP port")
    p.set_defaults(func=_stream)
