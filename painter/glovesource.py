"""Live glove sources: the glove's serial port (pyserial), UDP datagrams, or a file replay, cut into gestures.

Line protocol (one sample a line): `ax,ay,az[,gx,gy,gz][,flex]` - 3, 4, 6 or 7 numbers. `units='raw'`: the
MPU-6050's counts (16384 per g, 131 per deg/s); `units='g'`: g and deg/s. A garbled or partial line is skipped
and counted in `stats['garbled']`, never fatal.

Gestures: with a flex column, a gesture starts when flex rises above `flex_threshold` (hand clasped) and
ends when it falls back. Without one, a gesture starts when the acceleration leaves the slowly tracked
gravity vector (with a short pre-roll) and ends when the hand is at rest again in whatever pose: the
acceleration steady about its own short mean, against the glove's own jitter at rest. A segment longer than a gesture
(`MAX_GESTURE_S`: a clasp held while climbing) runs on to its end and comes out once, whole, and every model
rejects it; it used to come out in 6 s pieces, each read as some letter and flown.

    with open_glove("udp:127.0.0.1:5005") as glove:
        for rec in glove.gestures():
            print(model.predict([rec]))
"""
from __future__ import annotations

import socket
import time
from collections import deque
from pathlib import Path
from urllib.parse import parse_qs

import numpy as np

from .errors import InputError
from .glove import COUNTS_PER_G, GLOVE_G, GYRO_COUNTS_PER_DPS, MAX_GESTURE_S, PAPER_RATE_HZ, ImuRecording, load_folder

DEFAULT_FLEX_THRESHOLD = 500.0  # half of a 10-bit analogRead span: bent past the middle
#: without a flex column, a gesture starts when the motion energy passes REST_ON times the glove's jitter at
#: rest (and `on_g`), and ends when the jitter falls under REST_OFF times it (and `off_g`) for `quiet_s`, cut
#: after its last sample more than SETTLED times that from the pose the hand came to rest in. Chosen on
#: streams of the paper's real letters with rests between them, at 0.2-3 times the rest noise of the
#: paper's own stream (`imu_data.csv`): docs/notes/gesture.md, "Cutting a stream without a flex sensor"
REST_ON, REST_OFF, SETTLED = 3.0, 2.0, 2.0
UNITS_CHECK_N = 25  # samples of a live glove looked at for its units (half a second)


def parse_line(line: str, units: str = "raw"):
    """One protocol line -> (accel g (3,), gyro deg/s (3,) or None, flex or None), or None when garbled."""
    parts = line.strip().split(",")
    if len(parts) not in (3, 4, 6, 7):
        return None
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        return None
    if not all(np.isfinite(vals)):
        return None
    a_scale, g_scale = (COUNTS_PER_G, GYRO_COUNTS_PER_DPS) if units == "raw" else (1.0, 1.0)
    accel = np.array(vals[:3]) / a_scale
    gyro = np.array(vals[3:6]) / g_scale if len(vals) >= 6 else None
    flex = vals[-1] if len(vals) in (4, 7) else None
    return accel, gyro, flex


class Segmenter:
    """Cuts a sample stream into gestures, by the flex sensor when it is there, else by motion energy."""

    def __init__(self, rate_hz: float = PAPER_RATE_HZ, flex_threshold: float | None = None,
                 on_g: float = 0.12, off_g: float = 0.05, quiet_s: float = 0.25, pre_s: float = 0.1,
                 min_s: float = 0.3, max_s: float = MAX_GESTURE_S):
        self.rate = rate_hz
        self.flex_threshold = DEFAULT_FLEX_THRESHOLD if flex_threshold is None else flex_threshold
        self.on, self.off = on_g, off_g
        self.quiet_n, self.pre_n = int(quiet_s * rate_hz), int(pre_s * rate_hz)
        # a segment longer than max_s is not a gesture: it runs on to its end (release, or quiet) and is given
        # out whole, so the model sees its true length and rejects it; past keep_n samples only the count grows
        self.min_n, self.max_n = max(10, int(min_s * rate_hz)), int(max_s * rate_hz)
        self.keep_n = 10 * self.max_n
        self.held = 0  # samples of the segment in progress beyond keep_n, not kept
        self.gravity = None
        self.energy = 0.0
        # the end of a gesture is the hand coming to rest in whatever pose: the acceleration steady, measured
        # from its own mean of the last few samples (`local`), against the glove's own jitter at rest (`rest`)
        self.local, self.steady = None, 0.0
        self.idle = deque(maxlen=max(10, int(2 * rate_hz)))  # the jitter of the last 2 s at rest
        self.seen = 0
        self.buf, self.gyro, self.history = [], [], []
        self.active, self.quiet = False, 0

    @property
    def rest(self) -> float:
        """The glove's own jitter at rest: the median over the last 2 s of rest (a slow turn of the wrist in
        them does not raise it)."""
        return float(np.median(self.idle)) if self.idle else 0.0

    def _emit(self, source: str):
        n = len(self.buf)
        if self.gyro and len(self.gyro) != n:
            self.gyro = []
        rec = None
        if n >= self.min_n:
            gyro = np.array(self.gyro) if self.gyro else None
            rec = ImuRecording(accel=np.array(self.buf), gyro=gyro, rate_hz=self.rate, source=source)
            if self.held:  # the samples not kept still count in its length
                rec.extra["held_s"] = (n + self.held) / self.rate
        self.buf, self.gyro, self.active, self.quiet, self.held = [], [], False, 0, 0
        return rec

    def _keep(self, accel, gyro) -> None:
        if len(self.buf) >= self.keep_n:
            self.held += 1
            return
        self.buf.append(accel)
        if gyro is not None:
            self.gyro.append(gyro)

    def push(self, accel, gyro, flex, source: str = "glove"):
        """Feed one sample; returns an `ImuRecording` when a gesture has just ended, else None."""
        if flex is not None:
            if flex > self.flex_threshold:
                self.active = True
                self._keep(accel, gyro)
                return None
            return self._emit(source) if self.active else None
        accel = np.asarray(accel, dtype=float)
        if self.gravity is None:
            self.gravity, self.local = accel.copy(), accel.copy()
        self.local = 0.7 * self.local + 0.3 * accel
        self.steady = 0.7 * self.steady + 0.3 * float(np.linalg.norm(accel - self.local))
        dev = float(np.linalg.norm(accel - self.gravity))
        self.energy = 0.7 * self.energy + 0.3 * dev
        if not self.active:
            self.gravity = 0.95 * self.gravity + 0.05 * accel  # follow gravity while the hand is still
            self.seen += 1
            if self.seen > 10:  # once the short means have settled
                self.idle.append(self.steady)
            self.history = (self.history + [(accel, gyro)])[-self.pre_n - 1:]
            if len(self.idle) >= 10 and self.energy > max(self.on, REST_ON * self.rest):
                self.active = True
                for a, g in self.history:
                    self._keep(a, g)
                self.history = []
            return None
        self._keep(accel, gyro)
        quiet_g = max(self.off, REST_OFF * self.rest)
        self.quiet = self.quiet + 1 if self.steady < quiet_g else 0
        if self.quiet < self.quiet_n:
            return None
        if not self.held:  # it ends where the hand settled: the last sample away from the rest it came to
            a = np.asarray(self.buf)
            away = np.flatnonzero(np.linalg.norm(a - self.local, axis=1) > SETTLED * quiet_g)
            end = min(len(a) - self.quiet_n, away[-1] + 3 if len(away) else 0)
            self.buf, self.gyro = self.buf[:end], self.gyro[:end] if self.gyro else []
        self.gravity, self.energy = self.local.copy(), 0.0  # at rest in this pose now, wherever it is
        return self._emit(source)

    def flush(self, source: str = "glove"):
        """The gesture in progress when the stream ends (or None)."""
        return self._emit(source) if self.active else None


class GloveSource:
    """A stream of glove lines cut into gestures; `stats` counts lines, garbled lines and gestures."""

    def __init__(self, lines, name: str, *, units: str = "raw", rate_hz: float = PAPER_RATE_HZ,
                 flex_threshold: float | None = None, realtime: bool = True, closer=None, recordings=None,
                 warn=None):
        if units not in ("raw", "g"):
            raise InputError(f"glove units must be 'raw' or 'g', got {units!r}")
        self._lines, self._recordings, self._closer = lines, recordings, closer
        self.name, self.units, self.rate_hz, self.realtime = name, units, rate_hz, realtime
        self.flex_threshold = flex_threshold
        self.stats = {"lines": 0, "garbled": 0, "gestures": 0}
        self.warn = warn  # called once with a line of text when the samples look like the other units
        self._first: list[float] = []

    def gestures(self):
        """Yield one `ImuRecording` per detected gesture until the source ends (or forever on a live link)."""
        if self._recordings is not None:  # replay of a folder of gesture recordings
            for rec in self._recordings:
                if self.realtime:
                    time.sleep(rec.duration_s)
                self.stats["lines"] += len(rec)
                self.stats["gestures"] += 1
                yield rec
            return
        seg = Segmenter(self.rate_hz, self.flex_threshold)
        t0, n = time.monotonic(), 0
        for line in self._lines:
            if not line.strip():
                continue
            self.stats["lines"] += 1
            sample = parse_line(line, self.units)
            if sample is None:
                self.stats["garbled"] += 1
                continue
            if self._first is not None:
                self._check_units(sample[0])
            if self.realtime and self._closer is None:  # pace a file replay at the recorded rate
                n += 1
                delay = t0 + n / self.rate_hz - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            rec = seg.push(*sample, source=self.name)
            if rec is not None:
                self.stats["gestures"] += 1
                yield rec
        rec = seg.flush(self.name)
        if rec is not None:
            self.stats["gestures"] += 1
            yield rec

    def _check_units(self, accel) -> None:
        """A glove on a hand reads about 1 g: after UNITS_CHECK_N samples whose median magnitude is outside
        `GLOVE_G`, say once which units the numbers look like (the samples are used as they are)."""
        self._first.append(float(np.linalg.norm(accel)))
        if len(self._first) < UNITS_CHECK_N:
            return
        g, self._first = float(np.median(self._first)), None
        if GLOVE_G[0] <= g <= GLOVE_G[1]:  # the range `glove.implausible` accepts a gesture in
            return
        other = "g" if self.units == "raw" else "raw"
        msg = (f"{self.name}: the accelerometer reads {g:.3g} g at the median of its first {UNITS_CHECK_N} "
               f"samples, a glove reads about 1 g: are its units {other!r}? (--units {other})")
        self.stats["units_warning"] = msg
        if self.warn is not None:
            self.warn(msg)

    def close(self) -> None:
        """Release the port or socket."""
        if self._closer:
            self._closer()
            self._closer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _serial_lines(port, idle_timeout_s):
    buf, last = b"", time.monotonic()
    while True:
        chunk = port.read(port.in_waiting or 1)
        if chunk:
            last = time.monotonic()
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for ln in lines:
                yield ln.decode("ascii", errors="replace")
        elif idle_timeout_s is not None and time.monotonic() - last > idle_timeout_s:
            if buf:
                yield buf.decode("ascii", errors="replace")
            return


def _udp_lines(sock, idle_timeout_s):
    sock.settimeout(0.2 if idle_timeout_s is None else min(0.2, idle_timeout_s))
    last = time.monotonic()
    while True:
        try:
            data, _ = sock.recvfrom(65536)
        except socket.timeout:
            if idle_timeout_s is not None and time.monotonic() - last > idle_timeout_s:
                return
            continue
        except OSError:
            return
        last = time.monotonic()
        yield from data.decode("ascii", errors="replace").splitlines()


def open_glove(spec: str, *, units: str = "raw", realtime: bool = True, flex_threshold: float | None = None,
               rate_hz: float = PAPER_RATE_HZ, idle_timeout_s: float | None = None, warn=None) -> GloveSource:
    """Open a glove: `serial:/dev/ttyUSB0[?baud=115200]`, `udp:127.0.0.1:5005` or `replay:PATH`.

    `replay:` a folder of `<letter>_<n>.csv` recordings (each one gesture) or a stream file in the line
    protocol; `realtime=False` replays as fast as possible. `idle_timeout_s` ends a live source that has
    been silent that long (None: wait forever). `warn(text)` hears, once, that the samples look like the
    other units.
    """
    kind, _, rest = spec.partition(":")
    path, _, query = rest.partition("?")
    opts = {k: v[-1] for k, v in parse_qs(query).items()}
    if kind == "serial":
        import serial

        try:
            baud = int(opts.get("baud", 115200))
        except ValueError:
            raise InputError(f"{spec}: baud must be an integer") from None
        try:
            port = serial.serial_for_url(path, baudrate=baud, timeout=0.1)
        except (serial.SerialException, ValueError) as e:
            raise InputError(f"{spec}: cannot open serial port: {e}") from None
        return GloveSource(_serial_lines(port, idle_timeout_s), spec, units=units, rate_hz=rate_hz,
                           flex_threshold=flex_threshold, realtime=realtime, closer=port.close, warn=warn)
    if kind == "udp":
        host, _, port_s = path.rpartition(":")
        try:
            port = int(port_s)
            assert 0 <= port <= 65535
        except (ValueError, AssertionError):
            raise InputError(f"{spec}: expected udp:HOST:PORT with a port in 0..65535") from None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((host or "127.0.0.1", port))
        except OSError as e:
            sock.close()
            raise InputError(f"{spec}: cannot listen: {e.strerror}") from None
        return GloveSource(_udp_lines(sock, idle_timeout_s), spec, units=units, rate_hz=rate_hz,
                           flex_threshold=flex_threshold, realtime=realtime, closer=sock.close, warn=warn)
    if kind == "replay":
        p = Path(path)
        if p.is_dir():
            return GloveSource(None, spec, units=units, rate_hz=rate_hz, realtime=realtime,
                               recordings=load_folder(p))
        if not p.is_file():
            raise InputError(f"{spec}: no such replay folder or stream file")
        lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
        if lines and lines[0].lower().startswith("t,"):  # the timed stream format: drop the time column
            lines = [ln.split(",", 1)[1] if "," in ln else ln for ln in lines[1:]]
            units = "g"
        return GloveSource(iter(lines), spec, units=units, rate_hz=rate_hz, flex_threshold=flex_threshold,
                           realtime=realtime, warn=warn)
    raise InputError(f"glove {spec!r}: expected serial:PORT[?baud=N], udp:HOST:PORT or replay:PATH")
