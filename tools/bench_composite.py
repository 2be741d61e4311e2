"""Benchmark: is long-exposure compositing faster than decoding the video, and how fast is rendering?

It writes its own 1920x1080 MPEG-4 video of a simulated flight (a rendered night scene), then measures on
that one file: decode alone (`decode_fps`, through `video_frames` as the station decodes; a bare
cv2.VideoCapture loop is `decode_plain_loop_fps`), decode plus lighten compositing (`decode_lighten_fps`),
compositing alone on frames already in memory for `lighten`, `lighten-bg` and a naive compositor (float32
numpy, a new array each frame), and rendering at 1280x720 in memory (`render_fps`). Targets:
ratio_vs_decode = decode_lighten_fps / decode_fps >= 0.9, ratio_vs_naive = lighten_fps / naive_fps >= 20,
render_fps >= 200. Each figure is the best of `--repeats` runs (the machine may be shared).

    python tools/bench_composite.py [--json] [--seconds 4] [--repeats 3] [--codec mp4v|h264]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from painter.drones import FlightLog  # noqa: E402
from painter.plan import plan_text  # noqa: E402
from reader.camera import Camera  # noqa: E402
from reader.composite import Compositor, video_frames  # noqa: E402
from reader.render import render_frames, write_video  # noqa: E402


def _flight() -> FlightLog:
    plan = plan_text("SOS")
    return FlightLog(plan.t, plan.xyz, plan.rgb, "plan")


def _best(fn, repeats: int) -> float:
    """Best frames-per-second of `repeats` runs of fn() -> frame count."""
    best = 0.0
    for _ in range(repeats):
        t = time.perf_counter()
        n = fn()
        best = max(best, n / (time.perf_counter() - t))
    return best


def decode(path: Path) -> int:
    """Decode every frame of `path` with a plain cv2.VideoCapture loop; returns the frame count."""
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def decode_source(path: Path, comp: Compositor | None = None) -> int:
    """Decode every frame the way the station does (video_frames, which decodes ahead in a thread),
    lighten-compositing each one if `comp` is given."""
    n = 0
    for _, frame in video_frames(path):
        if comp is not None:
            comp.add(frame)
        n += 1
    if comp is not None:
        comp.result()
    return n


def naive_lighten(frames) -> np.ndarray:
    """The naive compositor: float32 numpy, a new array every frame."""
    acc = np.zeros(frames[0].shape, np.float32)
    for f in frames:
        acc = np.maximum(acc, f.astype(np.float32))
    return acc.astype(np.uint8)


def run(seconds: float = 4.0, repeats: int = 3, in_memory: int = 40, codec: str = "mp4v") -> dict:
    """All figures of the benchmark, as a dict."""
    log = _flight()
    cam_hd = Camera(width=1920, height=1080)
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "bench_1080p.mp4"
        n_video = write_video(render_frames(log, cam_hd, scene="city", distractors=3, start_s=2.0,
                                            end_s=2.0 + seconds), video, cam_hd.fps, codec=codec)
        decode(video)  # warm the file cache
        plain_fps = decode_fps = decode_lighten_fps = 0.0
        for _ in range(repeats):  # interleaved, so all see the same machine load
            plain_fps = max(plain_fps, _best(lambda: decode(video), 1))
            decode_fps = max(decode_fps, _best(lambda: decode_source(video), 1))
            decode_lighten_fps = max(decode_lighten_fps,
                                     _best(lambda: decode_source(video, Compositor("lighten")), 1))
        cap = cv2.VideoCapture(str(video))
        frames = [cap.read()[1] for _ in range(min(in_memory, n_video))]
        cap.release()

    def composite_all(mode: str) -> int:
        c = Compositor(mode)
        for f in frames:
            c.add(f)
        c.result()
        return len(frames)

    lighten_fps = _best(lambda: composite_all("lighten"), repeats)
    lighten_bg_fps = _best(lambda: composite_all("lighten-bg"), repeats)
    naive_fps = _best(lambda: (naive_lighten(frames), len(frames))[1], repeats)
    frames.clear()  # free the in-memory frames before rendering

    cam = replace(Camera(), width=1280, height=720)

    def render(n_frames: int = 300, **kw) -> int:
        return sum(1 for _ in render_frames(log, cam, start_s=3.0, end_s=3.0 + (n_frames - 1) / cam.fps, **kw))

    render_fps = _best(render, repeats)
    render_city_fps = _best(lambda: render(scene="city", distractors=3), repeats)
    res = {
        "video": f"{cam_hd.width}x{cam_hd.height} {codec}, {n_video} frames",
        "decode_plain_loop_fps": round(plain_fps, 1),
        "decode_fps": round(decode_fps, 1), "decode_lighten_fps": round(decode_lighten_fps, 1),
        "lighten_fps": round(lighten_fps, 1), "lighten_bg_fps": round(lighten_bg_fps, 1),
        "naive_fps": round(naive_fps, 1), "render_fps": round(render_fps, 1),
        "render_city_3_distractors_fps": round(render_city_fps, 1),
        "ratio_vs_decode": round(decode_lighten_fps / decode_fps, 3),
        "ratio_vs_naive": round(lighten_fps / naive_fps, 1),
    }
    res["targets_met"] = bool(res["ratio_vs_decode"] >= 0.9 and res["ratio_vs_naive"] >= 20
                              and res["render_fps"] >= 200)
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seconds", type=float, default=4.0, help="length of the benchmark video")
    ap.add_argument("--repeats", type=int, default=3, help="runs per figure (the best counts)")
    ap.add_argument("--codec", default="mp4v", choices=["mp4v", "h264"], help="codec of the benchmark video")
    args = ap.parse_args(argv)
    res = run(args.seconds, args.repeats, codec=args.codec)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:32s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
