"""The ``contrack`` command: one subcommand per pipeline stage.

Each stage module in :data:`COMMAND_MODULES` exposes ``register(subparsers)``, which adds its parser(s)
and sets ``func`` to a callable taking the parsed arguments and returning an exit code. A module may also
expose ``register_bench(bench_subparsers)`` to add a ``contrack bench <name>`` benchmark. User errors
(:class:`contrack.core.errors.UserError`) are printed as one line on stderr with exit code 1; a command
stopped by SIGINT / SIGTERM after saving (:class:`contrack.core.errors.Interrupted`) prints how to continue
and exits with 130 / 143.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# Headless rendering: MuJoCo picks its GL backend when it is first imported. EGL (Mesa) works without a
# display; set MUJOCO_GL=osmesa (or glfw on a desktop) to choose another.
os.environ.setdefault("MUJOCO_GL", "egl")

from contrack import __version__
from contrack.core.errors import Interrupted, UserError

#: Subcommand modules, in the order ``contrack --help`` lists them.
COMMAND_MODULES = [
    "contrack.cli.inspect_cmd",
    "contrack.cli.robot_cmd",
    "contrack.cli.synth_cmd",
    "contrack.cli.retarget_cmd",
    "contrack.cli.contacts_cmd",
    "contrack.cli.sim_cmd",
    "contrack.cli.train_cmd",
    "contrack.cli.spider_cmd",
    "contrack.cli.export_cmd",
    "contrack.cli.render_cmd",
    "contrack.cli.report_cmd",
    "contrack.cli.demo_cmd",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="contrack",
        description="Human hand-object motion capture -> bimanual xArm7 + XHAND1 robot motion.",
    )
    parser.add_argument("--version", action="version", version=f"contrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench = sub.add_parser("bench", help="benchmarks: print one JSON line with figures and ratios to a baseline")
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCH")
    bench.set_defaults(func=lambda _args: (bench.print_help(), 2)[1])
    for name in COMMAND_MODULES:
        module = importlib.import_module(name)
        module.register(sub)
        if hasattr(module, "register_bench"):
            module.register_bench(bench_sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except Interrupted as exc:
        print(str(exc), file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
