"""Station heartbeat: a small retained MQTT message every few seconds, so the rescue desk knows who is watching.

Topic `dronelight/stations/<station>/heartbeat`, payload JSON
`{"station", "state", "sent", "interval", ...}` with `state` one of `alive` (a beat), `stopped` (the
station closed cleanly) or `lost` (the broker's last will, sent when the station vanishes without a goodbye).
The message is retained so a desk that starts later still learns when each station was last heard.
"""
from __future__ import annotations

import json
import threading
import time

HEARTBEAT_ROOT = "dronelight/stations"
HEARTBEAT_INTERVAL_S = 5.0


def heartbeat_topic(station: str, root: str = HEARTBEAT_ROOT) -> str:
    """The MQTT topic a station beats on."""
    if not station or any(c in station for c in "+#/"):
        from painter.errors import InputError

        raise InputError(f"station name {station!r} cannot be part of an MQTT topic (no '/', '+', '#')")
    return f"{root}/{station}/heartbeat"


def heartbeat_payload(station: str, state: str, interval: float, **extra) -> bytes:
    """The JSON of one heartbeat, stamped with the station's wall clock."""
    return json.dumps(dict(extra, station=station, state=state, sent=time.time(), interval=interval)).encode()


class Heartbeat:
    """Publish `alive` every `interval` seconds from a background thread until `stop()` says `stopped`.

    `status` is an optional function returning a dict merged into each beat (frames seen, alarms raised).
    """

    def __init__(self, host: str, port: int, station: str, interval: float = HEARTBEAT_INTERVAL_S,
                 root: str = HEARTBEAT_ROOT, status=None):
        import paho.mqtt.client as mqtt

        if interval <= 0:
            from painter.errors import InputError

            raise InputError(f"heartbeat interval must be > 0 s, got {interval}")
        self.station, self.interval, self.status = station, float(interval), status
        self.topic = heartbeat_topic(station, root)
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"dronelight-{station}-heartbeat")
        self.client.will_set(self.topic, heartbeat_payload(station, "lost", self.interval), qos=1, retain=True)
        self.client.reconnect_delay_set(min_delay=1, max_delay=8)
        self.client.connect_async(host, port, keepalive=max(2, int(round(2 * self.interval))))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"heartbeat-{station}", daemon=True)
        self.beats = 0

    def start(self) -> "Heartbeat":
        """Connect and start beating (the first beat goes as soon as the broker answers)."""
        self.client.loop_start()
        self._thread.start()
        return self

    def beat(self) -> None:
        """Publish one `alive` beat now."""
        extra = {}
        if self.status is not None:
            try:
                extra = dict(self.status())
            except Exception:  # a status callback must never stop the heartbeat
                extra = {}
        self.client.publish(self.topic, heartbeat_payload(self.station, "alive", self.interval, **extra),
                            qos=0, retain=True)
        self.beats += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.client.is_connected():
                self.beat()
                self._stop.wait(self.interval)
            else:
                self._stop.wait(0.1)

    def stop(self, timeout: float = 2.0) -> None:
        """Say `stopped` (retained) and disconnect, so the desk does not wait for missed beats."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        if not self.beats:  # a short watch: give the broker a moment, so the desk hears at least the goodbye
            end = time.time() + timeout / 2
            while not self.client.is_connected() and time.time() < end:
                time.sleep(0.05)
        if self.client.is_connected():
            info = self.client.publish(self.topic, heartbeat_payload(self.station, "stopped", self.interval),
                                       qos=1, retain=True)
            try:
                info.wait_for_publish(timeout)
            except (RuntimeError, ValueError):
                pass
        self.client.disconnect()
        self.client.loop_stop()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
