"""The fast trail renderer: long-exposure images of painted symbols, without simulating a video.

A glyph (one of several Hershey fonts, hand-drawn-like wobble and slant, tracking wobble, missing stroke
pieces) is placed in the painting plane (x-z, metres), projected through a random camera (yaw, pitch,
distance, field of view, lens distortion) and drawn straight into a dark composite as a glowing trail,
with residual stars, hot pixels, noise haze, blur and distractor lights (beacon dashes, headlight
streaks, street lights); `none` images hold the clutter only (in training, a tenth of them also the first
strokes of a symbol that are neither a whole symbol nor one straight line: `partial_symbols`). Every image
goes through the same `locate` + `crop` as a real composite, so training sees what the reader will see.

`CONDITIONS` names the ranges; `HELD_OUT` are camera and noise ranges never used in training (for the
benchmark). A conditions dict may also say `"distractors": False`: stars and noise only, no lights (what the
station's composite of one character holds, built from the painting light's own tracks).
"""
from __future__ import annotations

import functools

import cv2
import numpy as np

from painter import glyphs as G

from . import locate as L
from .camera import Camera
from .cnn import CLASSES, NONE

MAX_SIDE = 256
CROP_ASPECT_GAMMA = 0.5  # the crop normalisation the reader is trained with (see `locate.crop`)
GLOW_MAX_FRAC = 0.05  # glow sigma at most this fraction of the letter's pixel height (label-preserving)
FONTS = ("futural", "futural", "futuram", "rowmans", "rowmand", "timesr", "timesi")
TRAIN = {"yaw_deg": (-50, 50), "pitch_deg": (-20, 35), "char_px": (36, 320), "hfov_deg": (35, 95),
         "k1": (-0.3, 0.15), "noise": (0.0, 0.06), "fonts": FONTS, "core_frac": (0.008, 0.15)}
#: how the training set is drawn from TRAIN: with probability 0.6 a camera has every range (angles, field of
#: view, size, lens) drawn from the outer 10 % at one of its ends (yaw: a large angle to either side), so that
#: the ranges' extremes meet often; uniform draws leave the corners of the box nearly empty (`random_camera`'s
#: `edge`; validation is uniform). The outer 20 % until 2026-12-21 (docs/notes/reader.md, "The outer tenth")
EDGE = (0.6, 0.1)
# conditions for the benchmark: camera angles, sizes, lens and noise outside the training ranges (its fonts are
# two of the training fonts, the single-stroke ones a drone paints: letterforms are not held out)
HELD_OUT = {"yaw_deg": (50, 60), "pitch_deg": (35, 42), "char_px": (320, 380), "hfov_deg": (95, 110),
            "k1": (-0.38, -0.3), "noise": (0.06, 0.08), "fonts": ("futural", "rowmans")}
#: of the training set's `none` composites, this fraction shows the first strokes of a symbol that look like no
#: whole symbol (`partial_symbols`): what the station reads at a pen-up inside a character (`Station._peek`). A
#: reader that never saw one read K's stem and upper arm as Y at 0.84 and raised a Y alarm before the K was
#: finished (docs/notes/reader.md, "Half a letter is not a letter")
PARTIAL_NONE = 0.1
#: a prefix whose ink and a whole symbol's each lie this much within 2.5 px of the other (48 px box) is that
#: symbol (R less its leg is a P, Q's loop an O, a stem an I), not half of another one: never drawn as `none`
PARTIAL_ALIKE = 0.8
#: the fonts whose strokes are the strokes a drone paints, one line each (the others double their lines or add
#: serifs, so their first strokes are often the whole letter less a serif)
PARTIAL_FONTS = ("futural", "rowmans")


def _uniform(rng, lo_hi, signed: bool = False, edge: float = 0.0):
    """Uniform in lo_hi (either sign with `signed`); with `edge` > 0, in that fraction of it at one end or the
    other (the edges of the ranges, where their extremes meet, are drawn more often). A signed range is
    symmetric, so its edge is the outer end of its magnitude, to either side: 0 is its middle, not an extreme."""
    lo, hi = lo_hi
    if signed and edge > 0:
        hi = max(abs(lo), abs(hi))
        lo = hi * (1 - edge)
    elif edge > 0:
        w = (hi - lo) * edge
        lo, hi = (lo, lo + w) if rng.random() < 0.5 else (hi - w, hi)
    v = rng.uniform(lo, hi)
    return -v if signed and rng.random() < 0.5 else v


def _wobble(p: np.ndarray, rng, amp: float, n_ctrl: int | None = None) -> np.ndarray:
    """Smooth random displacement along the path (tracking error, hand-drawn variation)."""
    n = len(p)
    k = n_ctrl or max(2, n // 8)
    ctrl = rng.normal(0, amp, (k, p.shape[1]))
    u = np.linspace(0, k - 1, n)
    return p + np.column_stack([np.interp(u, np.arange(k), ctrl[:, j]) for j in range(p.shape[1])])


def _densify(p: np.ndarray, step: float = 0.01) -> np.ndarray:
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    n = max(2, int(s[-1] / step) + 1)
    u = np.linspace(0, s[-1], n)
    return np.column_stack([np.interp(u, s, p[:, j]) for j in range(p.shape[1])])


def _glyph(name: str, font: str) -> G.Glyph:
    """`name` in `font`, or in the default font where that font has no such glyph (heart, arrow)."""
    try:
        return G.glyph(name, font)
    except Exception:
        return G.glyph(name)


def symbol_strokes(name: str, rng, fonts=FONTS) -> list[np.ndarray]:
    """Strokes of `name` in a random font of `fonts` (unit cap height, y up)."""
    return [s.copy() for s in _glyph(name, fonts[int(rng.integers(len(fonts)))]).strokes]


def _ink(strokes, isotropic: bool, n: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """The strokes drawn one pixel wide in an n x n box (the longer side 40 px, or each side stretched to it),
    and every pixel's distance to that ink: (mask (n*n,), distance (n*n,))."""
    pts = np.vstack(strokes)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum(hi - lo, 1e-6)
    scale = np.full(2, 40 / span.max()) if isotropic else 40 / np.maximum(span, 0.15 * span.max())
    img = np.zeros((n, n), np.uint8)
    for st in strokes:
        q = (st - (lo + hi) / 2) * scale * [1, -1] + n / 2
        cv2.polylines(img, [np.round(q * 4).astype(np.int32).reshape(-1, 1, 2)], False, 255, 1, cv2.LINE_8, shift=2)
    return img.ravel() > 0, cv2.distanceTransform(255 - img, cv2.DIST_L2, 3).ravel()


@functools.lru_cache(maxsize=8)
def partial_symbols(fonts: tuple) -> tuple[tuple[str, str, int], ...]:
    """(symbol, font, k) for every first k strokes (k < all) of a symbol in a single-stroke font of `fonts`
    (`PARTIAL_FONTS`) that look like no whole symbol in any of `fonts`: the lesser of the two coverages (the
    prefix's ink within 2.5 px of the symbol's, and the symbol's within 2.5 px of the prefix's), drawn to the
    same box keeping or stretching the aspect, is below `PARTIAL_ALIKE` for every symbol. One straight line
    (a diagonal of an X, the bar of a T) is left out: the crop augmentation turns, shears and squashes an I
    that far (a reader taught such lines as `none` read 18 of 80 held-out I as `none`, against 7). About 2 s,
    once a process."""
    fonts = tuple(sorted(set(fonts)))
    whole = [[_ink(_glyph(sym, f).strokes, iso) for sym in G.SYMBOLS for f in fonts] for iso in (True, False)]
    masks = [np.stack([m for m, _ in w]) for w in whole]
    near = [np.stack([d for _, d in w]) <= 2.5 for w in whole]
    out = []
    for f in (f for f in fonts if f in PARTIAL_FONTS):
        for sym in G.SYMBOLS:
            strokes = _glyph(sym, f).strokes
            for k in range(1, len(strokes)):
                pts = np.vstack(strokes[:k])
                spread = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
                if spread[1] <= 0.05 * spread[0]:  # one straight line: an I or a 1 as training turns them
                    continue
                alike = 0.0
                for j, iso in enumerate((True, False)):
                    m, d = _ink(strokes[:k], iso)
                    mine_near_theirs = near[j][:, m].mean(axis=1)
                    theirs_near_mine = (masks[j] & (d <= 2.5)).sum(axis=1) / np.maximum(masks[j].sum(axis=1), 1)
                    alike = max(alike, float(np.minimum(mine_near_theirs, theirs_near_mine).max()))
                if alike < PARTIAL_ALIKE:
                    out.append((sym, f, k))
    return tuple(out)


def _hand_variation(strokes, rng) -> list[np.ndarray]:
    """Slant, aspect, rotation and a smooth wobble: the same letter as different hands and flights draw it."""
    pts = np.vstack(strokes)
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
    slant = np.tan(np.radians(rng.normal(0, 8)))
    aspect = rng.uniform(0.75, 1.3)
    rot = np.radians(rng.normal(0, 6))
    cr, sr = np.cos(rot), np.sin(rot)
    out = []
    for s in strokes:
        p = _densify(s - centre, 0.02)
        p = _wobble(p, rng, rng.uniform(0.0, 0.02))
        x = (p[:, 0] + slant * p[:, 1]) * aspect
        y = p[:, 1]
        out.append(np.column_stack([cr * x - sr * y, sr * x + cr * y]))
    return out


def random_camera(rng, cond=TRAIN, width: int = 640, height: int = 360) -> tuple[Camera, float]:
    """A camera looking at a 1 m tall symbol centred at (0, 0, 1.5) from a random angle; and the pixel height."""
    # `edge` (p, fraction): with probability p, every camera range is drawn from that fraction at one of its ends
    e = cond["edge"][1] if "edge" in cond and rng.random() < cond["edge"][0] else 0.0
    hfov = _uniform(rng, cond["hfov_deg"], edge=e)
    f = (width / 2) / np.tan(np.radians(hfov) / 2)
    char_px = np.exp(_uniform(rng, np.log(cond["char_px"]), edge=e))
    dist = float(np.clip(f / char_px, 1.5, 80))
    yaw = np.radians(_uniform(rng, cond["yaw_deg"], signed=True, edge=e))  # an edge: a large angle to either side
    pitch = np.radians(_uniform(rng, cond["pitch_deg"], edge=e))
    centre = np.array([0.0, 0.0, 1.5])
    pos = centre + dist * np.array([np.sin(yaw) * np.cos(pitch), -np.cos(yaw) * np.cos(pitch), -np.sin(pitch)])
    # the symbol anywhere in the middle of the frame: lens distortion bends it more off-centre
    look = centre + rng.uniform(-0.25, 0.25, 3) * np.array([width / f * dist, 0, height / f * dist])
    k1 = _uniform(rng, cond["k1"], edge=e)
    cam = Camera(width=width, height=height, hfov_deg=float(hfov), distortion=(k1, k1 * rng.uniform(-0.3, 0.3), 0, 0),
                 position=tuple(pos), look_at=tuple(look))
    return cam, char_px


def _draw_trail(shape, pieces, rng, scale_px: float, zoom: float = 1.0, core_frac=None) -> np.ndarray:
    """A glowing trail along pixel polylines: a saturating core, a Gaussian glow, a random brightness.

    The core is 0.8-3 % of the letter's height wide, plus up to 2 px; with `core_frac` (lo, hi), a
    log-uniform fraction in that range instead (a bold trail: a near camera, a large LED, bloom)."""
    layer = np.zeros(shape, np.float32)
    frac = rng.uniform(0.008, 0.03) if core_frac is None else np.exp(rng.uniform(*np.log(core_frac)))
    core = max(1, int(round(frac * scale_px + rng.uniform(0, 2) * zoom)))
    for q in pieces:
        if len(q) >= 2:
            cv2.polylines(layer, [np.round(q * 4).astype(np.int32).reshape(-1, 1, 2)], False, 1.0, core,
                          cv2.LINE_AA, shift=2)
    # the glow stays narrower than the strokes are apart, so a far letter is blurred but still that letter
    sigma = max(0.6, min(rng.uniform(1.0, 5.0) * zoom, GLOW_MAX_FRAC * scale_px))
    glow = cv2.GaussianBlur(layer, (0, 0), sigma) * rng.uniform(1.0, 2.5)
    bright = np.exp(rng.uniform(np.log(0.25), np.log(3.0)))
    return np.clip(np.maximum(layer, glow) * bright, 0, 1)


def _pieces(q: np.ndarray, rng) -> list[np.ndarray]:
    """Split a projected stroke where the LED dropped out or the trail was hidden (missing pieces, dashes)."""
    if len(q) < 12:
        return [q]
    if rng.random() < 0.1:  # short-shutter dashes: the LED drawn only part of each frame
        step = int(rng.integers(3, 7))
        return [q[i:i + step - 1] for i in range(0, len(q), step)]
    if rng.random() < 0.15:  # a missing piece
        a = int(rng.integers(0, len(q) - 6))
        b = a + int(rng.integers(2, max(3, len(q) // 6)))
        return [q[:a + 1], q[b:]]
    return [q]


def _clutter(img: np.ndarray, rng, streaks: bool = True) -> None:
    """Residual stars and hot pixels, noise haze, beacon dashes, headlight streaks, street lights, a car's
    two lamps."""
    h, w = img.shape[:2]
    n_stars = int(rng.integers(0, 40))
    ys, xs = rng.integers(0, h, n_stars), rng.integers(0, w, n_stars)
    img[ys, xs] = np.maximum(img[ys, xs], rng.uniform(0.1, 1.0, n_stars)).astype(np.float32)
    if not streaks:
        return
    for _ in range(int(rng.integers(0, 3))):
        kind = rng.integers(4)
        a = rng.uniform(-0.2, 1.2, 2) * [w, h]
        b = a + rng.normal(0, 1, 2) * [w, h * 0.3]
        v = float(rng.uniform(0.3, 1))
        if kind == 0:  # beacon: a dashed line of glowing dots
            for q in np.linspace(0, 1, int(rng.integers(3, 14))):
                c = a + (b - a) * q
                cv2.circle(img, (int(c[0]), int(c[1])), int(rng.integers(1, 4)), v, -1, cv2.LINE_AA)
        elif kind == 1:  # headlights: one or two long straight lines
            th = int(rng.integers(1, 5))
            for dy in ((0,) if rng.random() < 0.5 else (0, int(rng.integers(4, 12)))):
                cv2.line(img, (int(a[0]), int(a[1] + dy)), (int(b[0]), int(b[1] + dy)), v, th, cv2.LINE_AA)
        elif kind == 2:  # a flickering street light: a fixed blob
            cv2.circle(img, (int(a[0]) % w, int(a[1]) % h), int(rng.integers(2, 7)), v, -1, cv2.LINE_AA)
        else:  # a car's two lamps seen head-on or barely moving: two blobs side by side, each a short smear
            # as it drives (the station took such a pair for the painting and it was read as N, an ICAO sign)
            r = rng.uniform(1.5, 7)
            gap = rng.uniform(2.5, 6) * r * np.array([1, rng.normal(0, 0.15)])
            smear = rng.normal(0, 1, 2) * rng.uniform(0, 4) * r
            c = np.array([a[0] % w, a[1] % h])
            for p in (c - gap / 2, c + gap / 2):
                cv2.line(img, (int(p[0]), int(p[1])), (int(p[0] + smear[0]), int(p[1] + smear[1])), v,
                         int(max(1, 2 * r)), cv2.LINE_AA)


def render_composite(name: str | None, rng, cond=TRAIN, with_box: bool = False, first: int | None = None,
                     font: str | None = None):
    """A float32 (H, W) long exposure (0..1) of symbol `name` (None = clutter only) seen by a random camera;
    with `with_box`, also the trail's true [x, y, w, h] (None for clutter only). With `first` (and `font`),
    only the symbol's first `first` strokes in that font are painted.

    Only a window around the symbol is rendered (its pixel scale is the real one). A camera that sees none
    of the symbol (all of it behind the lens's valid radius) is drawn again."""
    while True:
        out = _render_once(name, rng, cond, first, font)
        if out is not None:
            img, box = out
            return (img, box) if with_box else img


def _render_once(name: str | None, rng, cond, first: int | None = None, font: str | None = None):
    """`render_composite` through one random camera: (image, box), or None if the camera saw none of it."""
    cam, char_px = random_camera(rng, cond)
    side = int(min(max(char_px * rng.uniform(1.6, 2.6), 64), 900))
    zoom = min(1.0, MAX_SIDE / side)  # big symbols are drawn at a reduced scale: the crop shrinks them anyway
    side = int(side * zoom)
    img = np.full((side, side), rng.uniform(0.0, 0.08), np.float32)
    if name is not None:
        if first is None:
            glyph = symbol_strokes(name, rng, cond["fonts"])
        else:
            glyph = list(_glyph(name, font).strokes[:first])
        strokes = _hand_variation(glyph, rng)
        pieces = []
        wob = rng.uniform(0.0, 0.03)  # tracking error in metres
        for s in strokes:
            p3 = np.column_stack([s[:, 0], np.zeros(len(s)), s[:, 1] + 1.5])
            p3 = _wobble(_densify(p3, 0.01), rng, wob, n_ctrl=max(2, len(s) // 4))
            uv, front = cam.project(p3)
            pieces.extend(_pieces(uv[front], rng))
        if not any(len(p) for p in pieces):
            return None
        allp = np.vstack([p for p in pieces if len(p)])
        c = (allp.min(axis=0) + allp.max(axis=0)) / 2
        off = rng.uniform(-0.08, 0.08, 2) * side
        pieces = [(p - c) * zoom + side / 2 + off for p in pieces]
        allp = np.clip(np.vstack([p for p in pieces if len(p)]), 0, side - 1)
        pad = 0.05 * (allp.max(axis=0) - allp.min(axis=0)).max() + 2  # the core and some glow
        lo, hi = np.maximum(allp.min(axis=0) - pad, 0), np.minimum(allp.max(axis=0) + pad, side - 1)
        box = (int(lo[0]), int(lo[1]), int(max(1, hi[0] - lo[0])), int(max(1, hi[1] - lo[1])))
        img = np.maximum(img, _draw_trail(img.shape, pieces, rng, char_px * zoom, zoom, cond.get("core_frac")))
    else:
        box = None
    _clutter(img, rng, streaks=cond.get("distractors", True))
    noise = _uniform(rng, cond["noise"])
    haze = np.abs(rng.standard_normal(img.shape, dtype=np.float32)) * np.float32(noise)
    if rng.random() < 0.5:
        haze = cv2.GaussianBlur(haze, (0, 0), 0.8) * 2
    img = img + haze
    if rng.random() < 0.5:  # codec and focus blur
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.4, 1.5))
    return np.clip(img, 0, 1), box


def _iou(a, b) -> float:
    ax1, ay1, bx1, by1 = a[0] + a[2], a[1] + a[3], b[0] + b[2], b[1] + b[3]
    iw, ih = max(0, min(ax1, bx1) - max(a[0], b[0])), max(0, min(ay1, by1) - max(a[1], b[1]))
    inter = iw * ih
    return inter / max(1, a[2] * a[3] + b[2] * b[3] - inter)


def sample(label: str, rng, cond=TRAIN, true_box: bool = False, aspect_gamma: float = CROP_ASPECT_GAMMA,
           partial_none: float = 0.0) -> np.ndarray:
    """One CNN input (64x64) for `label`, through the real locate + crop.

    With `true_box` (training), a symbol that locate missed or mixed up with clutter (box overlap < 0.5)
    is cropped at its true box instead: the label then matches what the crop shows. With `partial_none`
    (training), that fraction of `none` samples paint the first strokes of a symbol (`partial_symbols`)."""
    if label == NONE and partial_none > 0 and rng.random() < partial_none:
        opts = partial_symbols(tuple(cond["fonts"]))
        name, font, first = opts[int(rng.integers(len(opts)))]
        img, box = render_composite(name, rng, cond, with_box=True, first=first, font=font)
    else:
        img, box = render_composite(None if label == NONE else label, rng, cond, with_box=True)
    u8 = (img * 255).astype(np.uint8)
    bbox = L.locate(u8)
    s = u8.shape[0]
    if label != NONE and true_box and (bbox is None or _iou(bbox, box) < 0.5):
        bbox = box
    elif bbox is None:
        if label != NONE:  # the trail was too faint to find: use the middle of the window
            bbox = (s // 4, s // 4, s // 2, s // 2)
        else:
            x, y = rng.integers(0, s // 2, 2)
            bbox = (int(x), int(y), s // 2, s // 2)
    return L.crop(u8, bbox, aspect_gamma=aspect_gamma)


CHUNK_PER_CLASS = 4  # samples of every class per rendering task


def render_chunk(spec: dict) -> dict:
    """One seeded rendering task: samples `start` .. `start + n - 1` of a dataset (sample i is of class
    `classes[i % len(classes)]`), every random draw from `np.random.default_rng([seed, index])`.

    A module-level function of its spec alone, so any executor (a local pool, Ray) renders the same
    samples, bit for bit. Returns {"index", "start", "X": (n, 64, 64) float32, "y": (n,) int64}."""
    classes, cond = tuple(spec["classes"]), spec.get("cond", TRAIN)
    rng = np.random.default_rng([int(spec["seed"]), int(spec["index"])])
    n, start = int(spec["n"]), int(spec["start"])
    X = np.empty((n, L.INPUT_SIZE, L.INPUT_SIZE), np.float32)
    y = (np.arange(start, start + n) % len(classes)).astype(np.int64)
    for j in range(n):
        X[j] = sample(classes[y[j]], rng, cond, true_box=bool(spec.get("true_box", False)),
                      aspect_gamma=float(spec.get("aspect_gamma", CROP_ASPECT_GAMMA)),
                      partial_none=float(spec.get("partial_none", 0.0)))
    return {"index": spec["index"], "start": start, "X": X, "y": y}


def chunk_specs(n_per_class: int, seed: int = 0, classes=CLASSES, cond=TRAIN,
                per_class: int = CHUNK_PER_CLASS, true_box: bool = False,
                aspect_gamma: float = CROP_ASPECT_GAMMA, partial_none: float = 0.0) -> list[dict]:
    """The rendering tasks of a dataset of `n_per_class` samples of every class, in order."""
    from painter.executor import chunks

    return chunks(n_per_class * len(classes), per_class * len(classes), seed,
                  classes=list(classes), cond={k: tuple(v) for k, v in cond.items()}, true_box=true_box,
                  aspect_gamma=float(aspect_gamma), partial_none=float(partial_none))


def make_dataset(n_per_class: int, seed: int = 0, classes=CLASSES, progress: bool = False, cond=TRAIN,
                 executor=None, per_class: int = CHUNK_PER_CLASS, true_box: bool = False,
                 aspect_gamma: float = CROP_ASPECT_GAMMA):
    """(X, y): n_per_class samples of every class, reproducible from `seed`, rendered as `render_chunk`
    tasks on `executor` (a `painter.executor.Executor`; default: here, one task after another).

    The same arrays whatever executor and however many workers rendered them. `true_box`: see `sample`;
    `aspect_gamma`: the crop normalisation (`locate.crop`), the reader's own when it is scored."""
    from painter.executor import Executor

    specs = chunk_specs(n_per_class, seed, classes, cond, per_class, true_box, aspect_gamma)
    total = n_per_class * len(classes)
    X = np.empty((total, L.INPUT_SIZE, L.INPUT_SIZE), np.float32)
    y = np.empty(total, np.int64)
    ex = executor if executor is not None else Executor("local", 1, progress=progress)
    try:
        for part in ex.imap(render_chunk, specs, desc="render trails", failures="raise"):
            X[part["start"]:part["start"] + len(part["y"])] = part["X"]
            y[part["start"]:part["start"] + len(part["y"])] = part["y"]
    finally:
        if executor is None:
            ex.close()
    return X, y
