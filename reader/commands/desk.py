"""`dronelight desk`: the rescue desk, a live web page of every station's alarms."""
from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

from painter.commands import emit_json, info
from painter.errors import InputError

TOKEN_ENV = "DRONELIGHT_DESK_TOKEN"


def register(sub) -> None:
    p = sub.add_parser("desk", help="rescue desk: store the stations' alarms and show them live on a web page")
    p.add_argument("--mqtt", default="127.0.0.1:1883", help="broker HOST:PORT (default 127.0.0.1:1883)")
    p.add_argument("--topic", default="dronelight/alarms", help="alarm topic the stations publish on")
    p.add_argument("--http", default="127.0.0.1:8080", help="where to serve the page, HOST:PORT (port 0: any free)")
    p.add_argument("--db", default=Path("desk.sqlite"), type=Path, help="SQLite file keeping every alarm")
    p.add_argument("--token", help=f"token that acknowledging needs (default: ${TOKEN_ENV}; none: read-only desk)")
    p.add_argument("--json", action="store_true", help="print one JSON line with the page's URL once it is up")
    p.set_defaults(func=cmd_desk)


def _hostport(text: str, option: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise InputError(f"{option} must be HOST:PORT, got {text!r}")
    return host.strip("[]") or "127.0.0.1", int(port)


def cmd_desk(args) -> int:
    from ..desk import Desk
    from ..desk.server import is_loopback

    mqtt = _hostport(args.mqtt, "--mqtt")
    http = _hostport(args.http, "--http")
    token = args.token if args.token is not None else os.environ.get(TOKEN_ENV)
    if args.db.exists() and not args.db.is_file():
        raise InputError(f"--db {args.db}: not a file")
    if not is_loopback(http[0]):
        info(f"warning: serving on {http[0]}, not loopback: anyone who reaches it can read the alarms")
    desk = Desk(args.db, mqtt, args.topic, http, token=token or None, log=info).start()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    if not desk.wait_connected(5):
        info(f"warning: no MQTT broker answered at {mqtt[0]}:{mqtt[1]} yet; still trying")
    ready = {"url": desk.url, "db": str(args.db), "mqtt": f"{mqtt[0]}:{mqtt[1]}", "topic": args.topic,
             "acknowledge": bool(token), "alarms": desk.store.count()}
    if args.json:
        emit_json(ready)
    info(f"rescue desk on {desk.url} ({ready['alarms']} alarm(s) in {args.db})"
         + ("" if token else f"; no --token or ${TOKEN_ENV}: acknowledging is off"))
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        info("interrupted; closing the desk")
    finally:
        desk.close()
    return 0
