"""Find the painted trail in a long-exposure composite and normalise it to the CNN's input.

The trail is bright, thick with glow and connected; clutter is stars (isolated points), hot pixels and
straight streaks (a beacon or headlights crossing the frame). We subtract a smooth background, keep
connected components that are neither tiny nor long straight lines, and crop their union with a margin.
"""
from __future__ import annotations

import cv2
import numpy as np

INPUT_SIZE = 64
MARGIN = 0.12


def foreground(img: np.ndarray) -> np.ndarray:
    """Grayscale light above a smooth local background (float32, 0..1)."""
    gray = img if img.ndim == 2 else img.max(axis=2)
    gray = gray.astype(np.float32) / 255.0
    small = cv2.resize(gray, None, fx=0.125, fy=0.125, interpolation=cv2.INTER_AREA)
    bg = cv2.resize(cv2.medianBlur((small * 255).astype(np.uint8), 5).astype(np.float32) / 255.0,
                    (gray.shape[1], gray.shape[0]), interpolation=cv2.INTER_LINEAR)
    return np.clip(gray - bg, 0, 1)


def _is_streak(stats_row, comp_mask: np.ndarray) -> bool:
    """A long, thin, straight component: a light that crossed the frame, not a painted symbol."""
    ys, xs = np.nonzero(comp_mask)
    if len(xs) < 20:
        return False
    pts = np.column_stack([xs, ys]).astype(np.float32)
    pts -= pts.mean(axis=0)
    ev = np.linalg.eigvalsh(np.cov(pts.T))
    length = 4 * np.sqrt(max(ev[1], 1e-6))
    width = 4 * np.sqrt(max(ev[0], 1e-6))
    return length > 120 and width < 0.06 * length


def locate(img: np.ndarray, threshold: float = 0.25) -> tuple[int, int, int, int] | None:
    """Bounding box [x, y, w, h] of the painted trail, or None when nothing is painted."""
    fg = foreground(img)
    mask = (fg > threshold).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((2, 2), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep = []
    for k in range(1, n):
        x, y, w, h, area = stats[k]
        if area < 25 or max(w, h) < 12:
            continue
        sub = labels[y:y + h, x:x + w] == k
        if _is_streak(stats[k], sub):
            continue
        keep.append((x, y, w, h, area))
    if not keep:
        return None
    # the symbol is the largest component and whatever lies close to it (a symbol may have parts)
    keep.sort(key=lambda r: -r[4])
    x, y, w, h, _ = keep[0]
    box = [x, y, x + w, y + h]
    size = max(w, h)
    changed = True
    while changed:
        changed = False
        for (a, b, c, d, _) in keep:
            near = (a < box[2] + 0.6 * size and a + c > box[0] - 0.6 * size
                    and b < box[3] + 0.6 * size and b + d > box[1] - 0.6 * size)
            inside = a >= box[0] and b >= box[1] and a + c <= box[2] and b + d <= box[3]
            if near and not inside:
                box = [min(box[0], a), min(box[1], b), max(box[2], a + c), max(box[3], b + d)]
                size = max(box[2] - box[0], box[3] - box[1])
                changed = True
    return int(box[0]), int(box[1]), int(box[2] - box[0]), int(box[3] - box[1])


def crop(img: np.ndarray, bbox, size: int = INPUT_SIZE) -> np.ndarray:
    """Square crop around `bbox` with a margin, as a (size,size) float32 image in 0..1 (the CNN input)."""
    fg = foreground(img)
    x, y, w, h = bbox
    side = max(w, h) * (1 + 2 * MARGIN) + 4
    cx, cy = x + w / 2, y + h / 2
    M = np.float32([[size / side, 0, size / 2 - cx * size / side], [0, size / side, size / 2 - cy * size / side]])
    out = cv2.warpAffine(fg, M, (size, size), flags=cv2.INTER_AREA, borderValue=0)
    return normalise(out)


def normalise(patch: np.ndarray) -> np.ndarray:
    """Scale a patch so its bright trail reaches 1: exposure-independent input."""
    hi = float(np.percentile(patch, 99.5))
    return np.clip(patch / max(hi, 0.05), 0, 1).astype(np.float32)
