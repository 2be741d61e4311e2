"""The main job: glove gestures for a message -> recognised letters -> painted by the simulated drone ->
filmed -> composited per letter -> read -> alarm. Results go to one output folder."""
from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np

from painter.drones import flight_metrics
from painter.drones.sim import SimDrone
from painter.errors import InputError
from painter.gesture import REJECT, default_model
from painter.glovesim import random_user, simulate_gesture
from painter.glyphs import tokenize
from painter.plan import plan_text

from .alarms import JsonlSink, StdoutSink
from .camera import Camera
from .cnn import default_reader
from .composite import Compositor, video_frames
from .render import render_frames, write_video
from .station import Station


def run_demo(text: str = "SOS", out="out", seed: int = 0, wind: float = 0.2, log=print) -> dict:
    t_start = time.time()
    out = Path(out)
    symbols = [s for s in tokenize(text) if s != " "]
    if not symbols:
        raise InputError("--text has nothing to paint")
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    user = random_user(rng)
    gmodel = default_model()
    recs = [simulate_gesture(s, user, rng) for s in symbols]
    recognised = gmodel.predict(recs)
    gestures = [lab for lab, _ in recognised]
    for s, (lab, conf) in zip(symbols, recognised):
        log(f"glove: drew {s}, recognised {lab} ({conf:.2f})")
    painted = "".join(g if len(g) == 1 else f"<{g}>" for g in gestures if g != REJECT)
    if not painted:
        raise InputError("no gesture was recognised; nothing to paint")
    plan = plan_text(painted)
    plan.save(out / "plan.json")
    flight = SimDrone(wind_mps=wind, seed=seed).fly(plan)
    flight.save(out / "flight.json")
    metrics = flight_metrics(plan, flight)
    log(f"drone: painted {painted!r} in {metrics['duration_s']} s, RMS tracking error "
        f"{metrics['rms_error_m'] * 100:.1f} cm")
    cam = Camera()
    n = write_video(render_frames(flight, cam, scene="night", seed=seed), out / "flight.mp4", cam.fps)
    log(f"camera: {n} frames -> {out / 'flight.mp4'}")

    alarms_path = out / "alarms.jsonl"
    station = Station(default_reader(), station="demo", source=str(out / "flight.mp4"),
                      sinks=[JsonlSink(alarms_path), StdoutSink()], evidence_dir=out, log=log)
    whole = Compositor("lighten")
    last_t = 0.0
    for t, frame in video_frames(out / "flight.mp4"):
        station.feed(t, frame)
        whole.add(frame)
        last_t = t
    station.finish(last_t)
    cv2.imwrite(str(out / "composite.png"), whole.result())
    chars = [c for m in station.messages for c in m.chars]
    for i, c in enumerate(chars):
        cv2.imwrite(str(out / f"composite_{i}.png"), c.image)
    read = "".join(m.text for m in station.messages)
    alarm = station.alarms[0] if station.alarms else None
    result = {
        "text_in": text, "gestures": gestures, "painted": painted,
        "read": read, "read_symbols": [c.reading.symbol for c in chars],
        "alarm": alarm is not None, "alarm_rule": alarm.rule if alarm else None,
        "alarm_id": alarm.id if alarm else None, "flight": metrics,
        "seconds": round(time.time() - t_start, 2),
    }
    (out / "result.json").write_text(json.dumps(result, indent=1) + "\n")
    return result
