"""`dronelight render` and `dronelight composite`: film a flight, make a long exposure."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from painter.commands import emit_json, info
from painter.errors import InputError

MAX_FPS, MAX_DISTRACTORS = 1000, 50

SCENES = ("clear", "night", "city")
MODES = ("lighten", "mean", "comet", "lighten-bg")


def register(sub) -> None:
    p = sub.add_parser("render", help="film a flight log as a night video")
    p.add_argument("--log", required=True, type=Path, help="flight log JSON (from `dronelight fly`)")
    p.add_argument("--out", required=True, type=Path, help="output video (.mp4 MPEG-4, or .avi MJPEG)")
    p.add_argument("--camera", type=Path, help="camera JSON (see README, 'Camera JSON')")
    p.add_argument("--scene", default="night", choices=SCENES)
    p.add_argument("--distractors", type=int, default=0,
                   help="how many distractor lights (aircraft beacon, car headlights, flickering street light)")
    p.add_argument("--width", type=int, help="override the camera's width in pixels")
    p.add_argument("--height", type=int, help="override the camera's height in pixels")
    p.add_argument("--fps", type=float, help="override the camera's frame rate")
    p.add_argument("--noise", type=float, default=2.5, help="sensor read noise (8-bit units at gain 1)")
    p.add_argument("--gain", type=float, default=1.0, help="sensor gain (brightens signal and noise)")
    p.add_argument("--shake", type=float, default=0.0, metavar="PX",
                   help="camera shake: rms sway of the view per axis in pixels (a mast in gusts, a hand), 0..200")
    p.add_argument("--led-size", type=float, default=0.0, metavar="M",
                   help="the painting light's size in metres (a Crazyflie LED ring ~0.05; 0: a point), 0..0.5")
    p.add_argument("--codec", default="mp4v", choices=["mp4v", "h264"],
                   help="mp4v: MPEG-4 through OpenCV; h264: fragmented MP4 through ffmpeg (survives truncation)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("composite", help="long-exposure composite of a video")
    p.add_argument("video", help="video file, camera device index or URL")
    p.add_argument("--out", required=True, type=Path, help="output image (.png or .jpg)")
    p.add_argument("--mode", default="lighten", choices=MODES)
    p.add_argument("--start", type=float, default=0.0, help="first second of the video to use")
    p.add_argument("--end", type=float, help="last second of the video to use")
    p.add_argument("--window", type=float, help="only the last WINDOW seconds (sliding-window composite)")
    p.add_argument("--comet-s", type=float, help="comet mode: fade time constant in seconds")
    p.add_argument("--fill-gaps", action="store_true", help="draw the LED's path between far-apart frames")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_composite)


def cmd_render(args) -> int:
    """Render a flight log into a video file."""
    from dataclasses import replace

    from tqdm import tqdm

    from painter.drones import FlightLog

    from ..camera import Camera
    from ..render import MAX_LED_SIZE_M, MAX_SHAKE_PX, render_frames, write_video

    log = FlightLog.load(args.log)
    cam = Camera.load(args.camera) if args.camera else Camera()
    over = {k: v for k, v in (("width", args.width), ("height", args.height), ("fps", args.fps)) if v is not None}
    if any(v <= 0 for v in over.values()) or args.distractors < 0 or args.noise < 0 or args.gain <= 0:
        raise InputError("--width, --height, --fps and --gain must be positive, --distractors and --noise >= 0")
    if not 0 <= args.shake <= MAX_SHAKE_PX:
        raise InputError(f"--shake must be 0..{MAX_SHAKE_PX:g} pixels")
    if not 0 <= args.led_size <= MAX_LED_SIZE_M:
        raise InputError(f"--led-size must be 0..{MAX_LED_SIZE_M:g} metres")
    if over.get("fps", 0) > MAX_FPS or args.distractors > MAX_DISTRACTORS:
        raise InputError(f"--fps at most {MAX_FPS} and --distractors at most {MAX_DISTRACTORS}")
    cam = replace(cam, **over)
    if "fps" in over:
        cam = replace(cam, shutter_s=min(cam.shutter_s, 1.0 / cam.fps))
    cam = Camera.from_json(cam.to_json(), source="camera (with overrides)")
    total = int((log.t[-1] - log.t[0]) * cam.fps) + 1
    t0 = time.perf_counter()
    frames = render_frames(log, cam, scene=args.scene, distractors=args.distractors, seed=args.seed,
                           noise=args.noise, gain=args.gain, shake_px=args.shake, led_size_m=args.led_size)
    bar = tqdm(frames, total=total, desc="render", unit="frame", disable=total < 300 or not sys.stderr.isatty(),
               mininterval=1)
    n = write_video(bar, args.out, cam.fps, codec=args.codec)
    sec = time.perf_counter() - t0
    res = {"out": str(args.out), "frames": n, "width": cam.width, "height": cam.height, "fps": cam.fps,
           "scene": args.scene, "distractors": args.distractors, "shake_px": args.shake,
           "led_size_m": args.led_size, "codec": args.codec,
           "seconds": round(sec, 2)}
    emit_json(res) if args.json else info(f"{n} frames ({cam.width}x{cam.height}, {args.scene}) -> {args.out}")
    return 0


def cmd_composite(args) -> int:
    """Composite a video (or a stretch of it) into one long-exposure image."""
    import cv2

    from painter.fileio import atomic_write_bytes

    from ..composite import Compositor, open_video, video_frames

    if args.start < 0:
        raise InputError(f"--start must be >= 0 s, got {args.start:g}")
    if args.end is not None and args.end < args.start:
        raise InputError(f"--end {args.end} is before --start {args.start}")
    if args.out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise InputError(f"{args.out}: the composite is written as .png or .jpg")
    source = int(args.video) if args.video.isdigit() else args.video
    cap = open_video(source)
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    if args.comet_s is not None and not args.comet_s > 0:
        raise InputError(f"--comet-s must be > 0 seconds, got {args.comet_s:g}")
    comp = Compositor(args.mode, window_s=args.window, fps=fps, comet_s=args.comet_s, fill_gaps=args.fill_gaps)
    n, last_t = 0, None
    for t, frame in video_frames(cap, args.start, args.end, fps=fps, name=args.video):
        comp.add(frame)
        n, last_t = n + 1, t
    if n == 0:
        raise InputError(f"{args.video}: no frames between {args.start} s and {args.end} s")
    ok, buf = cv2.imencode(args.out.suffix.lower(), comp.result())
    if not ok:
        raise InputError(f"{args.out}: cannot encode the image")
    atomic_write_bytes(args.out, buf.tobytes())
    res = {"out": str(args.out), "mode": args.mode, "frames": n, "last_s": round(last_t, 3),
           "gaps_filled": comp.gaps_filled}
    emit_json(res) if args.json else info(f"composite of {n} frames ({args.mode}) -> {args.out}")
    return 0
