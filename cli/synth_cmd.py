"""``contrack synth mano-model | grab | arctic``: generated stand-ins for the licensed model and datasets.

* ``synth mano-model --out DIR``: ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` of the procedural hand model
  (:mod:`contrack.human.synthetic_mano`), same keys, shapes and tree as the MANO files.
* ``synth grab --out DIR [--sequences N]``: a GRAB-layout folder (hand-over and in-hand rotation of a cube;
  N distinct sequences: the scenes turned and moved on the table).
* ``synth arctic --out DIR``: an ARCTIC-layout folder (a hand opens a hinged box lid).

Dataset folders are written atomically (built beside ``DIR``, then renamed) and carry the MANO model and
``synthetic_truth.json`` (the contacts the generator produced). Deterministic for a ``--seed``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from contrack.core.argtypes import POSITIVE_INT
from contrack.core.errors import UserError
from contrack.core.outputs import check_output


def _mano_model(args: argparse.Namespace) -> int:
    from contrack.human.synthetic_mano import write_mano_model

    t0 = time.perf_counter()
    paths = write_mano_model(check_output(args.out, kind="folder"), seed=args.seed, overwrite=args.force)
    for side, path in paths.items():
        print(f"wrote {path} ({side} hand, 778 vertices, 1538 faces, 16 joints)")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _report(truth: dict, out: Path, seconds: float) -> None:
    for name, seq in truth["sequences"].items():
        print(f"  {name}: {seq['frames']} frames at {seq['fps']:g} fps -> {out / seq['sequence']}")
        for side, hand in seq["hands"].items():
            runs = ", ".join(f"[{a}, {b})" for a, b in hand["contact_intervals"]) or "none"
            segs = ", ".join(hand["segments"]) or "-"
            print(f"    {side:5s} contact frames {runs}; segments {segs}")
    print(f"  truth: {out / 'synthetic_truth.json'}")
    print(f"done in {seconds:.1f} s")


def _grab(args: argparse.Namespace) -> int:
    from contrack.datasets.synth_grab import SCENES, write_grab

    scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
    unknown = sorted(set(scenes) - set(SCENES))
    if unknown or not scenes:
        raise UserError(f"--scenes: {','.join(unknown) or 'empty'} (expected a comma list of {', '.join(SCENES)})")
    out = check_output(args.out, kind="folder")
    print(f"generating synthetic GRAB data ({', '.join(scenes)}, seed {args.seed}) ...")
    t0 = time.perf_counter()
    truth = write_grab(out, seed=args.seed, scenes=scenes, replace=args.force, sequences=args.sequences)
    _report(truth, out, time.perf_counter() - t0)
    return 0


def _arctic(args: argparse.Namespace) -> int:
    from contrack.datasets.synth_arctic import write_arctic

    out = check_output(args.out, kind="folder")
    print(f"generating synthetic ARCTIC data (seed {args.seed}) ...")
    t0 = time.perf_counter()
    truth = write_arctic(out, seed=args.seed, replace=args.force)
    _report(truth, out, time.perf_counter() - t0)
    return 0


def _common(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help=f"output folder for the {what}")
    p.add_argument("--seed", type=int, default=0, help="random seed (shape jitter, object placement); default 0")
    p.add_argument("--force", action="store_true", help="replace an existing output")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "synth",
        help="generate a MANO-format hand model and GRAB / ARCTIC-layout demo data",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="synth", metavar="WHAT")
    p.set_defaults(func=lambda _args: (p.print_help(), 2)[1])

    m = sub.add_parser("mano-model", help="write MANO_RIGHT.pkl / MANO_LEFT.pkl of the generated hand model")
    _common(m, "two model files (created if needed)")
    m.set_defaults(func=_mano_model)

    g = sub.add_parser("grab", help="write a GRAB-layout folder: cube hand-over and in-hand rotation")
    _common(g, "dataset (must be new or empty unless --force)")
    g.add_argument("--scenes", default="handover,inhand", help="comma list of scenes: handover, inhand (default both)")
    g.add_argument(
        "--sequences",
        type=POSITIVE_INT,
        default=None,
        metavar="N",
        help="write N distinct sequences: the scenes in turn, repeats turned and moved on the table "
        "(cubesmall_pass_2, ...); default one per scene",
    )
    g.set_defaults(func=_grab)

    a = sub.add_parser("arctic", help="write an ARCTIC-layout folder: a hand opens a hinged box lid")
    _common(a, "dataset (must be new or empty unless --force)")
    a.set_defaults(func=_arctic)


__all__ = ["register"]
