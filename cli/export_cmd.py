"""``contrack export-real`` (CSV per arm) and ``contrack stream`` (the same rows over TCP).

Both take :class:`~contrack.export.real.ExportConfig` (recorded in ``export.json``): ``--period``,
``--slowdown``, ``--force``, and every field with ``--set PATH=VALUE`` (e.g. ``--set velocity_scale=0.8``).
"""

from __future__ import annotations

import argparse
import sys

from contrack.core import config_tree
from contrack.core.argtypes import POSITIVE_FLOAT, port
from contrack.core.config_tree import Flag
from contrack.core.outputs import check_output
from contrack.export.real import ExportConfig, export_joint_commands
from contrack.train.run_folder import CLIP_HELP

EXPORT_FLAGS: dict[config_tree.Path, Flag] = {
    ("period_s",): Flag("period", "controller update period in s", type=POSITIVE_FLOAT),
    ("slowdown",): Flag("slowdown", "play the motion this many times slower", type=POSITIVE_FLOAT),
    ("force",): Flag("force", "write even when a velocity or effort check fails", const=True),
}
"""Named flags of :class:`~contrack.export.real.ExportConfig` fields (the rest: ``--set``)."""


def _config(args: argparse.Namespace) -> ExportConfig:
    return config_tree.replace(ExportConfig(), config_tree.given(args, ExportConfig, EXPORT_FLAGS))


def _export(args: argparse.Namespace) -> int:
    from contrack.export.sources import load_joint_source

    check_output(args.out, [args.source], kind="folder")
    src = load_joint_source(args.source, args.checkpoint, args.clip)
    cfg = _config(args)
    res = export_joint_commands(src.q, src.rate_hz, src.sides, args.out, src.provenance, cfg)
    print(
        f"wrote {', '.join(str(f) for f in res.files)}: {len(res.times)} rows every {cfg.period_s:g} s, "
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
    cfg = _config(args)
    with tempfile.TemporaryDirectory() as tmp:  # the same checks as export-real; the CSVs are discarded
        res = export_joint_commands(src.q, src.rate_hz, src.sides, tmp, src.provenance, cfg)
    print(f"streaming {len(res.times)} rows to {args.host}:{args.port} every {cfg.period_s:g} s ...", flush=True)
    sent = send_rows(
        res.times,
        res.rows,
        src.sides,
        cfg.period_s,
        args.host,
        args.port,
        reconnect_s=args.reconnect_wait if args.reconnect else None,
        log=lambda line: print(line, file=sys.stderr, flush=True),
    )
    print(f"sent {sent} rows")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", help="run folder, trajectory file (.h5) or clip file (its reference qpos)")
    config_tree.add_arguments(p, ExportConfig, EXPORT_FLAGS, set_help="e.g. --set velocity_scale=0.8")
    p.add_argument(
        "--checkpoint", choices=("last", "best"), default="last", help="which checkpoint of a run folder (default last)"
    )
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
    p.add_argument(
        "--reconnect",
        action="store_true",
        help="when the controller drops the connection, wait for a new one and resume with the last "
        "row sent (default: stop with one line and exit code 1)",
    )
    p.add_argument(
        "--reconnect-wait",
        type=POSITIVE_FLOAT,
        default=60.0,
        metavar="S",
        help="with --reconnect: how long to wait for the controller, in s (default 60)",
    )
    p.set_defaults(func=_stream)
