"""Find the painted trail in a long-exposure composite and normalise it to the CNN's input.

The trail is bright, thick with glow and connected; clutter is stars and hot pixels (isolated points),
street lights and beacon flashes (small compact blobs) and straight streaks (a beacon or headlights
crossing the frame). We subtract a smooth background, cut each piece of light at a fraction of its own
peak (a faint trail beside a bright lamp survives), join nearby pieces (a dashed or broken trail), drop
points, compact far blobs and long straight streaks, take the heaviest piece (a round lamp, one filled
smear and a straight line weigh less than a trail, a car's two lamps least of all) with the curved pieces
near it and the pieces that overlap it (less a car's two lamps, and a streak that runs past it or only ends
on it), and crop that with a margin.
"""
from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

INPUT_SIZE = 64
MARGIN = 0.12
ASPECT_STRETCH_MAX = 3.0  # the most a crop widens the narrow side of a box
SMOOTH_SIGMA = 1.5  # px, the blur before thresholding
NOISE_K = 6.0  # the threshold is at least this many noise spreads above the median
STREAK_MIN_FRAC = 0.5  # a straight line this long (of the frame's side) that reaches an edge is a passing light
PEAK_FRACTION = 0.25  # ... and this fraction of the brightest light (a trail's faint parts are kept)
SEED_K = 2.0  # ... a piece of light must somewhere be this many times brighter than the haze threshold
BLOB_FILL = 0.6  # a piece of light that fills this much of its box, and is about as wide as tall, is a lamp
BLOB_WEIGHT, STRAIGHT_WEIGHT = 0.25, 0.35  # how much a lamp's, a straight line's light counts for the seed
STRAIGHT_ASPECT = 4.5  # a piece this many times longer than wide is a straight line (a lamp's smear is shorter)
JOIN_PEAK = 0.35  # a piece near the symbol joins it only if at least this fraction of its brightness
PAIR_SOLID, PAIR_ALIKE, PAIR_GAP = 0.85, 0.6, 4.0  # a car's two lamps: filled convex twins, side by side
PAIR_WEIGHT = 0.05  # ... and how much their light counts for the seed (they are never the painting)
PASS_RATIO = 1.5  # a straight piece this many times the symbol's size, past its box at both ends, passed it by
STREAK_INSIDE = 0.4  # ... one longer than the symbol joins it only with this much of its length in its box
BG_SHRINK, BG_CELLS, BG_OPEN = 8, 120, 5  # the background: shrunk 8x (or to ~120 cells a side), opened 5x5


def foreground(img: np.ndarray) -> np.ndarray:
    """Grayscale light above a smooth local background (float32, 0..1).

    The background is the image shrunk `BG_SHRINK` times (more for a large image: its side over
    `BG_CELLS`), opened (any light narrower than `BG_OPEN` shrunk pixels is taken out of it) and
    median-filtered. Without the opening, a bold trail (a near camera, a large LED, bloom) filled the median's
    window and was subtracted from itself: an 18 px stroke kept a third of its light in its middle, and the
    reader saw the letter's outline (docs/notes/reader.md, "Bold trails")."""
    gray = img if img.ndim == 2 else img.max(axis=2)
    gray = gray.astype(np.float32) / 255.0 if gray.dtype == np.uint8 else gray.astype(np.float32)
    h, w = gray.shape
    if min(h, w) < 24:
        return gray
    f = max(BG_SHRINK, max(h, w) // BG_CELLS)
    small = cv2.resize(gray, (max(3, w // f), max(3, h // f)), interpolation=cv2.INTER_AREA)
    small = cv2.morphologyEx((np.clip(small, 0, 1) * 255).astype(np.uint8), cv2.MORPH_OPEN,
                             np.ones((BG_OPEN, BG_OPEN), np.uint8))
    med = cv2.medianBlur(small, 5).astype(np.float32) / 255.0
    bg = cv2.resize(med, (w, h), interpolation=cv2.INTER_LINEAR)
    return np.clip(gray - bg, 0, 1)


def _long_axis(pts: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """The centre, long side, short side (at least 1 px) and long axis angle (deg) of the smallest rotated box
    around `pts`."""
    (cx, cy), (a, b), t = cv2.minAreaRect(pts)
    return np.array([cx, cy]), float(max(a, b)), float(max(1.0, min(a, b))), t + (0.0 if a >= b else 90.0)


def _straightness(comp_mask: np.ndarray) -> tuple[bool, float, np.ndarray]:
    """Whether a component is a long narrow bar (a line, or the parallel lines of headlights), its length and
    its two ends (in the component's pixels)."""
    pts = cv2.findNonZero(comp_mask.astype(np.uint8))
    if pts is None or len(pts) < 20:
        return False, 0.0, np.zeros((2, 2))
    centre, length, width, angle = _long_axis(pts)
    half = 0.5 * length * np.array([np.cos(np.deg2rad(angle)), np.sin(np.deg2rad(angle))])
    return bool(length >= STRAIGHT_ASPECT * width), length, np.array([centre - half, centre + half])


def _erase_streaks(mask: np.ndarray) -> None:
    """Black out, in place, long straight lines that reach the frame's edge: a light that crossed the frame
    (beacon, headlights), also where it crosses the painted trail and would join it."""
    H, W = mask.shape
    min_len = STREAK_MIN_FRAC * max(H, W)
    lines = cv2.HoughLinesP(mask, 1, np.pi / 360, int(0.5 * min_len), minLineLength=min_len, maxLineGap=3)
    if lines is None:
        return
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 3)
    for x1, y1, x2, y2 in lines.reshape(-1, 4):
        if not any(x <= 2 or x >= W - 3 for x in (x1, x2)) and not any(y <= 2 or y >= H - 3 for y in (y1, y2)):
            continue
        n = int(max(abs(x2 - x1), abs(y2 - y1))) + 1
        xs, ys = np.linspace(x1, x2, n).round().astype(int), np.linspace(y1, y2, n).round().astype(int)
        # the line's half width (an all-lit frame has no dark pixel to measure from: the frame's size)
        half = float(np.median(np.minimum(dist[ys, xs], max(H, W))))
        cv2.line(mask, (int(x1), int(y1)), (int(x2), int(y2)), 0, thickness=int(2 * half + 3))


def _adaptive_mask(sm: np.ndarray) -> np.ndarray:
    """Light above the haze, each connected piece cut at a fraction of its own peak: a faint trail is kept
    beside a bright lamp or streak, and a bright trail's glow does not join its strokes."""
    sub = sm[::2, ::2]
    med = float(np.median(sub))
    sigma = 1.4826 * float(np.median(np.abs(sub - med)))  # the haze's spread, robust to the trail
    floor = min(max(0.03, med + NOISE_K * sigma), 0.25)
    low = (sm > floor).astype(np.uint8)
    n, labels = cv2.connectedComponents(low, connectivity=8)
    if n <= 1:
        return low
    lit = low > 0
    peak = np.zeros(n, np.float32)
    np.maximum.at(peak, labels[lit], sm[lit])  # each piece's brightest point
    cut = np.maximum(floor, np.minimum(PEAK_FRACTION * peak, 0.25))
    cut[peak < SEED_K * floor] = np.inf  # a piece that never stands clearly above the haze is haze
    cut[0] = np.inf
    return (sm > cut[labels]).astype(np.uint8)


class Piece(NamedTuple):
    """A piece of light that may be (part of) the trail."""
    x: int
    y: int
    w: int
    h: int
    lit: int  # its lit pixels
    straight: bool  # a long narrow bar
    ends: np.ndarray  # the two ends of its long axis, in image pixels
    lamp: bool  # a filled round blob, or a car's two lamps
    pair: bool  # a car's two lamps
    peak: float  # its brightest point
    weight: float  # how much it counts for the choice of the symbol's first piece


def _blobs(piece: np.ndarray, x0: int, y0: int) -> list[tuple] | None:
    """The filled convex blobs a piece of light is made of, as (centre, long side, short side, angle in deg,
    area) in image pixels; None when any part of it is not one (a stroke's corner, a curve, a long bar)."""
    n, lab, st, _ = cv2.connectedComponentsWithStats(piece.astype(np.uint8), connectivity=8)
    if not 2 <= n <= 3:
        return None
    out = []
    for k in range(1, n):
        pts = cv2.findNonZero((lab == k).astype(np.uint8))
        area = float(st[k, cv2.CC_STAT_AREA])
        centre, long, short, angle = _long_axis(pts)
        solid = area >= PAIR_SOLID * max(1.0, cv2.contourArea(cv2.convexHull(pts)))
        if area < 6 or not solid or long >= STRAIGHT_ASPECT * short:
            return None
        out.append((centre + (x0, y0), long, short, angle, area))
    return out


def _twins(p: tuple, q: tuple) -> bool:
    """Whether two blobs are a car's two lamps: about the same size and shape (each round, or the same short
    smear as the car drives), side by side rather than end to end (a dashed stroke's dashes lie on one line)."""
    (c0, l0, s0, t0, a0), (c1, l1, s1, t1, a1) = p, q
    if min(a0, a1) < PAIR_ALIKE * max(a0, a1) or not 0.7 < l0 / l1 < 1.4:
        return False
    if l0 < 1.5 * s0 and l1 < 1.5 * s1:  # round lamps: side by side in any direction
        return True
    if abs((t0 - t1 + 90) % 180 - 90) > 15:  # two smears of one car point the same way
        return False
    gap = np.subtract(c1, c0)
    axis = np.deg2rad(t0)
    along = abs(gap[0] * np.cos(axis) + gap[1] * np.sin(axis)) / max(1e-6, float(np.hypot(*gap)))
    return bool(along < 0.94)


def _lamp_pairs(blobs: list) -> list[tuple[int, ...]]:
    """The pieces that are a car's two lamps: one piece of two twin blobs, or two pieces of one blob each that
    are twins at most `PAIR_GAP` of their width apart (centre to centre)."""
    pairs = [(i,) for i, b in enumerate(blobs) if b is not None and len(b) == 2 and _twins(*b)]
    single = [i for i, b in enumerate(blobs) if b is not None and len(b) == 1]
    taken = set()
    for j, i in enumerate(single):
        for k in single[j + 1:]:
            p, q = blobs[i][0], blobs[k][0]
            if (i not in taken and k not in taken and _twins(p, q)
                    and np.hypot(*np.subtract(p[0], q[0])) <= PAIR_GAP * max(p[2], q[2])):
                pairs.append((i, k))
                taken |= {i, k}
    return pairs


def _pieces(fg: np.ndarray) -> list[Piece]:
    """The pieces of light that may be the trail, heaviest first.

    Stars and specks are dropped, and straight lines that crossed the frame; a lamp (a filled round blob),
    a filled convex smear and a straight line keep only part of their weight for the choice of the symbol's
    first piece, and a car's two lamps (`_lamp_pairs`) are one piece that weighs `PAIR_WEIGHT` of its light."""
    # thresholded after a light blur: a thin faint trail survives it, the noise haze averages out
    sm = cv2.GaussianBlur(fg, (0, 0), SMOOTH_SIGMA)
    mask = _adaptive_mask(sm)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((2, 2), np.uint8))
    _erase_streaks(mask)
    joined = cv2.dilate(mask, np.ones((5, 5), np.uint8))  # a dashed or broken trail is one piece
    n, labels, stats, _ = cv2.connectedComponentsWithStats(joined, connectivity=8)
    H, W = fg.shape
    keep, blobs = [], []
    for k in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[k])
        piece = mask[y:y + h, x:x + w] & (labels[y:y + h, x:x + w] == k)
        lit = int(np.count_nonzero(piece))
        if lit < 20 or max(w, h) < 14:  # stars, hot pixels, specks
            continue
        border = x <= 1 or y <= 1 or x + w >= W - 1 or y + h >= H - 1
        straight, length, ends = _straightness(piece)
        if straight and (border or length > 0.7 * max(H, W)):  # a light that crossed the frame
            continue
        # a lamp or flash: round and filled (the box less the 2 px the dilation added on every side)
        lamp = bool(lit > BLOB_FILL * max(1, w - 4) * max(1, h - 4) and max(w, h) < 2 * min(w, h))
        peak = float(sm[y:y + h, x:x + w][piece > 0].max())
        blob = None if straight else _blobs(piece, x, y)
        blobs.append(blob)
        # one filled blob (a lamp, or one lamp's smear; a bold painted I is longer) weighs as a lamp, but a
        # stroke of a broken trail is such a blob too, so it may still join the symbol
        smear = blob is not None and len(blob) == 1
        weight = lit * (BLOB_WEIGHT if lamp or smear else STRAIGHT_WEIGHT if straight else 1.0)
        keep.append(Piece(x, y, w, h, lit, straight, ends + (x, y), lamp, False, peak, weight))
    for group in _lamp_pairs(blobs):  # a car's two lamps are one piece, and weigh least of all
        rows = [keep[i] for i in group]
        x0, y0 = min(r.x for r in rows), min(r.y for r in rows)
        x1, y1 = max(r.x + r.w for r in rows), max(r.y + r.h for r in rows)
        lit = sum(r.lit for r in rows)
        keep[group[0]] = Piece(x0, y0, x1 - x0, y1 - y0, lit, False, rows[0].ends, True, True,
                               max(r.peak for r in rows), lit * PAIR_WEIGHT)
        for i in group[1:]:
            keep[i] = None
    return sorted((r for r in keep if r is not None), key=lambda r: -r.weight)


def _passes(ends: np.ndarray, length: float, box, size: float) -> bool:
    """Whether a straight piece of light runs past the symbol's box at both ends and is `PASS_RATIO` times as
    long as the symbol: a light that passed across it (a broken-off stroke of the symbol has an end in it)."""
    m = 0.25 * size
    outside = [not (box[0] - m <= x <= box[2] + m and box[1] - m <= y <= box[3] + m) for x, y in ends]
    return bool(all(outside) and length > PASS_RATIO * size)


def _inside(ends: np.ndarray, box) -> float:
    """The fraction of the segment between `ends` that lies inside `box` ([x0, y0, x1, y1])."""
    t = np.linspace(0, 1, 41)[:, None]
    p = ends[0] + t * (ends[1] - ends[0])
    return float(np.mean((p[:, 0] >= box[0]) & (p[:, 0] <= box[2]) & (p[:, 1] >= box[1]) & (p[:, 1] <= box[3])))


def _joins_by_overlap(p: Piece, box, size: float) -> bool:
    """Whether a piece whose box overlaps the symbol's is part of it. A car's two lamps never are; a straight
    piece is unless it runs past the symbol at both ends (`_passes`), or is longer than the symbol and lies
    mostly outside its box (a streak that ends on it; a broken-off upright of a P lies half along its bowl)."""
    if p.pair:
        return False
    if not p.straight:
        return True
    length = float(np.hypot(*(p.ends[1] - p.ends[0])))
    return not _passes(p.ends, length, box, size) and (length <= size or _inside(p.ends, box) >= STREAK_INSIDE)


def _grow(keep: list[Piece], shape) -> tuple[int, int, int, int]:
    """The box of the heaviest piece grown by the pieces that overlap it (`_joins_by_overlap`) and the curved
    ones close to it that are neither small nor lamps nor much fainter (a broken trail; a straight piece
    nearby may be a passing light, a faint one a distractor's glow)."""
    seed = keep[0]
    box = [seed.x, seed.y, seed.x + seed.w, seed.y + seed.h]
    size = max(seed.w, seed.h)
    changed = True
    while changed:
        changed = False
        for p in keep:
            a, b, c, d = p.x, p.y, p.w, p.h
            inside = a >= box[0] and b >= box[1] and a + c <= box[2] and b + d <= box[3]
            if inside:
                continue
            overlap = a < box[2] and a + c > box[0] and b < box[3] and b + d > box[1]
            near = (a < box[2] + 0.5 * size and a + c > box[0] - 0.5 * size
                    and b < box[3] + 0.5 * size and b + d > box[1] - 0.5 * size)
            compact = max(c, d) < 0.3 * size
            alike = not (compact or p.straight or p.lamp) and p.peak >= JOIN_PEAK * seed.peak
            if (overlap and _joins_by_overlap(p, box, size)) or (near and alike):
                box = [min(box[0], a), min(box[1], b), max(box[2], a + c), max(box[3], b + d)]
                size = max(box[2] - box[0], box[3] - box[1])
                changed = True
    # the dilation grew every piece by 2 px
    H, W = shape
    x0, y0 = max(0, box[0] + 2), max(0, box[1] + 2)
    x1, y1 = min(W, box[2] - 2), min(H, box[3] - 2)
    return int(x0), int(y0), int(max(1, x1 - x0)), int(max(1, y1 - y0))


def locate(img: np.ndarray, fg: np.ndarray | None = None) -> tuple[int, int, int, int] | None:
    """Bounding box [x, y, w, h] of the painted trail, or None when nothing is painted."""
    fg = foreground(img) if fg is None else fg
    keep = _pieces(fg)
    return _grow(keep, fg.shape) if keep else None


def crop(img: np.ndarray, bbox, size: int = INPUT_SIZE, fg: np.ndarray | None = None,
         aspect_gamma: float = 0.0) -> np.ndarray:
    """Crop around `bbox` with a margin, as a (size,size) float32 image in 0..1 (the CNN input).

    `aspect_gamma` 0 keeps the box's aspect (a square crop); g > 0 widens its narrow side by
    (long / short) ** g (at most `ASPECT_STRETCH_MAX`): narrow stays narrower, but a letter foreshortened
    by an oblique camera lands nearer the upright letter (perspective normalisation, part way)."""
    fg = foreground(img) if fg is None else fg
    x, y, w, h = bbox
    side = max(w, h) * (1 + 2 * MARGIN) + 4
    cx, cy = x + w / 2, y + h / 2
    s = size / side
    stretch = min(ASPECT_STRETCH_MAX, (max(w, h) / max(1, min(w, h))) ** aspect_gamma)
    sx, sy = (s * stretch, s) if w < h else (s, s * stretch)
    M = np.float32([[sx, 0, size / 2 - cx * sx], [0, sy, size / 2 - cy * sy]])
    if min(sx, sy) < 0.5:  # shrink in two steps so thin trails are averaged, not skipped
        half = cv2.resize(fg, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        M = np.float32([[2 * sx, 0, M[0, 2]], [0, 2 * sy, M[1, 2]]])
        fg = half
    out = cv2.warpAffine(fg, M, (size, size), flags=cv2.INTER_AREA, borderValue=0)
    return normalise(out)


def normalise(patch: np.ndarray) -> np.ndarray:
    """Scale a patch so its bright trail reaches 1: exposure-independent input."""
    hi = float(np.percentile(patch, 99.5))
    return np.clip(patch / max(hi, 0.05), 0, 1).astype(np.float32)
