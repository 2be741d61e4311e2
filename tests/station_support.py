"""Helpers for the reader and station tests: a private mosquitto (with persistence, restartable on the
same port), an MQTT subscriber with a persistent session, and a small rendered flight video."""
from __future__ import annotations

import getpass
import json
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Broker:
    """`mosquitto -c conf` on a free 127.0.0.1 port; stop() and start() keep the port and the stored sessions."""

    def __init__(self, folder: Path, port: int | None = None):
        self.host, self.port = "127.0.0.1", port or free_tcp_port()
        self.folder = Path(folder)
        self.conf = self.folder / "mosquitto.conf"
        self.conf.write_text(f"listener {self.port} 127.0.0.1\nallow_anonymous true\npersistence true\nuser {getpass.getuser()}\n"
                             f"persistence_location {self.folder}/\nautosave_interval 1\n")
        self.proc = None
        self.start()

    def start(self) -> None:
        self.proc = subprocess.Popen([MOSQUITTO, "-c", str(self.conf)], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        end = time.time() + 5
        while time.time() < end:
            try:
                socket.create_connection((self.host, self.port), timeout=0.2).close()
                return
            except OSError:
                time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"mosquitto did not start on port {self.port}")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


class Subscriber:
    """A rescue-team client: persistent session, QoS 1, so the broker keeps alarms for it while it is away."""

    def __init__(self, host: str, port: int, topic: str, client_id: str):
        import paho.mqtt.client as mqtt

        self.messages: list[dict] = []
        self.subscribed = threading.Event()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id, clean_session=False)
        self.client.reconnect_delay_set(min_delay=1, max_delay=2)

        def on_connect(c, u, f, rc, p=None):
            c.subscribe(topic, qos=1)

        self.client.on_connect = on_connect
        self.client.on_subscribe = lambda *a: self.subscribed.set()
        self.client.on_message = lambda c, u, m: self.messages.append(json.loads(m.payload))
        self.client.connect(host, port, keepalive=5)
        self.client.loop_start()
        if not self.subscribed.wait(5):
            raise RuntimeError("subscriber did not subscribe")

    def wait_for(self, n: int, timeout: float = 15.0) -> list[dict]:
        end = time.time() + timeout
        while time.time() < end and len(self.messages) < n:
            time.sleep(0.05)
        return list(self.messages)

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


def flight_video(text: str, path: Path, *, width: int = 640, height: int = 360, fps: float = 15.0,
                 distractors: int = 0, seed: int = 0):
    """Plan and fly `text` in the simulator, film it with the renderer and write an MPEG-4 video.

    Returns (path, time of the last lit LED sample in the video)."""
    import numpy as np

    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.camera import Camera
    from reader.render import render_frames, write_video

    log = SimDrone(wind_mps=0.2, seed=seed).fly(plan_text(text))
    cam = Camera(width=width, height=height, fps=fps, shutter_s=1 / fps)
    write_video(render_frames(log, cam, distractors=distractors, seed=seed), path, fps)
    last = float(log.t[np.nonzero(log.led_on)[0][-1]] - log.t[0])
    return path, last
