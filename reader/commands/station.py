"""`dronelight read`, `watch`, `train-reader`: the reader CNN and the camera station."""
from __future__ import annotations

import contextlib
import json
import os
import shlex
import sys
import time
from pathlib import Path

from painter import executor
from painter.commands import emit_json, info
from painter.errors import InputError


def register(sub) -> None:
    p = sub.add_parser("read", help="read the painted symbol in composite images")
    p.add_argument("images", nargs="+", type=Path)
    p.add_argument("--model", type=Path, help="reader weights (default: the shipped model)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_read)

    p = sub.add_parser("watch", help="camera station: watch a video source and raise distress alarms")
    p.add_argument("--source", required=True, help="video file, device index or URL")
    p.add_argument("--alarms", required=True, type=Path, help="alarm log (JSONL)")
    p.add_argument("--evidence", type=Path, help="folder for evidence images")
    p.add_argument("--mqtt", help="broker HOST:PORT, e.g. 127.0.0.1:1883")
    p.add_argument("--topic", default="dronelight/alarms")
    p.add_argument("--station", default="station-1")
    p.add_argument("--model", type=Path)
    p.add_argument("--min-confidence", type=float, default=0.5,
                   help="raise an alarm only if every character was read at least this sure (0..1)")
    p.add_argument("--threshold", default="auto",
                   help="how far (8-bit) a light must stand above the sky to be followed: auto (default: 8 "
                        "noise spreads of the sky, within 12..50) or a fixed 1..254")
    p.add_argument("--reconnect-s", type=float, default=300.0,
                   help="a camera or URL that drops is reopened with backoff (0.5 s doubling to 8 s) for up to "
                        "this many seconds, then the station gives up and exits 1 (default 300; 0: never)")
    p.add_argument("--realtime", type=float, nargs="?", const=1.0, default=None, metavar="SPEED",
                   help="feed a video file at its own pace (SPEED times real time, default 1), like a live camera")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_watch)

    p = sub.add_parser("train-reader", help="train the reader CNN on the fast trail renderer")
    p.add_argument("--out", required=True, type=Path)
    # the defaults are the shipped model's recipe (models/reader.json, `command`)
    p.add_argument("--samples", type=int, default=2000, help="training samples per class")
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads while the trails are rendered beside training (1 is faster then); "
                        "once rendering is done, training uses every core")
    executor.add_arguments(p)  # where the training composites are rendered; training consumes their stream
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_train_reader)


def _reader(path):
    from ..cnn import Reader, default_reader

    return Reader.load(path) if path else default_reader()



@contextlib.contextmanager
def _c_stderr_silenced():
    """Send what C libraries write to file descriptor 2 to /dev/null for the duration."""
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def cmd_read(args) -> int:
    import cv2

    reader = _reader(args.model)
    out = []
    for p in args.images:
        with _c_stderr_silenced():  # libpng prints its own "Read Error" for a torn file; ours says it once
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(f"{p}: not a readable image")
        out.append(dict(reader.read(img).to_json(), image=str(p)))
    if args.json:
        emit_json(out)
    else:
        for r in out:
            print(f"{r['image']}: {r['symbol']} ({r['confidence']:.2f})")
    return 0



def cmd_watch(args) -> int:
    from ..alarms import JsonlSink, MqttSink, StdoutSink, parse_hostport
    from ..composite import video_frames
    from ..station import Station, parse_threshold

    t0 = time.time()
    if not 0 <= args.min_confidence <= 1:
        raise InputError(f"--min-confidence must be in 0..1, got {args.min_confidence}")
    threshold = parse_threshold(args.threshold)
    if not args.reconnect_s >= 0:
        raise InputError(f"--reconnect-s must be >= 0, got {args.reconnect_s}")
    if args.realtime is not None and not args.realtime > 0:
        raise InputError(f"--realtime SPEED must be > 0, got {args.realtime}")
    sinks = [JsonlSink(args.alarms), StdoutSink()]
    mqtt = None
    if args.mqtt:
        host, port = parse_hostport(args.mqtt)
        mqtt = MqttSink(host, port, args.topic, client_id=f"dronelight-{args.station}", outbox=args.alarms)
        sinks.append(mqtt)
        from ..heartbeat import Heartbeat

        heartbeat = Heartbeat(host, port, args.station).start()  # the rescue desk sees this station watching
    station = Station(_reader(args.model), station=args.station, source=str(args.source), sinks=sinks,
                      evidence_dir=args.evidence, min_confidence=args.min_confidence, threshold=threshold,
                      log=info)
    last, source = 0.0, {}
    pace = None  # wall clock at video time 0, with --realtime
    try:
        for t, frame in video_frames(args.source, reconnect_s=args.reconnect_s, log=info, stats=source):
            if args.realtime is not None:
                pace = time.monotonic() - t / args.realtime if pace is None else pace
                time.sleep(max(0.0, pace + t / args.realtime - time.monotonic()))
            station.feed(t, frame)
            last = t
    except KeyboardInterrupt:
        info("interrupted; closing")
    station.finish(last)
    if mqtt:
        if not mqtt.flush(10):
            info(f"warning: {len(mqtt.pending)} alarm(s) not yet acknowledged by the MQTT broker; "
                 "they stay in the alarm log and are sent on the next watch")
        mqtt.close(0)
        heartbeat.stop()
    summary = dict(station.summary(), seconds=round(time.time() - t0, 2), source_drops=source["drops"],
                   reconnects=source["reconnects"], gave_up=source["gave_up"])
    emit_json(summary) if args.json else info(f"{summary['frames']} frames, {summary['alarms']} alarm(s)")
    return 1 if source["gave_up"] else 0  # the camera is gone for good: let a supervisor restart the station



def cmd_train_reader(args) -> int:
    from ..train import train_reader

    if args.samples < 1 or args.epochs < 1 or args.threads < 1:
        raise InputError("--samples, --epochs and --threads must be >= 1")
    with executor.from_args(args) as ex:
        card = train_reader(args.out, args.samples, args.epochs, args.seed, progress=True,
                            command="dronelight " + shlex.join(sys.argv[1:]), threads=args.threads, executor=ex)
    emit_json(card) if args.json else info(json.dumps(card["scores"]))
    return 0

