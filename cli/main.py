"""The ``contrack`` command: one subcommand per pipeline stage.

Each stage module in :data:`COMMAND_MODULES` exposes ``register(subparsers)``, which adds its parser(s)
and sets ``func`` to a callable taking the parsed arguments and returning an exit code. A module may also
expose ``register_bench(bench_subparsers)`` to add a ``contrack bench <name>`` benchmark. User errors
(:class:`contrack.core.errors.UserError`), I/O errors (``OSError``: a full disk, a permission denied) and
command-line errors are printed as one line on stderr with exit code 1; a command-line error names the
(sub)command whose flags were wrong, e.g. ``contrack train: error: argument --learning-rate: 'nan' is not
a finite number (see 'contrack train --help')``. A command stopped by SIGINT / SIGTERM after saving
(:class:`contrack.core.errors.Interrupted`) prints how to continue and exits with 130 / 143.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import typing

# Headless rendering: MuJoCo picks its GL backend when it is first imported. EGL (Mesa) works without a
# display; set MUJOCO_GL=osmesa (or glfw on a desktop) to choose another.
os.environ.setdefault("MUJOCO_GL", "egl")
# OpenMP threads (torch's intra-op pool: the PPO epochs use every usable core) spin only briefly before they
# sleep (GNU OpenMP's GOMP_SPINCOUNT, read when torch loads): between the many small kernels of a minibatch
# step they stay awake (a sleeping pool made two threads barely faster than one), and during physics and on
# a machine shared with other work they do not steal cores. Either variable set by the user wins.
if "OMP_WAIT_POLICY" not in os.environ:
    os.environ.setdefault("GOMP_SPINCOUNT", "10000")

from contrack import __version__
from contrack.core.errors import Interrupted, UserError

#: Subcommand modules, in the order ``contrack --help`` lists them.
COMMAND_MODULES = [
    "contrack.cli.inspect_cmd",
    "contrack.cli.robot_cmd",
    "contrack.cli.synth_cmd",
    "contrack.cli.retarget_cmd",
    "contrack.cli.refine_cmd",
    "contrack.cli.contacts_cmd",
    "contrack.cli.sim_cmd",
    "contrack.cli.train_cmd",
    "contrack.cli.spider_cmd",
    "contrack.cli.export_cmd",
    "contrack.cli.render_cmd",
    "contrack.cli.report_cmd",
    "contrack.cli.batch_cmd",
    "contrack.cli.demo_cmd",
]


class CommandParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line naming its (sub)command, exit code 1.

    Subparsers inherit the class, so ``contrack train --bogus`` reports ``contrack train: error: ...``.
    """

    def error(self, message: str) -> typing.NoReturn:
        self.exit(1, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def chosen_parser(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    """The innermost (sub)parser that ``args`` went through, e.g. the one of ``contrack bench sim``."""
    while True:
        action = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        if action is None:
            return parser
        name = getattr(args, action.dest, None)
        if name not in action.choices:
            return parser
        parser = action.choices[name]


def parse_args(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """Parse ``argv``; unknown flags are reported by the subcommand that was chosen, not the top level."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        chosen_parser(parser, args).error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def build_parser() -> argparse.ArgumentParser:
    parser = CommandParser(
        prog="contrack",
        description="Human hand-object motion capture -> bimanual xArm7 + XHAND1 robot motion.",
    )
    parser.add_argument("--version", action="version", version=f"contrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench = sub.add_parser("bench", help="benchmarks: print one JSON line with figures and ratios to a baseline")
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCH")

    def _bench_help(_args: argparse.Namespace) -> int:
        bench.print_help()
        return 2

    bench.set_defaults(func=_bench_help)
    for name in COMMAND_MODULES:
        module = importlib.import_module(name)
        module.register(sub)
        if hasattr(module, "register_bench"):
            module.register_bench(bench_sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parse_args(parser, argv)
    except SystemExit as exc:  # --help, --version, or a command-line error already printed
        return exc.code if isinstance(exc.code, int) else int(exc.code is not None)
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
    except BrokenPipeError:  # the reader of our output went away (`contrack eval RUN | head`)
        # Python would complain again when it flushes stdout at exit: point it at /dev/null first.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as exc:  # the system refused a read or write (permissions, disk full, ...)
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
