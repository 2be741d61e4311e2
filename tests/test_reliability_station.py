"""Faults injected into the camera station: a live URL source that drops and comes back (a real HTTP MJPEG
camera on 127.0.0.1, read by OpenCV's FFmpeg backend), one that never comes back, an evidence folder that
cannot be written, and a station killed with SIGKILL between two alarms and restarted."""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import socketserver
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest

from reader.alarms import read_alarms
from reader.composite import BACKOFF_S, video_frames
from station_support import MOSQUITTO, Broker, Subscriber

DRONELIGHT = [sys.executable, "-m", "reader.cli"]


class MjpegCamera:
    """An IP camera: HTTP on 127.0.0.1 serving JPEG `frames` as multipart/x-mixed-replace, as fast as the
    client reads them. `cut_at` frame indices cut every connection and stop listening there (the camera goes
    away) for `down_s` seconds, then it listens again on the same port and goes on from the cut. After the
    last frame it goes away for good."""

    def __init__(self, frames: list[bytes], cut_at=(), down_s: float = 0.3):
        self.frames, self.cut_at, self.down_s = frames, set(cut_at), down_s
        self.sent, self.cuts, self.connections = 0, 0, 0
        self._conns: set[socket.socket] = set()
        self._lock = threading.Lock()
        self.server = None
        self.port = None
        self.start()

    def start(self) -> None:
        camera = self

        class Handler(socketserver.BaseRequestHandler):
            def handle(self):
                camera.serve(self.request)

        socketserver.ThreadingTCPServer.allow_reuse_address = True
        self.server = socketserver.ThreadingTCPServer(("127.0.0.1", self.port or 0), Handler)
        self.server.daemon_threads = True
        self.port = self.server.server_address[1]
        threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()

    def stop(self) -> None:
        """The camera goes away: stop listening and close every open stream."""
        server, self.server = self.server, None
        if server is not None:
            server.shutdown()
            server.server_close()
        with self._lock:
            conns, self._conns = list(self._conns), set()
        for c in conns:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            c.close()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/video.mjpg"

    def serve(self, conn: socket.socket) -> None:
        with self._lock:
            if self.server is None:
                return
            self._conns.add(conn)
            self.connections += 1
        try:
            request = b""
            while b"\r\n\r\n" not in request:  # read the request: unread bytes would make close() a reset
                chunk = conn.recv(4096)
                if not chunk:
                    return
                request += chunk
            conn.sendall(b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=frame\r\n\r\n")
            while self.sent < len(self.frames):
                jpg = self.frames[self.sent]
                conn.sendall(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(jpg)
                             + jpg + b"\r\n")
                self.sent += 1
                if self.sent in self.cut_at:
                    self.cut_at.discard(self.sent)
                    self.cuts += 1
                    threading.Thread(target=self._outage, daemon=True).start()
                    return
            threading.Thread(target=self.stop, daemon=True).start()  # the end: gone for good
        except OSError:
            pass

    def _outage(self) -> None:
        self.stop()
        time.sleep(self.down_s)
        self.start()


def numbered_frames(n: int) -> list[bytes]:
    """Small JPEG frames whose brightness is their index (times 2), so the reader can tell which arrived."""
    return [cv2.imencode(".jpg", np.full((48, 64, 3), 2 * i, np.uint8))[1].tobytes() for i in range(n)]


def test_url_source_that_drops_is_reopened_with_backoff_and_time_goes_on():
    camera = MjpegCamera(numbered_frames(100), cut_at=[40], down_s=2.2)
    lines, stats, got = [], {}, []
    try:
        for t, frame in video_frames(camera.url, reconnect_s=4.0, log=lines.append, stats=stats):
            got.append((t, int(round(frame.mean() / 2))))
    finally:
        camera.stop()
    index = [i for _, i in got]
    assert index == list(range(100))  # every frame the camera sent, before and after the drop, in order
    t = np.array([tt for tt, _ in got])
    assert np.all(np.diff(t) > 0)
    jump = t[40] - t[39]
    assert 2.2 <= jump <= 2.2 + 2 * BACKOFF_S[0] + 1.0  # video time went on by the outage
    attempts = [ln for ln in lines if "reconnect attempt" in ln]
    assert [a.split(" in ")[-1] for a in attempts[:3]] == ["0.5 s", "1 s", "2 s"]  # doubling backoff
    assert any("reconnected after" in ln for ln in lines)
    assert any("gave up reconnecting" in ln for ln in lines)  # after the last frame it never came back
    assert (stats["drops"], stats["reconnects"], stats["gave_up"]) == (2, 1, True)
    assert camera.connections == 2


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """SOS and V flown in the simulator and filmed once (25 fps, what FFmpeg assumes for MJPEG): the SOS
    frames as JPEGs for the camera, `v.mp4` (V alone) and `sos_v.mp4` (SOS, 2 s of night, V: two alarms)."""
    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.camera import Camera
    from reader.render import render_frames, write_video

    folder = tmp_path_factory.mktemp("reliability")
    fps = 25.0
    cam = Camera(width=640, height=360, fps=fps, shutter_s=1 / fps)
    logs = {text: SimDrone(wind_mps=0.2, seed=seed).fly(plan_text(text)) for text, seed in (("SOS", 3), ("V", 4))}
    jpgs = {text: [] for text in logs}

    def film(text):
        for f in render_frames(logs[text], cam):
            jpgs[text].append(cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes())
            yield f

    def night(n):
        for _ in range(n):
            yield np.zeros((cam.height, cam.width, 3), np.uint8)

    def chain(*parts):
        for part in parts:
            yield from part

    write_video(chain(film("SOS"), night(int(2 * fps)), film("V")), folder / "sos_v.mp4", fps)
    write_video((cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR) for j in jpgs["V"]), folder / "v.mp4", fps)
    return {"fps": fps, "sos_jpgs": jpgs["SOS"], "sos_log": logs["SOS"], "v": folder / "v.mp4",
            "sos_v": folder / "sos_v.mp4"}


def _between_letters(t, log, fps):
    """A frame index in the pen-up between the first two letters (the longest dark gap before 60 % of it)."""
    on = log.led_on
    edges = np.flatnonzero(np.diff(on.astype(int)))
    gaps = [(t[b] - t[a], a, b) for a, b in zip(edges[:-1], edges[1:]) if not on[a + 1] and t[b] < 0.6 * t[-1]]
    _, a, b = max(gaps)
    return int(round((t[a] + 0.3) * fps))


def test_watch_keeps_the_open_message_across_a_camera_drop(rendered, tmp_path):
    jpgs, fps, log = rendered["sos_jpgs"], rendered["fps"], rendered["sos_log"]
    cut = _between_letters(log.t - log.t[0], log, fps)
    camera = MjpegCamera(jpgs, cut_at=[cut], down_s=0.3)
    alarms = tmp_path / "alarms.jsonl"
    try:
        p = subprocess.run(DRONELIGHT + ["watch", "--source", camera.url, "--alarms", str(alarms), "--station", "cam",
                                         "--reconnect-s", "2", "--json"], capture_output=True, text=True, timeout=90)
    finally:
        camera.stop()
    assert p.returncode == 1, p.stderr  # it gave up once the camera was gone for good: a supervisor restarts it
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    assert summary["messages"] == ["SOS"] and summary["alarms"] == 1  # one message across the drop
    assert (summary["source_drops"], summary["reconnects"], summary["gave_up"]) == (2, 1, True)
    assert summary["frames"] == len(jpgs)
    err = p.stderr.splitlines()
    drop = next(i for i, ln in enumerate(err) if "source dropped" in ln)
    back = next(i for i, ln in enumerate(err) if "reconnected after" in ln)
    assert drop < back and any("reconnect attempt 1" in ln for ln in err[drop:back])
    t_drop = float(re.search(r"dropped after ([0-9.]+) s", err[drop]).group(1))
    chars = [tuple(map(float, m.groups())) for m in (re.search(r"character \d at ([0-9.]+)-([0-9.]+)s", ln)
                                                     for ln in err) if m]
    assert chars[0][1] < t_drop < chars[1][0]  # the camera dropped with the message open, between S and O
    assert [a.message for a in read_alarms(alarms)] == ["SOS"]


@pytest.mark.skipif(not os.path.exists(MOSQUITTO), reason="mosquitto is not installed")
def test_alarm_is_written_and_published_when_evidence_cannot_be_written(rendered, tmp_path):
    """The evidence folder's parent is a regular file: mkdir fails with ENOTDIR, as root too (root ignores
    chmod, and mounting a full tmpfs needs privileges CI may not have)."""
    video = rendered["v"]
    blocker = tmp_path / "disk"
    blocker.write_text("not a folder")
    broker = Broker(tmp_path)
    sub = None
    try:
        sub = Subscriber(broker.host, broker.port, "test/alarms", "rescue-team")
        p = subprocess.run(DRONELIGHT + ["watch", "--source", str(video), "--alarms", str(tmp_path / "alarms.jsonl"),
                                         "--evidence", str(blocker / "evidence"), "--mqtt",
                                         f"{broker.host}:{broker.port}", "--topic", "test/alarms", "--json"],
                           capture_output=True, text=True, timeout=60)
        got = sub.wait_for(1)
    finally:
        if sub is not None:
            sub.close()
        broker.stop()
    assert p.returncode == 0, p.stderr
    logged = read_alarms(tmp_path / "alarms.jsonl")
    assert [a.message for a in logged] == ["V"] and logged[0].evidence is None
    assert [m["id"] for m in got] == [logged[0].id]  # published too
    assert len([ln for ln in p.stderr.splitlines() if "evidence image not written" in ln]) == 1
    assert blocker.read_text() == "not a folder"


@pytest.fixture
def full_disk(tmp_path):
    """A 64 KiB tmpfs filled to the last byte (needs mount rights: root in CI; skipped elsewhere)."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        (mnt / "evidence").mkdir()
        with open(mnt / "filler", "wb", buffering=0) as f:
            try:
                while True:
                    f.write(b"\0" * 512)
            except OSError:  # ENOSPC: full
                pass
        yield mnt / "evidence"
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_alarm_is_written_when_the_evidence_disk_is_full(rendered, tmp_path, full_disk):
    from reader.alarms import JsonlSink
    from reader.cnn import default_reader
    from reader.station import Station

    lines = []
    st = Station(default_reader(), station="s", source=str(rendered["v"]), evidence_dir=full_disk,
                 sinks=[JsonlSink(tmp_path / "alarms.jsonl")], log=lines.append)
    last = 0.0
    for last, frame in video_frames(rendered["v"]):
        st.feed(last, frame)
    st.finish(last)
    logged = read_alarms(tmp_path / "alarms.jsonl")
    assert [a.message for a in logged] == ["V"] and logged[0].evidence is None
    assert any("evidence image not written" in ln for ln in lines)
    assert not any(full_disk.iterdir())  # no half-written image left on the full disk


def test_an_alarm_log_that_cannot_be_written_does_not_stop_the_alarm(rendered, tmp_path):
    """The alarm log's disk is full (/dev/full: every write fails with ENOSPC): the station says so and
    the next sink (MQTT in the field) still carries the alarm."""
    from pathlib import Path

    from reader.alarms import JsonlSink
    from reader.cnn import default_reader
    from reader.station import Station

    full = JsonlSink(tmp_path / "alarms.jsonl")
    full.path = Path("/dev/full")
    heard, lines = [], []

    class Collect:
        def emit(self, alarm):
            heard.append(alarm)

    st = Station(default_reader(), station="s", source=str(rendered["v"]), sinks=[full, Collect()],
                 log=lines.append)
    last = 0.0
    for last, frame in video_frames(rendered["v"]):
        st.feed(last, frame)
    st.finish(last)
    assert [a.message for a in heard] == ["V"] == [a.message for a in st.alarms]
    assert any("not written to JsonlSink" in ln and "No space left" in ln for ln in lines), lines


def test_sigkill_between_two_alarms_loses_none_and_duplicates_none(rendered, tmp_path):
    video = rendered["sos_v"]
    alarms = tmp_path / "alarms.jsonl"
    cmd = DRONELIGHT + ["watch", "--source", str(video), "--alarms", str(alarms), "--station", "k", "--json"]
    proc = subprocess.Popen(cmd + ["--realtime", "6"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    killed_with = None
    try:
        end = time.monotonic() + 40
        while time.monotonic() < end and proc.poll() is None:
            if alarms.exists() and alarms.read_text().count("\n") >= 1:
                proc.send_signal(signal.SIGKILL)  # the first alarm is on disk; the second is still to come
                killed_with = proc.wait(5)
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert killed_with == -signal.SIGKILL, "the station ended before it was killed"
    before_text = alarms.read_text()
    before = [json.loads(line) for line in before_text.splitlines()]  # every line written before the kill parses
    assert [a["message"] for a in before] == ["SOS"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    after = [json.loads(line) for line in alarms.read_text().splitlines()]
    assert alarms.read_text().startswith(before_text)  # what was written stays, byte for byte
    assert [a["message"] for a in after] == ["SOS", "V"]
    assert after[0]["id"] == before[0]["id"] and len({a["id"] for a in after}) == 2  # no duplicate
    assert json.loads(p.stdout.strip().splitlines()[-1])["alarms"] == 2  # it saw both again, wrote only V
