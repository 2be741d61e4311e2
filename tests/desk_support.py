"""Helpers for the rescue desk tests: a private mosquitto broker, an MQTT publisher, waiting, a headless Chromium."""
from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
import time

from station_support import Broker  # noqa: F401 - one broker helper for all MQTT tests

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


class Publisher:
    """A station-like MQTT client that publishes alarms (QoS 1) and raw heartbeats."""

    def __init__(self, broker: Broker, topic: str = "dronelight/alarms"):
        import paho.mqtt.client as mqtt

        self.topic = topic
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
        self.client.connect(broker.host, broker.port)
        self.client.loop_start()

    def alarm(self, **fields) -> dict:
        a = dict(dict(id=f"a{time.time_ns()}", time=12.5, station="ridge-north", message="X 3", rule="X",
                      confidence=0.93, evidence=None), **fields)
        self.raw(self.topic, json.dumps(a))
        return a

    def raw(self, topic: str, payload, retain: bool = False, qos: int = 1) -> None:
        self.client.publish(topic, payload, qos=qos, retain=retain).wait_for_publish(5)

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


def wait_for(predicate, timeout: float = 5.0, step: float = 0.05):
    """Poll `predicate` until it returns something true (returned) or `timeout` passes (None)."""
    end = time.time() + timeout
    while True:
        value = predicate()
        if value or time.time() > end:
            return value
        time.sleep(step)


def have_browser() -> bool:
    try:
        import selenium  # noqa: F401
    except ImportError:
        return False
    return os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)


def chromium(width: int = 1280, height: int = 900):
    """A headless Chromium driven through Debian's chromedriver (no driver download), fresh profile."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    profile = tempfile.mkdtemp(prefix="desk-chromium-")
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", f"--user-data-dir={profile}", f"--window-size={width},{height}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(options=opts, service=Service(executable_path=CHROMEDRIVER))
    driver._desk_profile = profile
    return driver


def quit_chromium(driver) -> None:
    driver.quit()
    shutil.rmtree(getattr(driver, "_desk_profile", ""), ignore_errors=True)


class EventStream:
    """Read the desk's server-sent events in a thread; `events` is the list of (kind, data) heard so far."""

    def __init__(self, url: str, on_event=None):
        import threading
        from urllib.parse import urlsplit

        u = urlsplit(url)
        self.events: list[tuple[str, object]] = []
        self.on_event = on_event
        self.sock = socket.create_connection((u.hostname, u.port), timeout=30)
        self.sock.sendall(f"GET /events HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\n\r\n".encode())
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        kind, data = None, []
        try:
            for raw in self.sock.makefile("rb"):
                line = raw.decode().rstrip("\r\n")
                if line.startswith("event: "):
                    kind = line[7:]
                elif line.startswith("data: "):
                    data.append(line[6:])
                elif line == "" and kind:
                    event = (kind, json.loads("\n".join(data)))
                    if self.on_event:
                        self.on_event(*event)
                    self.events.append(event)
                    kind, data = None, []
        except (OSError, ValueError):
            pass

    def of(self, kind: str) -> list:
        return [d for k, d in list(self.events) if k == kind]

    def close(self) -> None:
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        self.thread.join(2)
