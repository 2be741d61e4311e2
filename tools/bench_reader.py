"""Benchmark the reader and the camera station; print the figures (and optionally put them in the card).

    .venv/bin/python tools/bench_reader.py [--model models/reader.safetensors] [--quick] [--card]

1. accuracy per symbol on held-out render conditions (camera angles, sizes, lens distortion and noise
   beyond the training ranges; its two fonts are training fonts; `reader.trainset.HELD_OUT`)  target >= 0.995
   and, to see what each costs, one held-out axis at a time (and none: the training ranges)
2. `none` false positives: clutter-only composites read as a symbol                   target <= 0.5 %
3. milliseconds per crop (CNN, batch of 256, and single crops)                         target <= 2 ms
4. video validation: full rendered videos of every symbol (`render_frames` through several cameras, cut
   and composited per character by the station, with distractor lights), accuracy per camera; two of the
   cameras and their render options are drawn by `reader.render.random_conditions`
5. station speed on a 1280x720 30 fps video (decode + station) as a multiple of real time  target >= 3x
6. time from the last stroke to the SOS alarm, in video seconds                         target <= 1 s
7. the station's peek at a pen-up inside a character (`Station._peek`): every first strokes of every symbol
   as the drone paints them (the planner's font and stroke order) read as an ICAO sign at the peek
   confidence (a wrong alarm before the letter is finished), beside the whole signs read so (the peek that
   brings the alarm 0.5 s after the last stroke); fast renders in the training ranges, without the
   distractor lights that the station's tracking keeps out of a character
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from painter.drones.sim import SimDrone  # noqa: E402
from painter.fileio import atomic_write_text  # noqa: E402
from painter import glyphs as G  # noqa: E402
from painter.glyphs import ICAO_SIGNS, SYMBOLS  # noqa: E402
from painter.plan import plan_text  # noqa: E402
from reader import trainset as TS  # noqa: E402
from reader.camera import Camera  # noqa: E402
from reader.cnn import CLASSES, NONE, Reader, default_reader  # noqa: E402
from reader.composite import video_frames  # noqa: E402
from reader.render import random_conditions, render_frames, write_video  # noqa: E402
from reader.station import PEEK_CONFIDENCE, Station  # noqa: E402

# cameras for the video validation: none of them is the training distribution's centre
VIDEO_CAMERAS = {
    "front-6m": Camera(width=640, height=360, fps=15, shutter_s=1 / 15),
    "yaw35-8m": Camera(width=640, height=360, fps=15, shutter_s=1 / 15, position=(8 * np.sin(0.61), -8 * np.cos(0.61), 1.5)),
    "below-wide-distorted": Camera(width=640, height=360, fps=15, shutter_s=1 / 15, hfov_deg=85,
                                   distortion=(-0.25, 0.05, 0, 0), position=(0.5, -4.5, -0.3), look_at=(0, 0, 1.6)),
    "far-11m": Camera(width=960, height=540, fps=15, shutter_s=1 / 15, position=(-2, -11, 3.0), look_at=(0, 0, 1.5)),
}


def held_out_accuracy(reader: Reader, n: int, seed: int = 777, cond=TS.HELD_OUT) -> dict:
    """Accuracy on `n` fast renders of every symbol under `cond` (default: every held-out axis at once)."""
    X, y = TS.make_dataset(n, seed=seed, cond=cond, classes=tuple(SYMBOLS), aspect_gamma=reader.aspect_gamma)
    pred = reader.classify(X).argmax(1)
    truth = np.array([CLASSES.index(SYMBOLS[i]) for i in y])
    per = {s: float((pred[truth == CLASSES.index(s)] == CLASSES.index(s)).mean()) for s in SYMBOLS}
    return {"accuracy": float((pred == truth).mean()), "n": int(len(y)), "per_symbol": per,
            "worst": sorted(per.items(), key=lambda kv: kv[1])[:5]}


def none_false_positives(reader: Reader, n: int, seed: int = 778) -> dict:
    rng = np.random.default_rng(seed)
    fp = 0
    for _ in range(n):
        img = (TS.render_composite(None, rng, TS.HELD_OUT) * 255).astype(np.uint8)
        fp += reader.read(img).symbol != NONE
    return {"false_positive_rate": fp / n, "n": n}


def pen_up_peeks(reader: Reader, n: int, seed: int = 780, confidence: float = PEEK_CONFIDENCE) -> dict:
    """What the station's peek sees at a pen-up: `n` renders of the first k strokes of every symbol (k short of
    all, in the order the drone paints them), read as an ICAO sign at `confidence` or more (each a wrong alarm
    raised before the letter is finished); and `n` renders of each whole sign, read as itself at that
    confidence (a sign read less surely alarms only at the character's end, 1.6 s after its last stroke).
    Without distractor lights: the station reads a character from its painting light's tracks alone."""
    rng = np.random.default_rng(seed)
    cond = dict(TS.TRAIN, fonts=(G.DEFAULT_FONT,), distractors=False)
    prefixes = [(s, k) for s in SYMBOLS for k in range(1, len(G.glyph(s).strokes))]
    wrong = {}  # "K[:2] as Y" (K's first 2 strokes read as Y) -> how many renders
    for s, k in prefixes:
        for _ in range(n):
            img = (TS.render_composite(s, rng, cond, first=k, font=G.DEFAULT_FONT) * 255).astype(np.uint8)
            r = reader.read(img)
            if r.symbol in ICAO_SIGNS and r.confidence >= confidence:
                key = f"{s}[:{k}] as {r.symbol}"
                wrong[key] = wrong.get(key, 0) + 1
    sure = {}
    for s in ICAO_SIGNS:
        hits = 0
        for _ in range(n):
            r = reader.read((TS.render_composite(s, rng, cond) * 255).astype(np.uint8))
            hits += r.symbol == s and r.confidence >= confidence
        sure[s] = hits / n
    return {"half_letters_as_sign_rate": sum(wrong.values()) / (n * len(prefixes)),
            "half_letters_n": n * len(prefixes), "half_letters_as_sign": wrong,
            "signs_sure_rate": float(np.mean(list(sure.values()))), "signs_sure": sure,
            "signs_n": n * len(ICAO_SIGNS), "confidence": confidence}


def ms_per_crop(reader: Reader) -> dict:
    X = np.random.default_rng(0).random((256, 64, 64), dtype=np.float32)
    reader.classify(X[:8])
    t = time.perf_counter()
    for _ in range(3):
        reader.classify(X)
    batch = (time.perf_counter() - t) / (3 * len(X)) * 1000
    t = time.perf_counter()
    for i in range(50):
        reader.classify(X[i:i + 1])
    single = (time.perf_counter() - t) / 50 * 1000
    return {"batch256_ms_per_crop": batch, "single_ms_per_crop": single}


def _char_windows(log, gap: float = 1.6) -> list[tuple[float, float]]:
    """Video-time intervals of LED activity separated by >= gap of darkness: the painted characters."""
    t = log.t - log.t[0]
    on = t[log.led_on]
    cut = np.nonzero(np.diff(on) > gap)[0]
    starts = np.concatenate([[on[0]], on[cut + 1]])
    ends = np.concatenate([on[cut], [on[-1]]])
    return list(zip(starts, ends))


def video_validation(reader: Reader, symbols, cameras: dict, seed: int = 5) -> dict:
    """Paint `symbols` in place, film them with each camera, let the station cut and read them."""
    text = "".join(s if len(s) == 1 else f"<{s}>" for s in symbols)
    log = SimDrone(wind_mps=0.25, seed=seed).fly(plan_text(text))
    wins = _char_windows(log)
    assert len(wins) == len(symbols), (len(wins), len(symbols))
    out = {}
    for ci, (name, cam) in enumerate(cameras.items()):
        opts = dict(distractors=3, seed=seed + ci, noise=4.0)
        if isinstance(cam, tuple):  # (camera, render options) from reader.render.random_conditions
            cam, opts = cam
        st = Station(reader, station="bench", message_gap_s=1e9)
        t = 0.0
        for i, frame in enumerate(render_frames(log, cam, **opts)):
            t = i / cam.fps
            st.feed(t, frame)
        st.finish(t)
        chars = [c for m in st.messages for c in m.chars] + (st.message.chars if st.message else [])
        right, wrong = 0, []
        for s, (a, b) in zip(symbols, wins):
            best = max(chars, key=lambda c: min(b, c.t1) - max(a, c.t0), default=None)
            got = best.reading.symbol if best is not None and min(b, best.t1) - max(a, best.t0) > 0 else "missed"
            right += got == s
            if got != s:
                wrong.append(f"{s}->{got}")
        out[name] = {"accuracy": right / len(symbols), "n": len(symbols), "characters_cut": len(chars),
                     "errors": wrong}
    total = sum(v["accuracy"] * v["n"] for v in out.values()) / sum(v["n"] for v in out.values())
    return {"accuracy": total, "cameras": out}


def station_speed_and_latency(reader: Reader, folder: Path) -> dict:
    """SOS filmed at 1280x720 30 fps with distractors; decode + station wall time vs video time."""
    log = SimDrone(wind_mps=0.2, seed=9).fly(plan_text("SOS"))
    cam = Camera(width=1280, height=720, fps=30)
    path = folder / "sos_1280.mp4"
    n = write_video(render_frames(log, cam, distractors=3, seed=9), path, cam.fps)
    st = Station(reader, station="bench", source=str(path))
    t0 = time.perf_counter()
    t = 0.0
    for t, frame in video_frames(path):
        st.feed(t, frame)
    st.finish(t)
    wall = time.perf_counter() - t0
    last = float(log.t[np.nonzero(log.led_on)[0][-1]] - log.t[0])
    return {"frames": n, "video_s": n / cam.fps, "wall_s": wall, "x_real_time": n / cam.fps / wall,
            "messages": [m.text for m in st.messages], "alarms": [a.rule for a in st.alarms],
            "last_stroke_to_alarm_s": (st.alarms[0].time - last) if st.alarms else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path)
    ap.add_argument("--quick", action="store_true", help="fewer samples and cameras (a smoke run)")
    ap.add_argument("--card", action="store_true", help="write the scores into the model's JSON card")
    ap.add_argument("--skip-video", action="store_true")
    ap.add_argument("--cameras", help="comma-separated camera names for the video validation (default: all)")
    args = ap.parse_args(argv)
    reader = Reader.load(args.model) if args.model else default_reader()
    res = {}
    n = 4 if args.quick else 40
    t = time.time()
    res["held_out_render"] = held_out_accuracy(reader, n)
    print(f"held-out render conditions: accuracy {res['held_out_render']['accuracy']:.4f} "
          f"(n={res['held_out_render']['n']}, target >= 0.995); worst {res['held_out_render']['worst']}", flush=True)
    # one held-out axis at a time (the rest in the training ranges), and the training ranges themselves
    res["one_axis"] = {}
    for axis in ("training ranges",) + tuple(k for k in TS.HELD_OUT if k != "fonts"):
        cond = dict(TS.TRAIN, **({} if axis == "training ranges" else {axis: TS.HELD_OUT[axis]}))
        res["one_axis"][axis] = round(held_out_accuracy(reader, 2 if args.quick else 10, seed=779, cond=cond)
                                      ["accuracy"], 4)
    print(f"one held-out axis at a time (n={(2 if args.quick else 10) * len(SYMBOLS)} each): {res['one_axis']}",
          flush=True)
    res["none"] = none_false_positives(reader, 100 if args.quick else 3000)
    print(f"none false positives: {res['none']['false_positive_rate'] * 100:.2f} % (n={res['none']['n']}, "
          "target <= 0.5 %)", flush=True)
    res["peek"] = pen_up_peeks(reader, 4 if args.quick else 100)
    pk = res["peek"]
    print(f"pen-up peeks: half letters read as an ICAO sign at >= {pk['confidence']}: "
          f"{pk['half_letters_as_sign_rate'] * 100:.2f} % (n={pk['half_letters_n']}) {pk['half_letters_as_sign']}; "
          f"whole signs read so: {pk['signs_sure_rate']:.3f} (n={pk['signs_n']}) {pk['signs_sure']}", flush=True)
    res["speed"] = ms_per_crop(reader)
    print(f"CNN: {res['speed']['batch256_ms_per_crop']:.3f} ms per crop in a batch of 256, "
          f"{res['speed']['single_ms_per_crop']:.2f} ms for a single crop (target <= 2 ms)", flush=True)
    if not args.skip_video:
        cams = dict(list(VIDEO_CAMERAS.items())[:1]) if args.quick else dict(VIDEO_CAMERAS)
        if not args.quick:
            rng = np.random.default_rng(2026)
            for k in range(1):  # a camera and render options nothing was tuned on
                cams[f"random-conditions-{k}"] = random_conditions(rng, width=640, height=360)
        if args.cameras:
            cams = {k: v for k, v in cams.items() if k in args.cameras.split(",")}
        syms = ["S", "O", "X", "3"] if args.quick else list(SYMBOLS)
        res["video"] = video_validation(reader, syms, cams)
        for name, v in res["video"]["cameras"].items():
            print(f"video validation, camera {name}: accuracy {v['accuracy']:.3f} (n={v['n']}, "
                  f"{v['characters_cut']} characters cut); errors {v['errors']}", flush=True)
        with tempfile.TemporaryDirectory() as d:
            res["station"] = station_speed_and_latency(reader, Path(d))
        s = res["station"]
        print(f"station: {s['x_real_time']:.2f}x real time on 1280x720 30 fps ({s['frames']} frames in "
              f"{s['wall_s']:.1f} s, target >= 3x); read {s['messages']}, alarms {s['alarms']}; last stroke to "
              f"alarm {s['last_stroke_to_alarm_s']} s (target <= 1 s)", flush=True)
    print(f"bench took {time.time() - t:.0f} s")
    if args.card:
        path = (args.model or Path(ROOT / "models" / "reader.safetensors")).with_suffix(".json")
        card = json.loads(path.read_text())
        sc = card.setdefault("scores", {})
        before = sc.get("bench")
        sc["bench"] = {"command": "tools/bench_reader.py" + (" --quick" if args.quick else ""),
                       "date": time.strftime("%Y-%m-%d"),
                       "held_out_render_accuracy": round(res["held_out_render"]["accuracy"], 4),
                       "held_out_render_n": res["held_out_render"]["n"],
                       "held_out_render_worst": res["held_out_render"]["worst"],
                       "one_held_out_axis_at_a_time": res["one_axis"],
                       "none_false_positive_rate": round(res["none"]["false_positive_rate"], 4),
                       "none_n": res["none"]["n"],
                       "ms_per_crop_batch256": round(res["speed"]["batch256_ms_per_crop"], 3),
                       "pen_up_half_letters_as_sign_rate": round(res["peek"]["half_letters_as_sign_rate"], 4),
                       "pen_up_half_letters_n": res["peek"]["half_letters_n"],
                       "pen_up_signs_sure_rate": round(res["peek"]["signs_sure_rate"], 4)}
        if "video" in res:
            sc["bench"]["video_validation_accuracy"] = round(res["video"]["accuracy"], 4)
            sc["bench"]["video_validation"] = {k: {"accuracy": round(v["accuracy"], 4), "n": v["n"],
                                                   "errors": v["errors"]} for k, v in res["video"]["cameras"].items()}
            sc["bench"]["station_x_real_time_1280x720"] = round(res["station"]["x_real_time"], 2)
            sc["bench"]["last_stroke_to_alarm_s"] = res["station"]["last_stroke_to_alarm_s"]
        if before:  # the figures before stay in the card, newest first, with whatever notes they carried
            older = before.pop("history", [])
            sc["bench"]["history"] = [before] + older
        atomic_write_text(path, json.dumps(card, indent=1) + "\n")
        print(f"scores written to {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
