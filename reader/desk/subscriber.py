"""The desk's ear: an MQTT client that stores each alarm and heartbeat it hears, then tells the page.

Alarms come on the alarm topic with QoS 1 and a persistent session (`clean_session=False`, a client id
fixed per database), so alarms published while the desk was down wait at the broker and arrive when it
returns. Each alarm is committed to the store first and only then announced.
"""
from __future__ import annotations

import hashlib
import json
import threading
import time

from painter.errors import InputError

from ..alarms import Alarm
from ..heartbeat import HEARTBEAT_ROOT
from .store import DeskStore


def desk_client_id(db_path) -> str:
    """A client id that stays the same for the same database, so a restarted desk resumes its MQTT session."""
    from pathlib import Path

    return "dronelight-desk-" + hashlib.sha1(str(Path(db_path).resolve()).encode()).hexdigest()[:10]


class AlarmSubscriber:
    """Subscribe to alarms and heartbeats on `host:port`; call `on_event(kind, payload)` after each store."""

    def __init__(self, store: DeskStore, host: str, port: int, topic: str = "dronelight/alarms",
                 heartbeat_root: str = HEARTBEAT_ROOT, on_event=None, log=None, client_id: str | None = None):
        import paho.mqtt.client as mqtt

        self.store, self.topic, self.on_event = store, topic, on_event or (lambda kind, payload: None)
        self.heartbeat_topic = f"{heartbeat_root}/+/heartbeat"
        self.log = log or (lambda msg: None)
        self.rejected = 0
        self.connected = threading.Event()  # set once the broker confirmed the subscriptions
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id or desk_client_id(store.path),
                                  clean_session=False)
        self.client.reconnect_delay_set(min_delay=1, max_delay=8)
        self.client.on_connect = self._on_connect
        self.client.on_disconnect = lambda c, u, f, rc, p=None: self.connected.clear()
        self.client.on_message = self._on_message
        self.client.on_subscribe = lambda c, u, mid, codes, p=None: self.connected.set()
        self.client.connect_async(host, port, keepalive=10)

    def start(self) -> "AlarmSubscriber":
        self.client.loop_start()
        return self

    def stop(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()

    def _on_connect(self, client, userdata, flags, reason_code, properties=None):
        if reason_code.is_failure:
            self.log(f"desk: broker refused the connection: {reason_code}")
            return
        client.subscribe([(self.topic, 1), (self.heartbeat_topic, 0)])

    def _on_message(self, client, userdata, msg):
        try:
            if msg.topic.endswith("/heartbeat") and msg.topic != self.topic:
                self._heartbeat(msg)
            else:
                self._alarm(msg)
        except InputError as e:
            self.rejected += 1
            self.log(f"desk: ignored a message on {msg.topic}: {e}")
        except Exception as e:  # never let one bad message stop the desk from listening
            self.rejected += 1
            self.log(f"desk: could not handle a message on {msg.topic}: {e.__class__.__name__}: {e}")

    @staticmethod
    def _json(msg) -> dict:
        try:
            return json.loads(msg.payload.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise InputError(f"{msg.topic}: payload is not JSON") from None

    def _alarm(self, msg) -> None:
        alarm = Alarm.from_json(self._json(msg), msg.topic)
        row = self.store.add_alarm(alarm)
        if row is not None:
            self.log(f"desk: alarm {alarm.rule} {alarm.message!r} from {alarm.station}")
            self.on_event("alarm", row)

    def _heartbeat(self, msg) -> None:
        d = self._json(msg)
        if not isinstance(d, dict):
            raise InputError(f"{msg.topic}: a heartbeat is a JSON object")
        station = msg.topic.split("/")[-2]
        now = time.time()
        try:
            interval = float(d.get("interval", 5.0))
            sent = float(d.get("sent", now))
        except (TypeError, ValueError):
            raise InputError(f"{msg.topic}: heartbeat has a bad 'interval' or 'sent'") from None
        # a retained beat is old news: when it was sent, not now (and never in the future)
        at = min(sent, now) if msg.retain else now
        state = str(d.get("state", "alive"))
        if state not in ("alive", "stopped", "lost"):
            raise InputError(f"{msg.topic}: unknown heartbeat state {state!r}")
        if state == "lost":  # the broker's last will: the station's last beat stays its last sign of life
            at = None
        self.store.heartbeat(station, at, interval if interval > 0 else 5.0, state)
        self.on_event("heartbeat", {"station": station, "state": state})
