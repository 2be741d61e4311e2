"""`dronelight glyphs` and `dronelight plan`."""
from __future__ import annotations

from pathlib import Path

from .. import glyphs as G
from . import emit_json, info, parse_floats


def register(sub) -> None:
    p = sub.add_parser("glyphs", help="list the glyph library (letters, digits, signs, meanings)")
    p.add_argument("--font", default=G.DEFAULT_FONT, help="Hershey font name (default futural)")
    p.add_argument("--json", action="store_true", help="print the library as JSON")
    p.set_defaults(func=cmd_glyphs)

    p = sub.add_parser("plan", help="plan a message as a timed, LED-synced flight path")
    p.add_argument("--text", required=True, help="message: A-Z, 0-9, space, <heart>, <arrow>")
    p.add_argument("--out", required=True, type=Path, help="output plan file")
    p.add_argument("--format", default="json", choices=["json"], help="output format")
    p.add_argument("--height", type=float, default=1.0, help="letter height in metres (default 1.0)")
    p.add_argument("--v-max", type=float, default=1.0, help="speed limit m/s (default 1.0)")
    p.add_argument("--a-max", type=float, default=2.0, help="acceleration limit m/s^2 (default 2.0)")
    p.add_argument("--layout", default="inplace", choices=["inplace", "row"])
    p.add_argument("--color", default="1,1,1", help="LED colour R,G,B in 0..1 (default white)")
    p.add_argument("--font", default=G.DEFAULT_FONT)
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=cmd_plan)


def cmd_glyphs(args) -> int:
    meta = G.metadata(args.font)
    if args.json:
        emit_json({"font": args.font, "glyphs": meta})
    else:
        for m in meta:
            print(f"{m['name']:6} {m['kind']:6} {m['strokes']} strokes" + (f"  {m['meaning']}" if m["meaning"] else ""))
    return 0


def cmd_plan(args) -> int:
    from ..plan import plan_text

    color = parse_floats(args.color, 3, "--color")
    plan = plan_text(args.text, height=args.height, v_max=args.v_max, a_max=args.a_max, layout=args.layout,
                     color=color, font=args.font)
    plan.save(args.out)
    summary = {"out": str(args.out), "text": plan.text, "duration_s": round(plan.duration_s, 3),
               "samples": len(plan.t), "chars": list(plan.chars)}
    if args.json:
        emit_json(summary)
    else:
        info(f"planned {plan.text!r}: {plan.duration_s:.1f} s, {len(plan.chars)} characters -> {args.out}")
    return 0
