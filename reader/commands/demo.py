"""`dronelight demo`: the main job, end to end."""
from __future__ import annotations

from pathlib import Path

from painter.commands import emit_json, info


def register(sub) -> None:
    p = sub.add_parser("demo", help="the main job: glove gestures -> painting -> camera -> reader -> alarm")
    p.add_argument("--text", default="SOS", help="message gestured and painted (default SOS)")
    p.add_argument("--out", default="out", type=Path, help="output folder (default out/)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args) -> int:
    from ..demo import run_demo

    log = (lambda m: None) if args.json else info
    result = run_demo(args.text, args.out, args.seed, log=log)
    if args.json:
        emit_json(result)
    else:
        info(f"read {result['read']!r}; alarm: {result['alarm_rule'] or 'none'}; "
             f"{result['seconds']} s; results in {args.out}/")
    return 0


