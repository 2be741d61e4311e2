"""The rescue desk as one object: store + MQTT subscriber + web server + a ticker for station status."""
from __future__ import annotations

import threading
import time

from painter.errors import InputError

from ..heartbeat import HEARTBEAT_ROOT
from .server import Broadcaster, DeskHTTPServer
from .store import DeskStore
from .subscriber import AlarmSubscriber


class Desk:
    """Subscribe to the stations' alarms and heartbeats on `mqtt`, keep them in `db`, serve the page on `http`.

    `http` port 0 picks a free port (see `url`). `token` (None: acknowledging is off) guards every change.
    """

    def __init__(self, db, mqtt=("127.0.0.1", 1883), topic: str = "dronelight/alarms",
                 http=("127.0.0.1", 8080), token: str | None = None, heartbeat_root: str = HEARTBEAT_ROOT,
                 tick_s: float = 1.0, log=None):
        self.log = log or (lambda msg: None)
        self.store = DeskStore(db)
        self.events = Broadcaster()
        info = {"topic": topic, "mqtt": f"{mqtt[0]}:{mqtt[1]}"}
        try:
            self.httpd = DeskHTTPServer(tuple(http), self.store, self.events, token or None, info)
        except OSError as e:
            self.store.close()
            raise InputError(f"--http {http[0]}:{http[1]}: cannot listen there ({e.strerror or e})") from None
        self.subscriber = AlarmSubscriber(self.store, mqtt[0], int(mqtt[1]), topic, heartbeat_root,
                                          on_event=self._on_event, log=self.log)
        self.tick_s = tick_s
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                          name="desk-http", daemon=True),
                         threading.Thread(target=self._tick, name="desk-tick", daemon=True)]
        self._last_stations = None
        self._started = False

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host if ':' not in host else f'[{host}]'}:{port}/"

    def start(self) -> "Desk":
        self.subscriber.start()
        self._started = True
        for t in self._threads:
            t.start()
        return self

    def wait_connected(self, timeout: float = 5.0) -> bool:
        """Wait until the broker accepted the desk's subscription."""
        return self.subscriber.connected.wait(timeout)

    def _on_event(self, kind: str, payload) -> None:
        if kind == "alarm":
            self.events.publish("alarm", payload)
        self._publish_stations()

    def _publish_stations(self) -> None:
        stations = self.store.stations()
        key = [(s["station"], s["state"], s["last_seen"], s["alarms_today"]) for s in stations]
        if key != self._last_stations:
            self._last_stations = key
            self.events.publish("stations", {"now": time.time(), "stations": stations})

    def _tick(self) -> None:
        """Re-judge station status every `tick_s`, so a station that stopped beating turns silent on the page."""
        while not self._stop.wait(self.tick_s):
            try:
                self._publish_stations()
            except Exception as e:  # the store closed under us at shutdown, or a transient SQLite error
                if not self._stop.is_set():
                    self.log(f"desk: station status failed: {e}")

    def close(self) -> None:
        """Stop listening and serving; the database keeps everything."""
        self._stop.set()
        self.subscriber.stop()
        self.events.close()
        if self._started:
            self.httpd.shutdown()
        self.httpd.server_close()
        for t in self._threads:
            if t.is_alive():
                t.join(2)
        self.store.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
