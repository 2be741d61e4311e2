"""Distress alarms: the rules that turn a read message into an alarm, and the sinks that carry it.

Rules: `SOS` and `HELP` anywhere in the message; an ICAO ground-to-air sign (V, X, N, Y, arrow) alone,
optionally followed by digits (`X 3`: three people need medical assistance). Sinks: a JSONL file
(written and fsynced first), stdout, and MQTT (QoS 1, kept while the broker is down).
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import threading
from dataclasses import asdict, dataclass
from pathlib import Path

from painter.errors import InputError
from painter.glyphs import ICAO_SIGNS, MEANINGS

ALARM_KEYS = ("id", "time", "station", "message", "rule", "confidence", "evidence")


@dataclass(frozen=True)
class Alarm:
    id: str
    time: float  # seconds into the source video
    station: str
    message: str
    rule: str
    confidence: float
    evidence: str | None = None

    @property
    def meaning(self) -> str | None:
        return MEANINGS.get(self.rule)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d, source: str = "alarm") -> "Alarm":
        if not isinstance(d, dict):
            raise InputError(f"{source}: an alarm is a JSON object")
        missing = [k for k in ALARM_KEYS if k not in d]
        if missing:
            raise InputError(f"{source}: alarm lacks key(s) {', '.join(missing)}")
        try:
            return cls(id=str(d["id"]), time=float(d["time"]), station=str(d["station"]),
                       message=str(d["message"]), rule=str(d["rule"]), confidence=float(d["confidence"]),
                       evidence=None if d["evidence"] is None else str(d["evidence"]))
        except (TypeError, ValueError):
            raise InputError(f"{source}: alarm has a bad 'time' or 'confidence'") from None


def alarm_id(station: str, source: str, start_s: float, message: str) -> str:
    """Stable id: the same message seen from the same source at the same video time gets the same id."""
    key = f"{station}|{source}|{round(start_s, 1)}|{message}"
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def match_rule(message: str) -> str | None:
    """The alarm rule a message matches (`SOS`, `HELP`, `V`, `X`, `N`, `Y`, `arrow`), or None."""
    words = message.split()
    flat = "".join(w for w in words)
    # inside a word, digits that look like letters are those letters (a 0 painted in SOS is an O)
    as_word = flat.translate(str.maketrans("0512", "OSIZ"))
    if "SOS" in as_word:
        return "SOS"
    if "HELP" in as_word:
        return "HELP"
    if words:
        sign = words[0]
        rest = words[1:]
        if sign in ICAO_SIGNS and all(re.fullmatch(r"\d+", w) for w in rest):
            return sign
        m = re.fullmatch(r"([VXNY])(\d*)", flat)
        if m:
            return m.group(1)
        m = re.fullmatch(r"(arrow)(\d*)", flat)
        if m:
            return "arrow"
    return None


def read_alarms(path) -> list[Alarm]:
    """All alarms of a JSONL file; a torn last line (a crash mid-write) is ignored, any other bad line is an error."""
    path = Path(path)
    if not path.exists():
        return []
    lines = path.read_text(encoding="utf-8", errors="replace").split("\n")
    out = []
    for i, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines):  # no newline after it: a torn write
                continue
            raise InputError(f"{path}: line {i} is not JSON") from None
        out.append(Alarm.from_json(d, f"{path}: line {i}"))
    return out


class JsonlSink:
    """Append alarms to a JSONL file, one per line, fsynced before anyone else hears of them."""

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.known = {a.id for a in read_alarms(self.path)}

    def emit(self, alarm: Alarm) -> bool:
        """Write `alarm` unless its id is already in the file; returns whether it was written."""
        if alarm.id in self.known:
            return False
        line = json.dumps(alarm.to_json()) + "\n"
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.known.add(alarm.id)
        return True


class StdoutSink:
    def __init__(self, stream=None):
        self.stream = stream or sys.stderr

    def emit(self, alarm: Alarm) -> bool:
        meaning = f" ({alarm.meaning})" if alarm.meaning else ""
        print(f"ALARM {alarm.rule}{meaning}: {alarm.message!r} at {alarm.time:.1f}s, station {alarm.station}, "
              f"confidence {alarm.confidence:.2f}", file=self.stream, flush=True)
        return True


class MqttSink:
    """Publish alarms with QoS 1; while the broker is unreachable they wait in paho's queue and go when it returns."""

    def __init__(self, host: str = "127.0.0.1", port: int = 1883, topic: str = "dronelight/alarms",
                 client_id: str = "dronelight-station"):
        import paho.mqtt.client as mqtt

        self.topic = topic
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id, clean_session=False)
        self.client.max_queued_messages_set(0)
        self.client.reconnect_delay_set(min_delay=1, max_delay=8)
        self._connected = threading.Event()
        self.client.on_connect = lambda c, u, f, rc, p=None: self._connected.set()
        self.client.on_disconnect = lambda c, u, f, rc, p=None: self._connected.clear()
        self.client.connect_async(host, port, keepalive=10)
        self.client.loop_start()
        self.pending = []

    def emit(self, alarm: Alarm) -> bool:
        info = self.client.publish(self.topic, json.dumps(alarm.to_json()), qos=1)
        self.pending.append(info)
        return True

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every alarm published so far was acknowledged by the broker."""
        import time

        end = time.time() + timeout
        while time.time() < end:
            if all(i.is_published() for i in self.pending):
                return True
            time.sleep(0.05)
        return False

    def close(self, timeout: float = 5.0) -> None:
        self.flush(timeout)
        self.client.loop_stop()
        self.client.disconnect()


def parse_hostport(text: str, default_port: int = 1883) -> tuple[str, int]:
    host, _, port = text.rpartition(":") if ":" in text else (text, "", str(default_port))
    try:
        return host or "127.0.0.1", int(port)
    except ValueError:
        raise InputError(f"--mqtt must be HOST:PORT, got {text!r}") from None
