"""`dronelight glyphs`, `dronelight plan` (in every export format) and `dronelight plot`."""
from __future__ import annotations

from pathlib import Path

from .. import glyphs as G
from ..export import DEFAULT_HOME
from . import emit_json, info, parse_floats


def register(sub) -> None:
    p = sub.add_parser("glyphs", help="list the glyph library (letters, digits, signs, meanings)")
    p.add_argument("--font", default=G.DEFAULT_FONT, help="Hershey font name (default futural)")
    p.add_argument("--json", action="store_true", help="print the library as JSON")
    p.set_defaults(func=cmd_glyphs)

    p = sub.add_parser("plan", help="plan a message as a timed, LED-synced flight path")
    p.add_argument("--text", required=True, help="message: A-Z, 0-9, space, <heart>, <arrow>")
    p.add_argument("--out", required=True, type=Path, help="output plan file")
    p.add_argument("--format", default="json", choices=["json", "csv", "crazyflie", "qgc"],
                   help="json (lossless plan), csv (t,x,y,z,r,g,b setpoints), crazyflie (Poly4D pieces + LED "
                        "events, JSON), qgc (QGroundControl .plan mission)")
    p.add_argument("--height", type=float, default=1.0, help="letter height in metres (default 1.0)")
    p.add_argument("--v-max", type=float, default=1.0, help="speed limit m/s (default 1.0)")
    p.add_argument("--a-max", type=float, default=2.0, help="acceleration limit m/s^2 (default 2.0)")
    p.add_argument("--layout", default="inplace", choices=["inplace", "row"])
    p.add_argument("--color", default="1,1,1", help="LED colour R,G,B in 0..1 (default white)")
    p.add_argument("--font", default=G.DEFAULT_FONT)
    p.add_argument("--base", type=float, default=1.0, help="height of the letters' baseline in metres (default 1.0)")
    p.add_argument("--volume", default=None,
                   help="flight volume (geofence) XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX in metres (default a 5 m box)")
    p.add_argument("--home", default=",".join(map(str, DEFAULT_HOME)),
                   help="qgc: home LAT,LON,ALT the local metres are placed around (default PX4 SITL's)")
    p.add_argument("--led", default="relay:0", help="qgc: LED output relay:N or servo:N[:OFF_PWM:ON_PWM]")
    p.add_argument("--png", type=Path, default=None, help="also draw the plan in 3-D to this PNG")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("plot", help="draw a plan, and the flown path, in 3-D (PNG)")
    p.add_argument("--plan", required=True, type=Path, help="plan JSON (from `dronelight plan`)")
    p.add_argument("--log", type=Path, default=None, help="flight log JSON (from `dronelight fly`)")
    p.add_argument("--out", required=True, type=Path, help="output PNG")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_plot)


def cmd_glyphs(args) -> int:
    meta = G.metadata(args.font)
    if args.json:
        emit_json({"font": args.font, "glyphs": meta})
    else:
        for m in meta:
            print(f"{m['name']:6} {m['kind']:6} {m['strokes']} strokes" + (f"  {m['meaning']}" if m["meaning"] else ""))
    return 0


def cmd_plan(args) -> int:
    from .. import export
    from ..plan import kinematics, plan_text

    color = parse_floats(args.color, 3, "--color")
    volume = None
    if args.volume is not None:
        v = parse_floats(args.volume, 6, "--volume")
        volume = {"min": list(v[:3]), "max": list(v[3:])}
    home = parse_floats(args.home, 3, "--home")
    led = export.parse_led(args.led)
    plan = plan_text(args.text, height=args.height, v_max=args.v_max, a_max=args.a_max, layout=args.layout,
                     color=color, base=args.base, volume=volume, font=args.font)
    export.save(plan, args.out, args.format, **({"home": home, "led": led} if args.format == "qgc" else {}))
    if args.png:
        export.plot_png(plan, args.png)
    speed, acc = kinematics(plan.t, plan.xyz)
    summary = {"out": str(args.out), "format": args.format, "text": plan.text,
               "duration_s": round(plan.duration_s, 3), "samples": len(plan.t), "chars": list(plan.chars),
               "max_speed_mps": round(float(speed.max()), 3), "max_accel_mps2": round(float(acc.max()), 3)}
    if args.format == "crazyflie":
        summary["pieces"] = len(export.crazyflie_pieces(plan))
    if args.json:
        emit_json(summary)
    else:
        info(f"planned {plan.text!r}: {plan.duration_s:.1f} s, {len(plan.chars)} characters -> {args.out}")
    return 0


def cmd_plot(args) -> int:
    from ..drones import FlightLog
    from ..export import plot_png
    from ..plan import FlightPlan

    plan = FlightPlan.load(args.plan)
    log = FlightLog.load(args.log) if args.log else None
    plot_png(plan, args.out, log=log)
    if args.json:
        emit_json({"out": str(args.out), "text": plan.text, "flown": log is not None})
    else:
        info(f"drew {plan.text!r} -> {args.out}")
    return 0
