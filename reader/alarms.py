"""Distress alarms: the rules that turn a read message into an alarm, and the sinks that carry it.

Rules: `SOS` and `HELP` anywhere in the message; an ICAO ground-to-air sign (V, X, N, Y, arrow) alone,
optionally followed by digits (`X 3`: three people need medical assistance). Sinks: a JSONL file
(written and fsynced first), stdout, and MQTT (QoS 1, kept while the broker is down).

An alarm is raised as soon as the message read so far matches a rule; when the whole message turns out
to say more (`X` then `X 3`), an update follows: a new alarm whose `updates` names the first one's id
(as a CAP "Update" references the alert it updates). Nothing is ever withdrawn automatically.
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
    updates: str | None = None  # id of the alarm this one updates (same message, read further)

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
                       evidence=None if d["evidence"] is None else str(d["evidence"]),
                       updates=None if d.get("updates") is None else str(d["updates"]))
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


def _append_synced(path: Path, data: bytes) -> None:
    """Append `data` to `path` and fsync it before returning."""
    with open(path, "ab") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


class JsonlSink:
    """Append alarms to a JSONL file, one per line, fsynced before anyone else hears of them."""

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.known = {a.id for a in read_alarms(self.path)}
        self._set_aside_torn_line()

    def _set_aside_torn_line(self) -> None:
        """A crash mid-write leaves a last line without its newline; the next alarm would be appended onto
        it and both lost in one bad line. Move the fragment to `<log>.torn` (kept, never deleted) and cut the
        log after its last whole line."""
        if not self.path.exists() or self.path.stat().st_size == 0:
            return
        data = self.path.read_bytes()
        if data.endswith(b"\n"):
            return
        cut = data.rfind(b"\n") + 1
        try:
            json.loads(data[cut:])
        except ValueError:
            pass
        else:  # the whole alarm is there, only its newline is missing
            _append_synced(self.path, b"\n")
            return
        torn = self.path.with_name(self.path.name + ".torn")
        _append_synced(torn, data[cut:] + b"\n")
        with open(self.path, "r+b") as f:
            f.truncate(cut)
            f.flush()
            os.fsync(f.fileno())
        print(f"{self.path}: a torn last line (a write cut short) was moved to {torn}", file=sys.stderr)

    def emit(self, alarm: Alarm) -> bool:
        """Write `alarm` unless its id is already in the file; returns whether it was written."""
        if alarm.id in self.known:
            return False
        _append_synced(self.path, (json.dumps(alarm.to_json()) + "\n").encode("utf-8"))
        self.known.add(alarm.id)
        return True


class StdoutSink:
    """One human line per alarm on stderr (or `stream`)."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr

    def emit(self, alarm: Alarm) -> bool:
        meaning = f" ({alarm.meaning})" if alarm.meaning else ""
        print(f"ALARM {alarm.rule}{meaning}: {alarm.message!r} at {alarm.time:.1f}s, station {alarm.station}, "
              f"confidence {alarm.confidence:.2f}", file=self.stream, flush=True)
        return True


class MqttSink:
    """Publish alarms with QoS 1, after they are in the JSONL log.

    With an `outbox` (the JSONL alarm log), the ids the broker acknowledged are kept in
    `<outbox>.mqtt-acked`; on every (re)connection every logged alarm not yet acknowledged is published,
    so alarms raised while the broker was down, or before a station restart, reach it when it returns.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 1883, topic: str = "dronelight/alarms",
                 client_id: str = "dronelight-station", outbox=None):
        import paho.mqtt.client as mqtt

        self.topic = topic
        self.outbox = Path(outbox) if outbox else None
        self.acked_path = self.outbox.with_name(self.outbox.name + ".mqtt-acked") if self.outbox else None
        self.acked = set(self.acked_path.read_text().split()) if self.acked_path and self.acked_path.exists() else set()
        self.waiting: dict[str, Alarm] = {}  # raised, not yet acknowledged
        if self.outbox:
            for a in read_alarms(self.outbox):
                if a.id not in self.acked:
                    self.waiting[a.id] = a
        self.inflight: dict[int, str] = {}  # MQTT message id -> alarm id
        self._lock = threading.Lock()
        self._connected = threading.Event()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id, clean_session=True)
        self.client.max_queued_messages_set(0)
        self.client.reconnect_delay_set(min_delay=1, max_delay=4)
        self.client.on_connect = self._on_connect
        self.client.on_disconnect = self._on_disconnect
        self.client.on_publish = self._on_publish
        self.client.connect_async(host, port, keepalive=10)
        self.client.loop_start()

    def _on_connect(self, client, userdata, flags, reason_code, properties=None) -> None:
        if getattr(reason_code, "is_failure", False):
            return
        self._connected.set()
        with self._lock:
            self.inflight.clear()  # a new session: whatever was in flight is sent again
            for alarm in list(self.waiting.values()):
                self._publish(alarm)

    def _on_disconnect(self, client, userdata, flags, reason_code, properties=None) -> None:
        self._connected.clear()

    def _on_publish(self, client, userdata, mid, reason_code=None, properties=None) -> None:
        with self._lock:
            aid = self.inflight.pop(mid, None)
            if aid is None or aid not in self.waiting:
                return
            del self.waiting[aid]
            self.acked.add(aid)
            if self.acked_path:
                with open(self.acked_path, "a", encoding="utf-8") as f:
                    f.write(aid + "\n")
                    f.flush()
                    os.fsync(f.fileno())

    def _publish(self, alarm: Alarm) -> None:
        info = self.client.publish(self.topic, json.dumps(alarm.to_json()), qos=1)
        if info.rc == 0:
            self.inflight[info.mid] = alarm.id

    def emit(self, alarm: Alarm) -> bool:
        """Publish `alarm` now if the broker is there, else keep it until it is."""
        with self._lock:
            if alarm.id in self.acked or alarm.id in self.waiting:
                return False
            self.waiting[alarm.id] = alarm
            if self._connected.is_set():
                self._publish(alarm)
        return True

    @property
    def pending(self) -> list[Alarm]:
        """Alarms not yet acknowledged by the broker."""
        with self._lock:
            return list(self.waiting.values())

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every alarm raised so far was acknowledged by the broker."""
        import time

        end = time.time() + timeout
        while time.time() < end:
            if not self.pending:
                return True
            time.sleep(0.05)
        return not self.pending

    def close(self, timeout: float = 5.0) -> None:
        """Wait up to `timeout` for acknowledgements, then disconnect."""
        self.flush(timeout)
        self.client.disconnect()
        self.client.loop_stop()


def parse_hostport(text: str, default_port: int = 1883) -> tuple[str, int]:
    """`HOST:PORT` (or `HOST`) to (host, port)."""
    host, _, port = text.rpartition(":") if ":" in text else (text, "", str(default_port))
    try:
        port_n = int(port)
        assert 1 <= port_n <= 65535
    except (ValueError, AssertionError):
        raise InputError(f"--mqtt must be HOST:PORT with a port in 1..65535, got {text!r}") from None
    return host or "127.0.0.1", port_n
