"""Long exposure from video frames: lighten (running maximum), mean, comet (decaying maximum) and
lighten-bg (running maximum of the frame minus a background estimate, so fixed lights do not drown
the trail). Sources: a video file, a device index or URL (cv2.VideoCapture), or any frame iterator.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from painter.errors import InputError

MODES = ("lighten", "mean", "comet", "lighten-bg")


class Compositor:
    """Accumulate frames into one long-exposure image at constant cost per frame."""

    def __init__(self, mode: str = "lighten", decay: float = 0.97, background_frames: int = 15):
        if mode not in MODES:
            raise InputError(f"composite mode must be one of {', '.join(MODES)}, got {mode!r}")
        self.mode, self.decay, self.bg_frames = mode, decay, background_frames
        self.acc = None
        self.n = 0
        self._bg_stack = []
        self.background = None

    def add(self, frame: np.ndarray) -> None:
        if self.acc is None:
            self.acc = np.zeros(frame.shape, np.float32 if self.mode == "mean" else np.uint8)
        elif frame.shape != self.acc.shape:
            raise InputError(f"frame shape {frame.shape} differs from the first frame's {self.acc.shape}")
        self.n += 1
        if self.mode == "lighten":
            cv2.max(self.acc, frame, dst=self.acc)
        elif self.mode == "mean":
            cv2.accumulate(frame, self.acc)
        elif self.mode == "comet":
            cv2.max(cv2.convertScaleAbs(self.acc, alpha=self.decay), frame, dst=self.acc)
        else:
            if self.background is None:
                self._bg_stack.append(frame)
                if len(self._bg_stack) >= self.bg_frames:
                    self.background = np.median(np.stack(self._bg_stack), axis=0).astype(np.uint8)
                    for f in self._bg_stack:
                        cv2.max(self.acc, cv2.subtract(f, self.background), dst=self.acc)
                    self._bg_stack = []
                return
            cv2.max(self.acc, cv2.subtract(frame, self.background), dst=self.acc)

    def result(self) -> np.ndarray:
        if self.n == 0:
            raise InputError("no frames to composite")
        if self.mode == "mean":
            return np.clip(self.acc / self.n, 0, 255).astype(np.uint8)
        if self.mode == "lighten-bg" and self.background is None:
            bg = np.median(np.stack(self._bg_stack), axis=0).astype(np.uint8)
            out = np.zeros_like(bg)
            for f in self._bg_stack:
                cv2.max(out, cv2.subtract(f, bg), dst=out)
            return out
        return self.acc.copy()


def open_video(source) -> cv2.VideoCapture:
    """Open a video file, a device index (int or digit string) or a URL, or raise `InputError`."""
    if isinstance(source, int) or (isinstance(source, str) and source.isdigit()):
        cap = cv2.VideoCapture(int(source))
    else:
        if "://" not in str(source) and not Path(source).exists():
            raise InputError(f"{source}: no such video")
        cap = cv2.VideoCapture(str(source))
    if not cap.isOpened():
        raise InputError(f"{source}: cannot open as a video")
    return cap


def video_frames(source, start_s: float = 0.0, end_s: float | None = None):
    """Yield (time_s, frame) from a video source; raise `InputError` if not one frame can be read."""
    cap = open_video(source)
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    i = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            t = i / fps
            i += 1
            if t < start_s:
                continue
            if end_s is not None and t > end_s:
                break
            yield t, frame
    finally:
        cap.release()
    if i == 0:
        raise InputError(f"{source}: no frame could be decoded (corrupt or empty video)")


def composite(frames, mode: str = "lighten") -> np.ndarray:
    """Composite an iterable of frames (or (t, frame) pairs) into one image."""
    c = Compositor(mode)
    for f in frames:
        c.add(f[1] if isinstance(f, tuple) else f)
    return c.result()
