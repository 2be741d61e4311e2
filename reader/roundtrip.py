"""The round trip, measured: glove gesture -> gesture model -> planner -> SimDrone with wind -> renderer
through a random camera -> station (compositor, reader, rules), stage by stage, over many seeded trials.

Every trial draws all its randomness from (seed, trial index) alone, so results are identical whichever
worker ran it and in whatever order.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import cv2
import numpy as np

from painter.drones import FlightLog, flight_metrics
from painter.drones.sim import SimDrone
from painter.errors import InputError
from painter.executor import Executor, TaskFailure
from painter.gesture import REJECT
from painter.glove import label_from_name, load_recording
from painter.glovesim import random_user, simulate_gesture
from painter.glyphs import SYMBOLS
from painter.plan import plan_text

from .alarms import match_rule
from .conditions import Conditions
from .render import render_frames
from .report import gesture_png
from .station import Station

_CACHE: dict = {}
NEGATIVE_SECONDS = 12.0


def _models():
    """The shipped gesture model and reader, loaded once per worker process."""
    if not _CACHE:
        import torch

        from painter.gesture import default_model

        from .cnn import default_reader

        torch.set_num_threads(1)
        _CACHE["gesture"], _CACHE["reader"] = default_model(), default_reader()
    return _CACHE["gesture"], _CACHE["reader"]


def _text_of(symbol: str) -> str:
    return symbol if len(symbol) == 1 else f"<{symbol}>"


def _thumb(img: np.ndarray, bbox) -> bytes:
    """A small PNG of the painted part of a composite, for the report."""
    if bbox:
        x, y, w, h = bbox
        m = int(0.3 * max(w, h)) + 8
        img = img[max(0, y - m):y + h + m, max(0, x - m):x + w + m]
    s = 160 / max(img.shape[:2])
    img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".png", img)
    return buf.tobytes() if ok else b""


def _watch(log: FlightLog, cond: dict, seed: int, keep: bool) -> tuple[Station, list]:
    _, reader = _models()
    station = Station(reader, station="eval", source=f"trial-{seed}", threshold=cond["station_threshold"])
    cam = cond["camera"]
    t = log.t[0]
    for i, frame in enumerate(render_frames(log, cam, scene=cond["scene"], distractors=cond["distractors"],
                                            seed=seed, noise=cond["noise"], shake_px=cond["shake_px"],
                                            led_size_m=cond["led_size_m"])):
        t = i / cam.fps
        station.feed(t, frame)
    station.finish(t)
    chars = [c for m in station.messages for c in m.chars]
    thumbs = [_thumb(c.image, c.reading.bbox) for c in chars] if keep else []
    return station, thumbs


PICTURES = ("images", "gesture_image")  # the keys of a trial's result that hold PNG bytes, not figures


def run_trial(spec: dict) -> dict:
    """One positive trial: spec has index, seed, symbol or recording, conditions (JSON), keep_images."""
    seed, index, keep = spec["seed"], spec["index"], spec.get("keep_images", False)
    rng = np.random.default_rng([seed, index, 1])
    cond = Conditions.from_json(spec["conditions"]).draw(rng)
    gesture_model, _ = _models()
    if spec.get("recording"):
        rec = load_recording(spec["recording"])
        symbol = rec.label
    else:
        symbol = spec["symbol"]
        user_rng = np.random.default_rng([seed, index, 2])  # a user never drawn for training (other seeds)
        rec = simulate_gesture(symbol, random_user(user_rng), user_rng, keep_path=keep)
    label, conf = gesture_model.predict([rec])[0]
    out = {"index": index, "symbol": symbol, "gesture": label, "gesture_confidence": round(conf, 4),
           "scene": cond["scene"], "distance_m": round(float(cond["camera"].distance_to(
               np.array(cond["camera"].look_at))), 2), "roll_deg": round(cond["camera"].roll_deg, 1),
           "wind_mps": round(cond["wind_mps"], 3),
           "read": None, "rms_error_m": None, "alarm_rule": None, "time_to_alarm_s": None, "images": []}
    if label != symbol and keep:  # the gesture stage failed: what was drawn
        proba = gesture_model.predict_proba([rec])[0]
        top = [(gesture_model.classes[j], float(proba[j])) for j in np.argsort(-proba)[:3]]
        said = "rejected as not a gesture" if label == REJECT else f"recognised {label}"
        out["gesture_image"] = gesture_png(rec, f"trial {index}: drew {symbol}, {said} ({conf:.2f})", top)
    if label == REJECT:
        return out
    plan = plan_text(_text_of(label), height=cond["letter_height_m"])
    log = SimDrone(wind_mps=cond["wind_mps"], seed=int(rng.integers(2**31))).fly(plan)
    m = flight_metrics(plan, log)
    out["rms_error_m"] = m["rms_error_m"]
    station, thumbs = _watch(log, cond, int(rng.integers(2**31)), keep)
    symbols = [s for msg in station.messages for s in msg.symbols]
    out["read"] = symbols[0] if len(symbols) == 1 else ("".join(symbols) or "none")
    out["images"] = thumbs
    if station.alarms:
        a = station.alarms[0]
        last_on = float(log.t[np.nonzero(log.led_on)[0][-1]] - log.t[0])
        out["alarm_rule"] = a.rule
        out["time_to_alarm_s"] = round(a.time - last_on, 3)
    return out


def run_negative(spec: dict) -> dict:
    """A night with distractor lights and no painting: any alarm is a false alarm."""
    seed, index = spec["seed"], spec["index"]
    rng = np.random.default_rng([seed, index, 3])
    cond = Conditions.from_json(spec["conditions"]).draw(rng)
    cond["distractors"] = max(1, cond["distractors"])
    t = np.arange(0, NEGATIVE_SECONDS, 0.01)
    hover = np.tile([0.0, 0.0, 1.5], (len(t), 1))
    log = FlightLog(t=t, xyz=hover, rgb=np.zeros((len(t), 3)), backend="sim")
    station, _ = _watch(log, cond, int(rng.integers(2**31)), False)
    return {"index": index, "negative": True, "alarms": len(station.alarms),
            "messages": [m.text for m in station.messages], "scene": cond["scene"]}


def _symbols(letters: str) -> list[str]:
    if letters.upper() == "ALL":
        return list(SYMBOLS)
    out = [c.upper() for c in letters]
    bad = [c for c in out if c not in SYMBOLS]
    if bad or not out:
        raise InputError(f"--letters: {''.join(bad) or letters!r} not in the glyph library (or use ALL)")
    return out


def plan_trials(trials: int, letters: str, gestures: str, conditions: dict, negatives: int, seed: int,
                keep_images: bool) -> tuple[list[dict], list[dict]]:
    """The seeded task list: trial i paints symbol i mod n (balanced), or recording i of a folder."""
    if trials < 0 or negatives < 0:
        raise InputError("--trials and --negatives must be >= 0")
    specs = []
    if gestures != "synthetic":
        folder = Path(gestures)
        files = sorted(folder.glob("*.csv")) if folder.is_dir() else []
        if not files:
            raise InputError(f"--gestures {gestures}: not 'synthetic' nor a folder of recordings")
        unnamed = [f.name for f in files if label_from_name(f) is None]
        if unnamed:
            raise InputError(f"--gestures {gestures}: {unnamed[0]} is not named <letter>_<n>.csv (the label "
                             f"comes from the name){f', nor are {len(unnamed) - 1} more' if len(unnamed) > 1 else ''}")
        for i in range(trials):
            specs.append({"index": i, "seed": seed, "recording": str(files[i % len(files)])})
    else:
        symbols = _symbols(letters)
        for i in range(trials):
            specs.append({"index": i, "seed": seed, "symbol": symbols[i % len(symbols)]})
    for s in specs:
        s.update(conditions=conditions, keep_images=keep_images)
    negs = [{"index": i, "seed": seed, "conditions": conditions} for i in range(negatives)]
    return specs, negs


def _run(executor, fn, specs, desc: str) -> tuple[list, list]:
    """Results of the tasks that ran, in task order, and the failures (each with its index and seed)."""
    out = executor.map(fn, specs, desc=desc)
    return [r for r in out if not isinstance(r, TaskFailure)], [r for r in out if isinstance(r, TaskFailure)]


def evaluate(trials: int = 20, letters: str = "ALL", gestures: str = "synthetic", conditions=None,
             negatives: int = 0, workers: int = 1, seed: int = 0, keep_images: bool = False,
             executor: str | Executor = "local", progress: bool = True) -> dict:
    """Run the trials on `executor` (local, ray, ray://HOST:PORT, or an Executor); aggregate every stage.

    Trials that failed twice are left out of the figures and listed under `failures`.
    """
    t0 = time.time()
    cond = conditions.to_json() if isinstance(conditions, Conditions) else (conditions or Conditions().to_json())
    Conditions.from_json(cond)  # validate before starting workers
    specs, negs = plan_trials(trials, letters, gestures, cond, negatives, seed, keep_images)
    own = not isinstance(executor, Executor)
    if own:
        if workers < 1:
            raise InputError("--workers must be >= 1")
        if executor == "local":  # no more processes than cores or tasks
            workers = max(1, min(workers, os.cpu_count() or 1, len(specs) + len(negs)))
        executor = Executor(executor, workers=workers, progress=progress)
    try:
        results, failed = _run(executor, run_trial, specs, "round trips")
        neg_results, neg_failed = _run(executor, run_negative, negs, "negatives")
        workers = executor.workers
    finally:
        if own:
            executor.close()
    results += neg_results
    failures = [dict(f.to_json(), task="trial") for f in failed] + [dict(f.to_json(), task="negative")
                                                                    for f in neg_failed]
    pos = [r for r in results if not r.get("negative")]
    neg = [r for r in results if r.get("negative")]
    painted = [r for r in pos if r["read"] is not None]
    per_symbol = {}
    for r in pos:
        d = per_symbol.setdefault(r["symbol"], {"n": 0, "ok": 0})
        d["n"] += 1
        d["ok"] += r["read"] == r["symbol"]
    tta = [r["time_to_alarm_s"] for r in pos if r["time_to_alarm_s"] is not None]
    mean = lambda xs: round(float(np.mean(xs)), 4) if xs else None  # noqa: E731
    summary = {
        "trials": len(pos),
        "gesture_accuracy": mean([r["gesture"] == r["symbol"] for r in pos]),
        "paint_rms_m": mean([r["rms_error_m"] for r in painted]),
        "read_accuracy": mean([r["read"] == r["gesture"] for r in painted]),
        "roundtrip_accuracy": mean([r["read"] == r["symbol"] for r in pos]),
        "negative_trials": len(neg),
        "false_alarms": int(sum(r["alarms"] > 0 for r in neg)),
        "median_time_to_alarm_s": round(float(np.median(tta)), 3) if tta else None,
        "alarm_trials": len(tta),
        "expected_alarms": int(sum(match_rule(r["symbol"]) is not None for r in pos)),
        # a gestured symbol whose trial alarmed under another rule (or where none was due): a gesture
        # misrecognised as a sign, or a station that read half a letter as one
        "wrong_alarms": int(sum(r["alarm_rule"] is not None and r["alarm_rule"] != match_rule(r["symbol"])
                                for r in pos)),
        "per_symbol": {s: {"n": d["n"], "roundtrip_accuracy": round(d["ok"] / d["n"], 4)}
                       for s, d in sorted(per_symbol.items())},
        "seed": seed, "executor": executor.spec, "workers": workers, "conditions": cond,
        "tasks_run": len(specs) + len(negs), "tasks_failed": len(failures), "failures": failures,
        "seconds": round(time.time() - t0, 2),
    }
    return {"summary": summary, "results": results}
