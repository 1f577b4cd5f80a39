"""``moka-rt parse-reply``: parse and validate a VLM reply read on stdin.

Prints the canonical JSON (exit 0) or one line saying what is wrong (exit 1). A motion reply is
checked against marks given by ``--points`` (``P`` labels on the grasped object, ``Q`` labels on
the unattached one) and the grid given by ``--grid COLSxROWS``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import TextIO

import msgspec

from moka_rt.msgs import Mark, MarkSet, PlannedSubtask
from moka_rt.reasoning.errors import ReplyError
from moka_rt.reasoning.replies import parse_check, parse_motion, parse_plan, parse_single

DEFAULT_POINTS = "P1,P2,P3,P4,P5,Q1,Q2,Q3,Q4,Q5"


def _grid(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(n) for n in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--grid {text!r}: expected COLSxROWS, e.g. 5x5") from None
    if not (1 <= cols <= 26 and rows >= 1):
        raise argparse.ArgumentTypeError(f"--grid {text!r}: expected 1-26 columns, 1+ rows")
    return cols, rows


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="moka-rt parse-reply", description=__doc__)
    parser.add_argument("--stage", required=True, choices=("plan", "motion", "single", "check"))
    parser.add_argument(
        "--points", default=DEFAULT_POINTS, help="drawn mark labels, comma-separated"
    )
    parser.add_argument("--grid", type=_grid, default=(5, 5), help="COLSxROWS (default 5x5)")
    parser.add_argument("--grasped", default=None, help="object_grasped (default: set iff P marks)")
    parser.add_argument(
        "--unattached", default=None, help="object_unattached (default: iff Q marks)"
    )
    return parser


def markset_for(
    labels: Sequence[str], grid: tuple[int, int], grasped: str, unattached: str
) -> MarkSet:
    """A MarkSet holding ``labels`` (P on ``grasped``, others on ``unattached``) on a grid."""
    cols, rows = grid
    marks = [
        Mark(label=label, x=0, y=0, object=grasped if label.upper().startswith("P") else unattached)
        for label in labels
    ]
    return MarkSet(
        width=cols * 100, height=rows * 100, marks=marks, grid_rows=rows, grid_cols=cols, tiles=[]
    )


def _canonical(value: object) -> str:
    return json.dumps(msgspec.to_builtins(value, order="deterministic"), sort_keys=True)


def main(
    argv: Sequence[str] | None = None, stdin: TextIO | None = None, stdout: TextIO | None = None
) -> int:
    """Run the command; ``argv`` excludes the ``parse-reply`` word. Returns the exit code."""
    args = _parser().parse_args(argv)
    stdin, stdout = stdin or sys.stdin, stdout or sys.stdout
    text = stdin.read()
    labels = [label.strip() for label in args.points.split(",") if label.strip()]
    has_p = any(label.upper().startswith("P") for label in labels)
    has_q = any(not label.upper().startswith("P") for label in labels)
    grasped = args.grasped if args.grasped is not None else ("grasped object" if has_p else "")
    unattached = (
        args.unattached if args.unattached is not None else ("unattached object" if has_q else "")
    )
    markset = markset_for(labels, args.grid, grasped, unattached)
    try:
        if args.stage == "plan":
            result: object = [msgspec.structs.asdict(s) for s in parse_plan(text)]
        elif args.stage == "motion":
            subtask = PlannedSubtask("", object_grasped=grasped, object_unattached=unattached)
            result = msgspec.structs.asdict(parse_motion(text, markset, subtask))
        elif args.stage == "single":
            result = [
                {**msgspec.structs.asdict(s), **msgspec.structs.asdict(m)}
                for s, m in parse_single(text, markset)
            ]
        else:
            result = parse_check(text)._asdict()
    except ReplyError as error:
        stdout.write(f"{args.stage} reply rejected: {error}\n")
        return 1
    stdout.write(_canonical(result) + "\n")
    return 0
