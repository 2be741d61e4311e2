"""Subcommands of the `dronelight` CLI that belong to the painter. Each module has `register(subparsers)`."""
from __future__ import annotations

import json
import math
import sys


def emit_json(obj) -> None:
    """Print one JSON object on one line of stdout (what `--json` promises)."""
    print(json.dumps(obj), flush=True)


def info(msg: str) -> None:
    """Human-readable progress goes to stderr, so stdout stays machine-readable."""
    print(msg, file=sys.stderr, flush=True)


def add_glove_args(p) -> None:
    """The options of a live glove's line protocol (`painter.glovesource`), for the commands that open one."""
    p.add_argument("--units", default="raw", choices=["raw", "g"],
                   help="the glove's line protocol units: raw MPU-6050 counts (default) or g and deg/s")
    p.add_argument("--flex-threshold", type=float, default=None,
                   help="flex reading that means 'hand clasped' (default: the segmenter's)")


def parse_floats(text: str, n: int, name: str) -> tuple:
    from ..errors import InputError

    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{name} must be {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{name} must be {n} comma-separated finite numbers, got {text!r}")
    return vals
