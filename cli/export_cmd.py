"""``contrack export-real`` (CSV per arm) and ``contrack stream`` (the same rows over TCP)."""

from __future__ import annotations

import argparse
import sys

from contrack.core.argtypes import POSITIVE_FLOAT, port
from contrack.core.outputs import check_output
from contrack.export.real import ExportConfig, export_joint_commands
from contrack.train.run_folder import CLIP_HELP


def _config(args: argparse.Namespace) -> ExportConfig:
    return ExportConfig(period_s=args.period, slowdown=args.slowdown, force=args.force)


def _export(args: argparse.Namespace) -> int:
    from contrack.export.sources import load_joint_source

    check_output(args.out, [args.source], kind="folder")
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

    from contrack.export.sources import load_joint_source
    from contrack.export.stream import send_rows

    src = load_joint_source(args.source, args.checkpoint, args.clip)
    with tempfile.TemporaryDirectory() as tmp:  # the same checks as export-real; the CSVs are discarded
        res = export_joint_commands(src.q, src.rate_hz, src.sides, tmp, src.provenance, _config(args))
    print(f"streaming {len(res.times)} rows to {args.host}:{args.port} every {args.period:g} s ...", flush=True)
    sent = send_rows(res.times, res.rows, src.sides, args.period, args.host, args.port,
                     reconnect_s=args.reconnect_wait if args.reconnect else None,
                     log=lambda line: print(line, file=sys.stderr, flush=True))
    print(f"sent {sent} rows")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", help="run folder, trajectory file (.h5) or clip file (its reference qpos)")
    p.add_argument("--period", type=POSITIVE_FLOAT, default=ExportConfig.period_s, help="controller update period in s (default 0.15)")
    p.add_argument("--slowdown", type=POSITIVE_FLOAT, default=ExportConfig.slowdown, help="play the motion this many times slower (default 1)")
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
    p.add_argument("--port", type=port, required=True, help="controller TCP port (1-65535)")
    p.add_argument("--reconnect", action="store_true",
                   help="when the controller drops the connection, wait for a new one and resume with the last "
                   "row sent (default: stop with one line and exit code 1)")
    p.add_argument("--reconnect-wait", type=POSITIVE_FLOAT, default=60.0, metavar="S",
                   help="with --reconnect: how long to wait for the controller, in s (default 60)")
    p.set_defaults(func=_stream)
