"""Film a flight as a night camera would: the LED as a glowing point over a dark sky, sensor noise,
distractor lights, and the video codec. Frames are BGR uint8 arrays (OpenCV's convention).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from painter.drones import FlightLog
from painter.errors import InputError

from .camera import Camera

SCENES = ("clear", "night", "city")
REF_DISTANCE_M = 6.0


def _sky(cam: Camera, scene: str, rng: np.random.Generator) -> np.ndarray:
    h, w = cam.height, cam.width
    y = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    if scene == "clear":
        top, bottom = np.array([40, 20, 10], np.float32), np.array([70, 45, 30], np.float32)
    elif scene == "night":
        top, bottom = np.array([14, 6, 3], np.float32), np.array([34, 22, 16], np.float32)
    else:  # city: sky glow from below
        top, bottom = np.array([20, 14, 12], np.float32), np.array([40, 60, 80], np.float32)
    img = np.broadcast_to(top + (bottom - top) * y, (h, w, 3)).copy()
    n_stars = {"clear": 250, "night": 120, "city": 25}[scene] * w * h // (1280 * 720)
    sx, sy = rng.integers(0, w, n_stars), rng.integers(0, int(h * 0.8), n_stars)
    img[sy, sx] += rng.uniform(40, 200, (n_stars, 1)).astype(np.float32)
    if scene in ("night", "clear"):  # moon glow in a corner
        cx, cy = int(w * rng.uniform(0.6, 0.95)), int(h * rng.uniform(0.05, 0.3))
        yy, xx = np.ogrid[:h, :w]
        glow = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * (0.12 * w) ** 2)).astype(np.float32)
        img += glow[..., None] * np.array([30, 32, 34], np.float32)
    if scene == "city":  # windows and street lamps along the bottom
        for _ in range(60 * w // 1280):
            x0, y0 = rng.integers(0, w), rng.integers(int(h * 0.8), h)
            col = rng.choice([[80, 180, 255], [200, 220, 255], [60, 120, 230]])
            cv2.circle(img, (int(x0), int(y0)), int(rng.integers(1, 4)), [float(c) for c in col], -1)
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    return np.clip(img, 0, 255).astype(np.uint8)


@dataclass
class Distractor:
    kind: str
    p0: np.ndarray
    p1: np.ndarray
    color: tuple
    period_s: float
    radius: int

    def position(self, t: float, duration: float) -> np.ndarray:
        return self.p0 + (self.p1 - self.p0) * (t / max(duration, 1e-6))

    def on(self, t: float, rng: np.random.Generator) -> float:
        if self.kind == "beacon":
            return 1.0 if (t % self.period_s) < 0.12 else 0.0
        if self.kind == "streetlight":
            return float(rng.uniform(0.3, 1.0)) if rng.random() < 0.9 else 0.0
        return 1.0


def _distractors(n: int, cam: Camera, rng: np.random.Generator) -> list[Distractor]:
    out, w, h = [], cam.width, cam.height
    for i in range(n):
        kind = ("beacon", "headlights", "streetlight")[i % 3]
        if kind == "beacon":
            y = rng.uniform(0.05, 0.35) * h
            p0, p1 = np.array([-20, y]), np.array([w + 20, y + rng.uniform(-0.1, 0.1) * h])
            if rng.random() < 0.5:
                p0, p1 = p1, p0
            out.append(Distractor(kind, p0, p1, (60, 60, 255), rng.uniform(0.8, 1.5), 3))
        elif kind == "headlights":
            y = rng.uniform(0.88, 0.98) * h
            out.append(Distractor(kind, np.array([rng.uniform(-0.2, 0.3) * w, y]),
                                  np.array([rng.uniform(0.7, 1.2) * w, y]), (210, 240, 255), 1.0, 4))
        else:
            p = np.array([rng.uniform(0.05, 0.95) * w, rng.uniform(0.6, 0.9) * h])
            out.append(Distractor(kind, p, p, (90, 200, 255), 1.0, 5))
    return out


def _noise_bank(cam: Camera, rng: np.random.Generator, level: float, n: int = 6):
    """Pre-drawn sensor noise (read noise + hot pixels) as uint8 pairs to add and subtract per frame."""
    bank = []
    for _ in range(n):
        z = rng.normal(0, level, (cam.height, cam.width, 1)).astype(np.float32)
        z = np.repeat(z, 3, axis=2) + rng.normal(0, level * 0.4, (cam.height, cam.width, 3)).astype(np.float32)
        pos = np.clip(z, 0, 255).astype(np.uint8)
        neg = np.clip(-z, 0, 255).astype(np.uint8)
        bank.append((pos, neg))
    hot = rng.integers(0, cam.height * cam.width, max(1, cam.height * cam.width // 20000))
    return bank, np.unravel_index(hot, (cam.height, cam.width))


def render_frames(log: FlightLog, cam: Camera | None = None, *, scene: str = "night", distractors: int = 0,
                  seed: int = 0, noise: float = 3.0, gain: float = 1.0, start_s: float | None = None,
                  end_s: float | None = None):
    """Yield the video frames of `log` as seen by `cam`: the LED integrated over each frame's shutter."""
    cam = cam or Camera()
    if scene not in SCENES:
        raise InputError(f"scene must be one of {', '.join(SCENES)}, got {scene!r}")
    rng = np.random.default_rng(seed)
    sky = _sky(cam, scene, rng)
    bank, hot = _noise_bank(cam, rng, noise)
    dis = _distractors(distractors, cam, rng)
    t0 = log.t[0] if start_s is None else start_s
    t1 = log.t[-1] if end_s is None else end_s
    n = int(np.floor((t1 - t0) * cam.fps)) + 1
    uv_all, front = cam.project(log.xyz)
    dist = cam.distance_to(log.xyz)
    bright = np.clip((REF_DISTANCE_M / np.maximum(dist, 0.3)) ** 2, 0, 4) * gain
    sub = 8
    for i in range(n):
        t = t0 + i / cam.fps
        frame = sky.copy()
        ts = np.linspace(t - cam.shutter_s, t, sub)
        idx = np.clip(np.searchsorted(log.t, ts), 0, len(log.t) - 1)
        lit = log.led_on[idx] & front[idx]
        if lit.any():
            uv = np.column_stack([np.interp(ts, log.t, uv_all[:, 0]), np.interp(ts, log.t, uv_all[:, 1])])[lit]
            col = log.rgb[idx][lit].mean(axis=0) * bright[idx][lit].mean()
            _draw_light(frame, uv, col)
        for d in dis:
            a = d.on(t, rng)
            if a > 0:
                p = d.position(t - t0, t1 - t0)
                if d.kind == "headlights":
                    for dx in (-12, 12):
                        _draw_light(frame, np.array([p + [dx, 0]]), np.array(d.color[::-1]) / 255 * a, d.radius)
                else:
                    _draw_light(frame, np.array([p]), np.array(d.color[::-1]) / 255 * a, d.radius)
        pos, neg = bank[int(rng.integers(len(bank)))]
        cv2.add(frame, pos, dst=frame)
        cv2.subtract(frame, neg, dst=frame)
        frame[hot] = 255
        yield frame


def _draw_light(frame: np.ndarray, uv: np.ndarray, rgb: np.ndarray, core: int = 2) -> None:
    """A glowing light trail along pixel points `uv` with colour `rgb` (0..1, may exceed 1 = saturation)."""
    h, w = frame.shape[:2]
    pad = 14
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - pad
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + pad
    X0, Y0, X1, Y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if X1 <= X0 or Y1 <= Y0:
        return
    roi = np.zeros((y1 - y0, x1 - x0), np.float32)
    pts = np.round((uv - [x0, y0]) * 4).astype(np.int32).reshape(-1, 1, 2)
    if len(pts) == 1:
        cv2.circle(roi, tuple(int(v) for v in pts[0, 0]), core * 4, 1.0, -1, cv2.LINE_AA, shift=2)
    else:
        cv2.polylines(roi, [pts], False, 1.0, max(1, core * 2), cv2.LINE_AA, shift=2)
    glow = cv2.GaussianBlur(roi, (0, 0), 4.0) * 2.5
    light = np.maximum(roi, glow)[Y0 - y0:Y1 - y0, X0 - x0:X1 - x0]
    bgr = np.asarray(rgb, np.float32)[::-1] * 255
    add = np.clip(light[..., None] * bgr, 0, 255).astype(np.uint8)
    core_white = np.clip(light - 1.0, 0, 1)[..., None] * 0  # saturation handled by clipping in cv2.add
    region = frame[Y0:Y1, X0:X1]
    cv2.add(region, add, dst=region)
    del core_white


def write_video(frames, path, fps: float, size: tuple[int, int] | None = None) -> int:
    """Write frames to an MPEG-4 file atomically; returns the number of frames written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix or '.mp4'}")
    writer = None
    n = 0
    try:
        for f in frames:
            if writer is None:
                h, w = f.shape[:2]
                writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
                if not writer.isOpened():
                    raise InputError(f"{path}: OpenCV cannot write an MPEG-4 video here")
            writer.write(f)
            n += 1
    except BaseException:
        if writer is not None:
            writer.release()
        tmp.unlink(missing_ok=True)
        raise
    if writer is None:
        raise InputError(f"{path}: no frames to write")
    writer.release()
    os.replace(tmp, path)
    return n
