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


def parse_floats(text: str, n: int, name: str) -> tuple:
    from ..errors import InputError

    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{name} must be {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{name} must be {n} comma-separated finite numbers, got {text!r}")
    return vals
