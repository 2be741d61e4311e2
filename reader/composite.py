"""Long exposure from video frames, at constant cost per frame.

Modes: `lighten` (running maximum, what a camera's long-exposure mode does), `mean` (average), `comet`
(decaying maximum: the newest light brightest, old trails fade) and `lighten-bg` (running maximum of each
frame minus a background estimate, so fixed city lights and sky glow do not drown the trail). With
`window_s` only the last T seconds count: a ring of per-block maxima (or sums), one block per T/blocks
seconds, so each frame costs the same whatever T is. With `fill_gaps` the segment between the LED's
positions in consecutive frames is drawn when it moved far (a fast drone or a short shutter leaves dots).

Sources: a video file, a device index or a URL (`cv2.VideoCapture`), or any iterator of frames; a device
or URL that drops is reopened with backoff (`video_frames`).
All full-frame work is OpenCV in place on uint8 images; nothing is converted to float per frame.
"""
from __future__ import annotations

import queue
import sys
import threading
import time
from collections import deque
from pathlib import Path

import cv2
import numpy as np

from painter.errors import InputError

MODES = ("lighten", "mean", "comet", "lighten-bg")


class Compositor:
    """Accumulate frames (`add`) into one long-exposure image (`result`).

    decay: per-frame fade of `comet` (or `comet_s`, the time constant in seconds at `fps`);
    bg_alpha / bg_every / bg_margin: the background estimate (an exponential average, each pixel updated
    every `bg_every` frames, only where the frame is not much brighter than it, so the LED does not enter it,
    raised by `bg_margin` so the noise floor stays black); threshold: how much brighter than the
    background a pixel must be to count as a light (gap filling).
    """

    def __init__(self, mode: str = "lighten", *, window_s: float | None = None, fps: float = 30.0,
                 blocks: int = 8, decay: float = 0.97, comet_s: float | None = None, bg_alpha: float = 0.05,
                 bg_every: int = 8, bg_margin: int = 6, fill_gaps: bool = False, gap_px: float = 4.0,
                 max_gap_px: float | None = None, gap_width: int = 3, threshold: int = 40):
        if mode not in MODES:
            raise InputError(f"composite mode must be one of {', '.join(MODES)}, got {mode!r}")
        if window_s is not None and not (window_s > 0 and fps > 0 and blocks >= 1):
            raise InputError("a sliding window needs window_s > 0, fps > 0 and blocks >= 1")
        if window_s is not None and mode == "comet":
            raise InputError("comet mode fades by itself (comet_s); it takes no sliding window")
        if comet_s is not None:
            decay = float(np.exp(-1.0 / (comet_s * fps)))
        if not 0 < decay < 1:
            raise InputError(f"comet decay must be in (0, 1), got {decay}")
        self.mode, self.decay, self.fps = mode, decay, fps
        self.bg_alpha, self.bg_every, self.bg_margin = bg_alpha, max(1, bg_every), bg_margin
        self.fill_gaps, self.gap_px, self.max_gap_px = fill_gaps, gap_px, max_gap_px
        self.gap_width, self.threshold = gap_width, threshold
        self.block_frames = max(1, int(round(window_s * fps / blocks))) if window_s else None
        self.ring: deque = deque(maxlen=blocks)
        self._ring_total = None  # max (or sum) of the completed blocks, refreshed once per block
        self.acc = None  # the running image (or the current block's, with a window)
        self.count = 0  # frames in acc (mean)
        self.n = 0
        self._bg = None  # float32 background estimate
        self.background = None  # uint8 background (+ margin) that lighten-bg subtracts
        self._diff = self._gray = None
        self._last_led = None
        self.gaps_filled = 0

    # --- per frame ------------------------------------------------------------------------------
    def add(self, frame: np.ndarray) -> None:
        """Add one HxWx3 uint8 frame."""
        if frame is None or frame.ndim != 3 or frame.dtype != np.uint8:
            raise InputError("a frame is an HxWx3 uint8 image")
        if self.acc is None:
            self._start(frame)
        elif frame.shape != self.acc.shape:
            raise InputError(f"frame shape {frame.shape} differs from the first frame's {self.acc.shape}")
        self.n += 1
        src = frame
        if self.mode == "lighten-bg" or self.fill_gaps:
            src = self._subtract_background(frame)
        if self.mode == "mean":
            cv2.accumulate(frame, self.acc)
        elif self.mode == "comet":
            cv2.addWeighted(self.acc, self.decay, self.acc, 0.0, -0.5, dst=self.acc)
            cv2.max(self.acc, frame, dst=self.acc)
        else:
            cv2.max(self.acc, src if self.mode == "lighten-bg" else frame, dst=self.acc)
        self.count += 1
        if self.fill_gaps and self.mode != "mean":
            self._fill_gap(src)
        if self.block_frames and self.count >= self.block_frames:
            self._close_block()

    def _start(self, frame: np.ndarray) -> None:
        self.acc = np.zeros(frame.shape, np.float32 if self.mode == "mean" else np.uint8)
        if self.mode == "lighten-bg" or self.fill_gaps:
            self._bg = frame.astype(np.float32)
            self.background = cv2.add(frame, (self.bg_margin,) * 3)
            self._diff = np.empty_like(frame)
            self._gray = np.empty(frame.shape[:2], np.uint8)

    def _subtract_background(self, frame: np.ndarray) -> np.ndarray:
        """frame - background (saturating); then fold one band of rows of the frame into the background.

        The band moves down each frame, so every pixel is refreshed every `bg_every` frames at a small,
        constant cost per frame. Pixels much brighter than the background (the LED) are left out.
        """
        cv2.subtract(frame, self.background, dst=self._diff)
        h = frame.shape[0]
        k = self.n % self.bg_every
        y0, y1 = h * k // self.bg_every, h * (k + 1) // self.bg_every
        gray = self._gray[y0:y1]
        cv2.cvtColor(self._diff[y0:y1], cv2.COLOR_BGR2GRAY, dst=gray)
        mask = cv2.threshold(gray, self.threshold // 2, 255, cv2.THRESH_BINARY_INV)[1]
        bg = self._bg[y0:y1]
        cv2.accumulateWeighted(frame[y0:y1], bg, self.bg_alpha, mask=mask)
        cv2.convertScaleAbs(bg, dst=self.background[y0:y1], beta=self.bg_margin)
        return self._diff

    def _fill_gap(self, lit: np.ndarray) -> None:
        """Draw the segment from the LED's last position when it jumped further than `gap_px`.

        The LED is the brightest light near where it was last frame (or, with no track, in the frame).
        """
        h, w = lit.shape[:2]
        reach = self.max_gap_px or 0.15 * w
        X0, Y0, X1, Y1 = 0, 0, w, h
        if self._last_led is not None:
            px, py = self._last_led
            X0, Y0 = max(int(px - reach), 0), max(int(py - reach), 0)
            X1, Y1 = min(int(px + reach) + 1, w), min(int(py + reach) + 1, h)
        gray = self._gray[Y0:Y1, X0:X1]
        cv2.cvtColor(lit[Y0:Y1, X0:X1], cv2.COLOR_BGR2GRAY, dst=gray)
        _, peak, _, loc = cv2.minMaxLoc(gray)
        if peak < self.threshold:
            self._last_led = None
            return
        lx, ly = loc[0] + X0, loc[1] + Y0
        x0, y0, x1, y1 = max(lx - 8, X0), max(ly - 8, Y0), min(lx + 9, X1), min(ly + 9, Y1)  # gray is fresh here
        win = self._gray[y0:y1, x0:x1]
        m = cv2.moments(cv2.threshold(win, peak // 2, 255, cv2.THRESH_TOZERO)[1])
        cx, cy = (x0 + m["m10"] / m["m00"], y0 + m["m01"] / m["m00"]) if m["m00"] else (lx, ly)
        colour = cv2.mean(lit[y0:y1, x0:x1], mask=(win >= peak // 2).astype(np.uint8))[:3]
        scale = 255.0 / max(max(colour), 1.0)
        colour = tuple(min(255.0, c * scale) for c in colour)
        if self._last_led is not None:
            px, py = self._last_led
            if self.gap_px < np.hypot(cx - px, cy - py) <= reach and self._has_hole(px, py, cx, cy):
                cv2.line(self.acc, (int(round(px * 16)), int(round(py * 16))), (int(round(cx * 16)),
                         int(round(cy * 16))), colour, self.gap_width, cv2.LINE_AA, shift=4)
                self.gaps_filled += 1
        self._last_led = (cx, cy)

    def _has_hole(self, px: float, py: float, cx: float, cy: float) -> bool:
        """Whether the composite is dark somewhere on the segment between two LED positions."""
        for a in np.linspace(0.0, 1.0, 9)[1:-1]:
            x, y = int(round(px + (cx - px) * a)), int(round(py + (cy - py) * a))
            floor = 0 if self.mode == "lighten-bg" else int(self.background[y, x].max())
            if int(self.acc[y, x].max()) - floor < self.threshold:
                return True
        return False

    def _close_block(self) -> None:
        old = self.ring[0] if len(self.ring) == self.ring.maxlen else None
        self.ring.append(self.acc)
        total = self._ring_total if self._ring_total is not None else np.empty_like(self.acc)
        total[:] = self.ring[0]
        for b in list(self.ring)[1:]:
            (cv2.add if self.mode == "mean" else cv2.max)(total, b, dst=total)
        self._ring_total = total
        self.acc = old if old is not None else np.empty_like(self.acc)
        self.acc[:] = 0
        self.count = 0

    # --- the picture ----------------------------------------------------------------------------
    def result(self) -> np.ndarray:
        """The long exposure so far (of the last `window_s` seconds with a window), HxWx3 uint8.

        One full-frame operation, whatever the window: the completed blocks are combined once per block.
        """
        if self.n == 0:
            raise InputError("no frames to composite")
        if self.mode == "mean":
            total = self.acc if self._ring_total is None else cv2.add(self.acc, self._ring_total)
            count = self.count + len(self.ring) * (self.block_frames or 0)
            return cv2.convertScaleAbs(total, alpha=1.0 / max(count, 1))
        return self.acc.copy() if self._ring_total is None else cv2.max(self.acc, self._ring_total)


URL_TIMEOUT_MS = 5000  # FFmpeg's open and read timeouts for a URL (OpenCV's default is 30 s)
RECONNECT_S = 300.0  # how long a dropped live source is retried before the station gives up
BACKOFF_S = (0.5, 8.0)  # first and longest wait between reconnection attempts (doubling)


def _is_device(source) -> bool:
    """A camera device index: an int, or a string of digits."""
    return isinstance(source, int) or (isinstance(source, str) and source.isdigit())


def _capture(source) -> cv2.VideoCapture:
    """A `cv2.VideoCapture` on a device index, URL or file; a URL gets short FFmpeg timeouts, so a stalled
    stream is noticed in seconds."""
    if _is_device(source):
        return cv2.VideoCapture(int(source))
    if "://" in str(source):
        cap = cv2.VideoCapture(str(source), cv2.CAP_FFMPEG, [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, URL_TIMEOUT_MS,
                                                             cv2.CAP_PROP_READ_TIMEOUT_MSEC, URL_TIMEOUT_MS])
        if cap.isOpened() or str(source).split("://")[0].lower() in ("http", "https", "rtsp", "rtmp", "udp", "tcp"):
            return cap  # FFmpeg's own protocols: no other backend would do better
    return cv2.VideoCapture(str(source))


def open_video(source) -> cv2.VideoCapture:
    """Open a video file, a device index (int or digit string) or a URL, or raise `InputError`."""
    if isinstance(source, cv2.VideoCapture):
        cap = source
    else:
        if not _is_device(source) and "://" not in str(source):
            p = Path(source)
            if not p.is_file():
                raise InputError(f"{source}: no such video file")
            if p.stat().st_size == 0:
                raise InputError(f"{source}: the video file is empty")
        cap = _capture(source)
    if not cap.isOpened():
        raise InputError(f"{source}: cannot open as a video (not a video, corrupt or truncated, or no such device)")
    return cap


def _is_frame_source(source) -> bool:
    return not isinstance(source, (str, bytes, int, Path, cv2.VideoCapture)) and hasattr(source, "__iter__")


def reopenable(source) -> bool:
    """A camera device or a URL: a source that can drop and come back (a file that ends has ended)."""
    if _is_device(source):
        return True
    return isinstance(source, str) and "://" in source and not source.lower().startswith("file://")


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class _Reconnect:
    """Reopen a dropped source with exponential backoff (BACKOFF_S), one log line per attempt, until a
    frame comes again or `give_up_s` has passed since it dropped."""

    def __init__(self, source, name: str, give_up_s: float, log, stats: dict):
        self.source, self.name, self.give_up_s, self.log, self.stats = source, name, give_up_s, log, stats
        self.since = None  # wall time the source dropped (None: it is up)
        self.delay, self.attempt = BACKOFF_S[0], 0

    def dropped(self, t: float) -> None:
        if self.since is None:
            self.since, self.delay, self.attempt = time.monotonic(), BACKOFF_S[0], 0
            self.stats["drops"] = self.stats.get("drops", 0) + 1
            self.log(f"{self.name}: the source dropped after {t:.1f} s of video; reconnecting "
                     f"(backoff {BACKOFF_S[0]:g} s to {BACKOFF_S[1]:g} s, giving up after {self.give_up_s:g} s)")

    def reopen(self, stop: threading.Event):
        """The reopened capture, or None when stopped or given up."""
        while not stop.is_set():
            waited = time.monotonic() - self.since
            if waited + self.delay > self.give_up_s:
                self.stats["gave_up"] = True
                self.log(f"{self.name}: gave up reconnecting after {waited:.1f} s ({self.attempt} attempts)")
                return None
            self.attempt += 1
            self.log(f"{self.name}: reconnect attempt {self.attempt} in {self.delay:g} s")
            if stop.wait(self.delay):
                return None
            self.delay = min(2 * self.delay, BACKOFF_S[1])
            cap = _capture(self.source)
            if cap.isOpened():
                return cap
            cap.release()
        return None

    def back(self) -> float:
        """The first frame after a drop arrived: the outage in seconds (logged)."""
        gap = time.monotonic() - self.since
        self.stats["reconnects"] = self.stats.get("reconnects", 0) + 1
        self.stats["outage_s"] = round(self.stats.get("outage_s", 0.0) + gap, 3)
        self.log(f"{self.name}: reconnected after {gap:.1f} s (attempt {self.attempt}); video time goes on")
        self.since = None
        return gap


def video_frames(source, start_s: float = 0.0, end_s: float | None = None, *, fps: float | None = None,
                 prefetch: int = 4, name: str | None = None, drop_late: bool | None = None,
                 reconnect_s: float | None = None, log=None, stats: dict | None = None):
    """Yield (time_s, frame) from a video file, device index, URL or an iterator of frames / (t, frame).

    A video that breaks part way (truncated, corrupt) yields the frames that could be decoded, then stops;
    `InputError` is raised only if not one frame could be read. Times are frame index / fps. A thread
    decodes up to `prefetch` frames ahead, so decoding and compositing overlap; `name` names the source
    in error messages. With `drop_late` (the default for a camera device and rtsp/udp/tcp streams, which
    do not wait) the oldest waiting frame is dropped when the consumer falls behind, so it stays live.

    A device or URL that drops is reopened with backoff (0.5 s doubling to 8 s, a `log` line per attempt,
    stderr by default) for up to `reconnect_s` seconds (default RECONNECT_S; 0: never); the generator goes
    on across the outage, times jumping by the time it was down, so the consumer keeps its state. `stats`
    (a dict) gets drops, reconnects, outage_s and gave_up.
    """
    if _is_frame_source(source):
        yield from _iter_frames(source, start_s, end_s, fps or 30.0)
        return
    cap = open_video(source)
    name = name or ("video" if isinstance(source, cv2.VideoCapture) else source)
    rate = fps or cap.get(cv2.CAP_PROP_FPS)
    rate = rate if rate and np.isfinite(rate) and 0 < rate < 1000 else 30.0
    q: queue.Queue = queue.Queue(maxsize=max(1, prefetch))
    stop = threading.Event()
    if drop_late is None:
        drop_late = _is_live(source)
    stats = {} if stats is None else stats
    stats.setdefault("drops", 0)
    stats.setdefault("reconnects", 0)
    stats.setdefault("gave_up", False)
    if reconnect_s is None:
        reconnect_s = RECONNECT_S
    again = None
    if reconnect_s > 0 and not isinstance(source, cv2.VideoCapture) and reopenable(str(source)):
        again = _Reconnect(source, str(name), float(reconnect_s), log or _stderr, stats)
    held = [cap]  # the decoder swaps in a reopened capture
    reader = threading.Thread(target=_decode, args=(held, q, stop, rate, start_s, end_s, drop_late, again),
                              daemon=True)
    reader.start()
    n = 0
    try:
        while True:
            item = q.get()
            if item is None:
                break
            n += 1
            yield item
    finally:
        stop.set()
        while reader.is_alive():  # unblock the decoder if it waits on a full queue
            try:
                q.get(timeout=0.05)
            except queue.Empty:
                pass
        held[0].release()
    if n == 0:
        span = f"from {start_s} s" + (f" to {end_s} s" if end_s is not None else "")
        raise InputError(f"{name}: no frame could be decoded {span} (corrupt, truncated, empty or too short)")


def _is_live(source) -> bool:
    """A camera device or a network stream: frames come at their own pace."""
    if _is_device(source):
        return True
    return isinstance(source, str) and source.split("://")[0].lower() in ("rtsp", "rtp", "udp", "tcp", "srt")


def _decode(held: list, q: queue.Queue, stop: threading.Event, rate: float, start_s: float,
            end_s: float | None, drop_late: bool = False, again: _Reconnect | None = None) -> None:
    """Decode frames from `held[0]` into `q` ahead of the consumer (OpenCV releases the GIL while decoding);
    None ends. With `again`, a read that fails reopens the source (the new capture goes into `held`)."""
    i, t_base = 0, 0.0
    try:
        while not stop.is_set():
            cap = held[0]
            t = t_base + i / rate
            if end_s is not None and t > end_s + 1e-9:
                break
            try:
                if t < start_s:
                    ok, frame = cap.grab(), None
                else:
                    ok, frame = cap.read()
            except cv2.error:
                ok, frame = False, None
            if not ok or (frame is not None and (frame.ndim != 3 or frame.size == 0)):
                total = cap.get(cv2.CAP_PROP_FRAME_COUNT)
                if again is None or (total and total > 0 and i >= total - 1):  # a finite video has ended
                    break
                again.dropped(t)
                new = again.reopen(stop)
                if new is None:
                    break
                held[0] = new
                cap.release()
                continue
            if again is not None and again.since is not None:
                t_base, i = t + again.back(), 0  # video time goes on by the outage
                t = t_base
            i += 1
            if frame is not None and drop_late and q.full():
                try:
                    q.get_nowait()  # the consumer is behind: drop the oldest waiting frame
                except queue.Empty:
                    pass
            if frame is not None:
                while not stop.is_set():
                    try:
                        q.put((t, frame), timeout=0.1)
                        break
                    except queue.Full:
                        pass
    finally:
        q.put(None) if not stop.is_set() else None


def _iter_frames(frames, start_s: float, end_s: float | None, fps: float):
    for i, item in enumerate(frames):
        t, frame = item if isinstance(item, tuple) else (i / fps, item)
        if end_s is not None and t > end_s + 1e-9:
            break
        if t >= start_s:
            yield t, frame


def composite(frames, mode: str = "lighten", **options) -> np.ndarray:
    """Composite an iterable of frames (or (t, frame) pairs) into one image; options go to `Compositor`."""
    c = Compositor(mode, **options)
    for f in frames:
        c.add(f[1] if isinstance(f, tuple) else f)
    return c.result()
