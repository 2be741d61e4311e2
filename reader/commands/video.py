"""`dronelight render` and `dronelight composite`: film a flight, make a long exposure."""
from __future__ import annotations

import time
from pathlib import Path

from painter.commands import emit_json, info
from painter.errors import InputError


def register(sub) -> None:
    p = sub.add_parser("render", help="film a flight log as a night video")
    p.add_argument("--log", required=True, type=Path, help="flight log JSON (from `dronelight fly`)")
    p.add_argument("--out", required=True, type=Path, help="output video (.mp4)")
    p.add_argument("--camera", type=Path, help="camera JSON (see README)")
    p.add_argument("--scene", default="night", choices=["clear", "night", "city"])
    p.add_argument("--distractors", type=int, default=0)
    p.add_argument("--width", type=int)
    p.add_argument("--height", type=int)
    p.add_argument("--fps", type=float)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("composite", help="long-exposure composite of a video")
    p.add_argument("video")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--mode", default="lighten", choices=["lighten", "mean", "comet", "lighten-bg"])
    p.add_argument("--start", type=float, default=0.0)
    p.add_argument("--end", type=float)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_composite)


def cmd_render(args) -> int:
    from dataclasses import replace

    from painter.drones import FlightLog

    from ..camera import Camera
    from ..render import render_frames, write_video

    log = FlightLog.load(args.log)
    cam = Camera.load(args.camera) if args.camera else Camera()
    over = {k: v for k, v in (("width", args.width), ("height", args.height), ("fps", args.fps)) if v is not None}
    if any(v <= 0 for v in over.values()) or args.distractors < 0:
        raise InputError("--width, --height, --fps must be positive and --distractors >= 0")
    cam = replace(cam, **over)
    t0 = time.time()
    n = write_video(render_frames(log, cam, scene=args.scene, distractors=args.distractors, seed=args.seed),
                    args.out, cam.fps)
    res = {"out": str(args.out), "frames": n, "seconds": round(time.time() - t0, 2)}
    emit_json(res) if args.json else info(f"{n} frames -> {args.out}")
    return 0



def cmd_composite(args) -> int:
    import cv2

    from ..composite import composite, video_frames

    img = composite(video_frames(args.video, args.start, args.end), args.mode)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), img):
        raise InputError(f"{args.out}: cannot write the image (use .png or .jpg)")
    emit_json({"out": str(args.out), "mode": args.mode}) if args.json else info(f"composite -> {args.out}")
    return 0


