"""`dronelight paint`: the live chain of the paper. Glove gestures are recognised as they end, planned
and flown in turn on one drone; one line per gesture says what was recognised, how sure, and how the
flight went.

A reader thread takes gestures from the glove and recognises them; the flights come off a queue one at a
time, so the drone never holds two plans. A rejected gesture is reported and skipped. Ctrl-C lands the
drone and closes the link. SOURCE: `serial:/dev/ttyUSB0[?baud=115200]`, `udp:127.0.0.1:5005` or
`replay:DIR` (recordings, in name order).
"""
from __future__ import annotations

import queue
import threading
from pathlib import Path

from ..errors import InputError
from ..gesture import REJECT
from ..glove import implausible
from . import add_glove_args, emit_json, info
from .fly import add_backend_args, make_drone

SOURCES = ("serial:", "udp:", "replay:")


def register(sub) -> None:
    p = sub.add_parser("paint", help="live: glove gestures -> recognised letters -> flights, one after another")
    p.add_argument("--glove", required=True, metavar="SOURCE",
                   help="serial:/dev/ttyUSB0[?baud=115200], udp:127.0.0.1:5005 or replay:DIR")
    add_glove_args(p)
    add_backend_args(p)
    p.add_argument("--model", type=Path, default=None, help="gesture model (default: the shipped one)")
    p.add_argument("--log-dir", type=Path, default=None, help="write each flight log here as NN_<letter>.json")
    p.add_argument("--height", type=float, default=0.5, help="letter height in metres")
    p.add_argument("--base", type=float, default=0.5, help="height of the letter's baseline in metres")
    p.add_argument("--max-gestures", type=int, default=None, help="stop after this many gestures")
    p.add_argument("--realtime", action="store_true", help="replay recordings at the glove's own pace")
    p.add_argument("--json", action="store_true", help="on exit, a summary as one JSON line")
    p.set_defaults(func=cmd_paint)


class _Replay:
    """`replay:DIR` without the live glove module: the folder's recordings, in name order."""

    def __init__(self, folder: str):
        from ..glove import load_folder

        self.recs = load_folder(folder)
        self.stats = {"source": f"replay:{folder}", "gestures": len(self.recs)}

    def gestures(self):
        yield from self.recs

    def close(self) -> None:
        pass


def open_source(spec: str, realtime: bool = False, units: str = "raw", flex_threshold: float | None = None):
    """The glove source the spec names (`painter.glovesource` where present)."""
    if not spec.startswith(SOURCES) or len(spec.split(":", 1)[1]) == 0:
        raise InputError(f"--glove {spec!r}: expected serial:PORT[?baud=N], udp:HOST:PORT or replay:DIR")
    try:
        from ..glovesource import open_glove
    except ImportError:
        if spec.startswith("replay:"):
            return _Replay(spec.split(":", 1)[1])
        raise InputError(f"--glove {spec!r}: live glove sources need painter.glovesource, not installed") from None
    return open_glove(spec, realtime=realtime, units=units, flex_threshold=flex_threshold, warn=info)


def _recognise(source, model, out: queue.Queue, stop: threading.Event, limit) -> None:
    """Reader thread: each gesture as it ends -> (index, label or '-', confidence, why it cannot be a gesture
    or None, error) on the queue."""
    n = 0
    try:
        for rec in source.gestures():
            if stop.is_set():
                break
            label, conf = model.predict([rec])[0]
            n += 1
            out.put((n, str(label), float(conf), implausible(rec) if label == REJECT else None, None))
            if limit is not None and n >= limit:
                break
    except Exception as e:  # a broken source ends the session with its own message
        out.put((n, None, 0.0, None, e))
    out.put(None)


def cmd_paint(args) -> int:
    from ..drones import flight_metrics
    from ..gesture import GestureModel, default_model
    from ..plan import plan_text
    from .fly import fly_with

    if args.max_gestures is not None and args.max_gestures < 1:
        raise InputError("--max-gestures must be >= 1")
    for name, v in (("height", args.height), ("base", args.base)):
        if not v > 0:
            raise InputError(f"--{name} must be > 0, got {v}")
    try:  # the widest letter at this size must fit the flight volume, or no gesture could ever be flown
        plan_text("W", height=args.height, base=args.base)
    except InputError as e:
        raise InputError(f"--height {args.height:g} --base {args.base:g}: no letter fits: {e}") from None
    drone = make_drone(args)  # option errors before anything opens
    model = GestureModel.load(args.model) if args.model else default_model()
    source = open_source(args.glove, args.realtime, args.units, args.flex_threshold)
    summary = {"gestures": 0, "recognised": [], "rejected": 0, "flights": 0, "flown": []}
    todo: queue.Queue = queue.Queue()
    stop = threading.Event()
    reader = threading.Thread(target=_recognise, args=(source, model, todo, stop, args.max_gestures), daemon=True)
    real = hasattr(drone, "connect")
    interrupted = False
    try:
        if real:
            drone.connect()
            info(f"connected to the {drone.name}")
        if args.log_dir is not None:  # once the drone is there: a drone that cannot connect leaves nothing
            args.log_dir.mkdir(parents=True, exist_ok=True)
        reader.start()
        while True:
            item = todo.get()
            if item is None:
                break
            n, label, conf, why, err = item
            if err is not None:
                raise err
            summary["gestures"] += 1
            summary["recognised"].append(label)
            if label == REJECT:
                summary["rejected"] += 1
                info(f"gesture {n}: not a gesture ({why or f'confidence {conf:.2f}'}), skipped")
                continue
            try:
                plan = plan_text(label, height=args.height, base=args.base)
            except InputError as e:
                info(f"gesture {n}: {label} ({conf:.2f}) cannot be planned: {e}")
                continue
            if real:
                log = drone.fly(plan)
                lost = drone.link_lost
            else:
                log, lost = fly_with(drone, plan)
            m = flight_metrics(plan, log)
            summary["flights"] += 1
            aborted = log.aborted  # why the flight was cut short (link lost, low battery), or ""
            summary["flown"].append({"letter": label, "confidence": round(conf, 4), "link_lost": lost,
                                     "aborted": aborted, **m})
            if args.log_dir is not None:
                log.save(args.log_dir / f"{n:02d}_{label}.json")
            info(f"gesture {n}: {label} ({conf:.2f}) -> flew on {log.backend}: {m['duration_s']} s, "
                 f"RMS {m['rms_error_m'] * 100:.1f} cm, LED switched {m['led_switches']} times"
                 + (f" -- ABORTED ({aborted}), landed" if aborted else ""))
            if aborted:  # link lost or battery low: the drone is down, later gestures are not flown
                summary["aborted"] = aborted
                break
    except KeyboardInterrupt:
        interrupted = True
        info("interrupted: landing and closing the link")
    finally:
        stop.set()
        try:
            if real:
                drone.__exit__(None, None, None)  # lands if still flying, always closes
        finally:
            source.close()
    stats = getattr(source, "stats", None)
    if stats is not None:
        import json
        try:
            summary["glove"] = json.loads(json.dumps(stats, default=str))
        except (TypeError, ValueError):
            summary["glove"] = str(stats)
    if args.json:
        emit_json(summary)
    else:
        info(f"{summary['gestures']} gestures, {summary['flights']} flown, {summary['rejected']} rejected")
    return 130 if interrupted else 1 if summary.get("aborted") else 0
