"""The fast trail renderer: long-exposure images of painted symbols, without simulating a video.

A glyph (one of several Hershey fonts, hand-drawn-like wobble, slant, perspective of a random camera,
tracking wobble, missing stroke pieces) is drawn straight into a dark composite as a glowing trail, with
stars, hot pixels, noise and distractor streaks; `none` images hold the clutter only. Every image goes
through the same `locate` + `crop` as a real composite, so training sees what the reader will see.
"""
from __future__ import annotations

import cv2
import numpy as np

from painter import glyphs as G

from . import locate as L
from .cnn import CLASSES, NONE

FONTS = ("futural", "futuram", "rowmans", "timesr")
TRAIN_FONTS = FONTS


def _wobble(p: np.ndarray, rng, amp: float) -> np.ndarray:
    """Smooth random displacement along the path (tracking error, hand-drawn variation)."""
    n = len(p)
    k = max(2, n // 8)
    ctrl = rng.normal(0, amp, (k, 2))
    u = np.linspace(0, k - 1, n)
    return p + np.column_stack([np.interp(u, np.arange(k), ctrl[:, j]) for j in range(2)])


def _densify(p: np.ndarray, step: float = 0.01) -> np.ndarray:
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    n = max(2, int(s[-1] / step) + 1)
    u = np.linspace(0, s[-1], n)
    return np.column_stack([np.interp(u, s, p[:, 0]), np.interp(u, s, p[:, 1])])


def symbol_strokes(name: str, rng, fonts=TRAIN_FONTS) -> list[np.ndarray]:
    font = fonts[int(rng.integers(len(fonts)))] if len(name) == 1 else G.DEFAULT_FONT
    try:
        g = G.glyph(name, font)
    except Exception:
        g = G.glyph(name)
    return [s.copy() for s in g.strokes]


def _clutter(img: np.ndarray, rng, streaks: bool = True) -> None:
    h, w = img.shape[:2]
    n_stars = int(rng.integers(0, 60))
    ys, xs = rng.integers(0, h, n_stars), rng.integers(0, w, n_stars)
    img[ys, xs] = np.maximum(img[ys, xs], rng.uniform(0.1, 0.9, n_stars)).astype(np.float32)
    if streaks:
        for _ in range(int(rng.integers(0, 3))):
            a = rng.uniform(0, w, 2)
            b = rng.uniform(0, w, 2)
            if rng.random() < 0.5:  # beacon: a dashed line
                n = int(rng.integers(5, 20))
                for q in np.linspace(0, 1, n):
                    c = a + (b - a) * q
                    cv2.circle(img, (int(c[0]), int(c[1])), int(rng.integers(1, 3)), float(rng.uniform(0.4, 1)), -1)
            else:
                cv2.line(img, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), float(rng.uniform(0.3, 1)),
                         int(rng.integers(1, 4)), cv2.LINE_AA)


def render_composite(name: str | None, rng, size: int = 192) -> np.ndarray:
    """A (size,size) float32 long exposure of symbol `name` (None = clutter only), 0..1."""
    img = np.zeros((size, size), np.float32)
    img += rng.uniform(0.02, 0.12)
    if name is not None:
        strokes = symbol_strokes(name, rng)
        pts_all = np.vstack(strokes)
        lo, hi = pts_all.min(axis=0), pts_all.max(axis=0)
        scale = rng.uniform(0.35, 0.7) * size / max(hi[1] - lo[1], (hi[0] - lo[0]) * 0.8, 0.3)
        slant = np.tan(np.radians(rng.normal(0, 7)))
        rot = np.radians(rng.normal(0, 5))
        aspect = rng.uniform(0.7, 1.3)
        # a random camera: yaw foreshortens x, pitch foreshortens y, plus a mild perspective tilt
        yaw, pitch = np.cos(np.radians(rng.uniform(-45, 45))), np.cos(np.radians(rng.uniform(-25, 25)))
        cr, sr = np.cos(rot), np.sin(rot)
        centre = (lo + hi) / 2
        thick = max(1, int(round(rng.uniform(0.015, 0.07) * scale)))
        glow = rng.uniform(0.8, 3.0)
        inten = rng.uniform(0.5, 1.0)
        layer = np.zeros_like(img)
        off = rng.uniform(-0.1, 0.1, 2) * size
        for s in strokes:
            p = _densify(s - centre)
            p = _wobble(p, rng, rng.uniform(0.0, 0.025))
            x = (p[:, 0] + slant * p[:, 1]) * aspect * yaw
            y = p[:, 1] * pitch
            q = np.column_stack([cr * x - sr * y, sr * x + cr * y]) * scale
            q = np.column_stack([q[:, 0] + size / 2 + off[0], size / 2 - q[:, 1] + off[1]])
            if rng.random() < 0.08 and len(q) > 12:  # a missing piece (LED dropout, occlusion)
                a = int(rng.integers(0, len(q) - 6))
                q = np.vstack([q[:a], q[a + int(rng.integers(2, 6)):]]) if rng.random() < 0.5 else q[:a + 3]
            cv2.polylines(layer, [np.round(q * 4).astype(np.int32).reshape(-1, 1, 2)], False, inten, thick,
                          cv2.LINE_AA, shift=2)
        layer = np.maximum(layer, cv2.GaussianBlur(layer, (0, 0), glow) * 1.5)
        img = np.maximum(img, layer)
    _clutter(img, rng)
    img += rng.normal(0, rng.uniform(0.005, 0.04), img.shape).astype(np.float32)
    return np.clip(img, 0, 1)


def sample(label: str, rng) -> np.ndarray:
    """One CNN input (64x64) for `label`, through the real locate + crop."""
    img = render_composite(None if label == NONE else label, rng)
    u8 = (img * 255).astype(np.uint8)
    bbox = L.locate(u8)
    if bbox is None:
        if label != NONE:  # the trail was too faint to find: use its known centre
            bbox = (48, 48, 96, 96)
        else:
            return np.zeros((L.INPUT_SIZE, L.INPUT_SIZE), np.float32) + L.normalise(
                cv2.resize(img, (L.INPUT_SIZE, L.INPUT_SIZE), interpolation=cv2.INTER_AREA))
    return L.crop(u8, bbox)


def make_dataset(n_per_class: int, seed: int = 0, classes=CLASSES, progress: bool = False):
    """(X, y): n_per_class samples of every class, reproducible from `seed`."""
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    X = np.empty((n_per_class * len(classes), L.INPUT_SIZE, L.INPUT_SIZE), np.float32)
    y = np.empty(len(X), np.int64)
    it = range(len(X))
    for i in tqdm(it, desc="render trails", disable=not progress, mininterval=1):
        c = i % len(classes)
        X[i] = sample(classes[c], rng)
        y[i] = c
    return X, y
