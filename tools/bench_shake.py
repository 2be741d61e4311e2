#!/usr/bin/env python3
"""Benchmark: does the station read a whole message filmed by a shaking camera?

A single letter reads under camera shake whatever happens in its gaps; a message of several characters
needs every gap between them to stay dark. This paints SOS with the simulated drone (1 m letters, as
`dronelight plan --text SOS` and `fly` make it), films it at 960x540, 25 fps, with two distractor lights,
for every scene and every rms sway in `--shakes` (`render --shake`), writes each video as MPEG-4 and
reads it back through the station, as `dronelight watch` does. It counts the videos whose alarm is SOS,
and, on the same skies with the drone's LED off (nothing painted), the videos that raised any alarm.

    .venv/bin/python tools/bench_shake.py [--seeds 4] [--negatives 2] [--shakes 0,0.5,1,2] [--json]

Figures: `sos_read` per scene and sway (fraction of `--seeds` videos), `false_alarms` (videos of
`--negatives` per scene and sway > 0), `station_x_realtime` (video seconds per second of the station).
No target is set by an issue: a steady camera must read every SOS, and no sky may raise an alarm.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from painter.drones import FlightLog  # noqa: E402
from painter.drones.sim import SimDrone  # noqa: E402
from painter.plan import plan_text  # noqa: E402
from reader.camera import Camera  # noqa: E402
from reader.cnn import default_reader  # noqa: E402
from reader.composite import video_frames  # noqa: E402
from reader.render import SCENES, render_frames, write_video  # noqa: E402
from reader.station import Station  # noqa: E402


def watch(reader, log: FlightLog, scene: str, shake: float, seed: int, folder: Path) -> tuple[list[str], float]:
    """The rules of the alarms the station raised on this flight's video, and the station's seconds."""
    cam = Camera(width=960, height=540, fps=25.0)
    video = folder / "v.mp4"
    write_video(render_frames(log, cam, scene=scene, distractors=2, seed=seed, shake_px=shake), video, cam.fps)
    st = Station(reader, station="bench", source=str(video))
    t, t_run = 0.0, time.perf_counter()
    for t, frame in video_frames(video):
        st.feed(t, frame)
    st.finish(t)
    return [a.rule for a in st.alarms], time.perf_counter() - t_run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=4, help="painted videos per scene and sway")
    ap.add_argument("--negatives", type=int, default=2, help="videos with nothing painted per scene and sway > 0")
    ap.add_argument("--shakes", default="0,0.5,1,2", help="rms sway in pixels, comma-separated")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    shakes = [float(v) for v in args.shakes.split(",")]
    reader = default_reader()
    log = SimDrone(seed=0).fly(plan_text("SOS"))
    dark = FlightLog(log.t, log.xyz, np.zeros_like(log.rgb), log.backend)
    sos, false, video_s, station_s = {}, {}, 0.0, 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for scene in SCENES:
            for shake in shakes:
                key = f"{scene} {shake:g} px"
                hits = 0
                for seed in range(args.seeds):
                    rules, s = watch(reader, log, scene, shake, seed, Path(tmp))
                    hits += rules == ["SOS"]
                    video_s, station_s = video_s + float(log.t[-1] - log.t[0]), station_s + s
                sos[key] = hits / args.seeds
                if shake > 0 and args.negatives:
                    false[key] = sum(bool(watch(reader, dark, scene, shake, 1000 + seed, Path(tmp))[0])
                                     for seed in range(args.negatives))
                if not args.json:
                    print(f"{key}: SOS read {hits}/{args.seeds}" + (f", false alarms {false[key]}/{args.negatives}"
                                                                     if key in false else ""), flush=True)
    out = {"sos_read": sos, "false_alarms": false, "negatives_per_case": args.negatives, "seeds": args.seeds,
           "station_x_realtime": round(video_s / station_s, 2) if station_s else None}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"station: {out['station_x_realtime']}x real time on the painted videos")
    return 0


if __name__ == "__main__":
    sys.exit(main())
