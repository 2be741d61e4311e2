"""The glyph library: every letter, digit and distress sign as strokes in a unit box, in drawing order.

Letters and digits come from the Hershey stroke fonts (the `Hershey-Fonts` package, `futural` by default);
the heart and the ICAO arrow are drawn here. A glyph's strokes are (K,2) arrays, x to the right, y up,
the cap height spanning y = 0..1; strokes are ordered and oriented the way a person draws them
(top-left first, then the nearest next stroke), so pen-up travel is short.
"""
from __future__ import annotations

import functools
import itertools
import string
from dataclasses import dataclass

import numpy as np

from .errors import InputError

DEFAULT_FONT = "futural"
LETTERS = tuple(string.ascii_uppercase)
DIGITS = tuple(string.digits)
SIGNS = ("heart", "arrow")
WORDS = ("SOS",)
#: The symbols a painted character can be (what the gesture model and the reader know).
SYMBOLS = LETTERS + DIGITS + SIGNS

#: ICAO ground-to-air visual signals (Annex 12) and other distress meanings.
MEANINGS = {
    "V": "require assistance",
    "X": "require medical assistance",
    "N": "no",
    "Y": "yes",
    "arrow": "proceeding in this direction",
    "SOS": "distress",
    "heart": "we are alive",
}
ICAO_SIGNS = ("V", "X", "N", "Y", "arrow")


@dataclass(frozen=True)
class Glyph:
    """A symbol and its strokes: list of (K,2) float arrays in a unit box, x right, y up, drawing order."""

    name: str
    strokes: tuple
    meaning: str | None = None

    @property
    def width(self) -> float:
        return float(max(s[:, 0].max() for s in self.strokes)) if self.strokes else 0.0

    def pen_up_length(self) -> float:
        """Total straight-line travel between the end of a stroke and the start of the next."""
        return float(sum(np.linalg.norm(b[0] - a[-1]) for a, b in zip(self.strokes, self.strokes[1:])))

    def to_json(self) -> dict:
        return {"name": self.name, "meaning": self.meaning, "strokes": [s.tolist() for s in self.strokes]}

    @classmethod
    def from_json(cls, d: dict) -> "Glyph":
        return cls(name=d["name"], meaning=d.get("meaning"),
                   strokes=tuple(np.asarray(s, dtype=float).reshape(-1, 2) for s in d["strokes"]))


JOIN_TOL = 0.03  # unit-box distance under which two stroke ends count as one point


def _turn(a: np.ndarray, b: np.ndarray) -> float:
    """Turning angle (rad) where polyline `a` continues into polyline `b` (a[-1] ~ b[0])."""
    u, w = a[-1] - a[-2], b[1] - b[0]
    c = np.dot(u, w) / max(np.linalg.norm(u) * np.linalg.norm(w), 1e-12)
    return float(np.arccos(np.clip(c, -1, 1)))


def _closed(s: np.ndarray) -> bool:
    return len(s) > 3 and np.linalg.norm(s[0] - s[-1]) < JOIN_TOL


def _merge_continuations(strokes: list[np.ndarray]) -> list[tuple[np.ndarray, int, bool]]:
    """Join strokes whose ends meet, in either direction, the smoothest continuation first (as a pen goes on).

    Returns (points, rank, forward, straight): rank is the font's index of the earliest stroke in the chain,
    forward whether that stroke runs the font's way, straight whether the chain is all straight strokes.
    """
    chains = [(s, k, True, len(s) == 2) for k, s in enumerate(strokes) if len(s) >= 2]
    while True:
        best = None
        for i, (a, ra_, fa, sa) in enumerate(chains):
            for j, (b, rb_, fb, sb) in enumerate(chains):
                if j <= i or _closed(a) or _closed(b):
                    continue
                for rev_a in (False, True):
                    for rev_b in (False, True):
                        pa, pb = (a[::-1] if rev_a else a), (b[::-1] if rev_b else b)
                        if np.linalg.norm(pa[-1] - pb[0]) < JOIN_TOL:
                            turn = _turn(pa, pb)
                            if best is None or turn < best[0] - 1e-9:
                                fwd = (fa != rev_a) if ra_ < rb_ else (fb != rev_b)
                                best = (turn, i, j, (np.vstack([pa, pb[1:]]), min(ra_, rb_), fwd, sa and sb))
        if best is None:
            return chains
        _, i, j, joined = best
        chains = [c for k, c in enumerate(chains) if k not in (i, j)] + [joined]


def _order_strokes(strokes: list[np.ndarray]) -> list[np.ndarray]:
    """Merge continuing strokes, then choose the order, direction and (for closed loops) start point with the
    least pen-up travel. Ties go to the way people write: the font's direction, except that a chain of
    joined straight strokes (M, N, W) starts at its left end, preferably the top; and the font's order."""
    chains = _merge_continuations(strokes)
    if not chains:
        return []
    if len(chains) > 5:  # many strokes (bold fonts, words): from the font's first, always the nearest next
        rest = sorted(chains, key=lambda c: c[1])
        out = [rest.pop(0)[0]]
        while rest:
            end = out[-1][-1]
            k, rev = min(((k, r) for k in range(len(rest)) for r in (False, True) if not (r and _closed(rest[k][0]))),
                         key=lambda kr: np.linalg.norm(rest[kr[0]][0][-1 if kr[1] else 0] - end))
            s = rest.pop(k)[0]
            out.append(s[::-1].copy() if rev else s)
        return out
    best = None
    for perm in itertools.permutations(range(len(chains))):
        inversions = sum(chains[a][1] > chains[b][1] for x, a in enumerate(perm) for b in perm[x + 1:])
        for flips in itertools.product((False, True), repeat=len(chains)):
            if any(f and _closed(chains[k][0]) for k, f in zip(perm, flips)):
                continue  # a loop keeps the font's direction; where it starts is chosen below
            seq = [chains[k][0][::-1] if f else chains[k][0] for k, f in zip(perm, flips)]
            manner = sum(0.3 * s[0, 0] + 0.1 * (1 - s[0, 1]) if chains[k][3] and len(s) > 2
                         else 0.3 * (chains[k][2] == f) for k, f, s in zip(perm, flips, seq))
            seq = [_rotate_loop(s, seq[n - 1][-1] if n else None, seq[n + 1] if n + 1 < len(seq) else None)
                   if _closed(s) else s for n, s in enumerate(seq)]
            cost = (sum(np.linalg.norm(b[0] - a[-1]) for a, b in zip(seq, seq[1:]))
                    + manner + 0.05 * inversions)
            if best is None or cost < best[0] - 1e-9:
                best = (cost, seq)
    return [np.array(s, dtype=float) for s in best[1]]


def _rotate_loop(loop: np.ndarray, prev_end, next_stroke) -> np.ndarray:
    """Start a closed loop where the pen already is, or where the next stroke begins; alone, as the font does."""
    pts = loop[:-1]
    if prev_end is not None:
        cost = np.linalg.norm(pts - prev_end, axis=1)
        if next_stroke is not None:
            cost = cost + np.linalg.norm(pts - next_stroke[0], axis=1)
    elif next_stroke is not None:
        cost = np.linalg.norm(pts - next_stroke[0], axis=1)
    else:
        return loop
    k = int(np.argmin(cost))
    if cost[k] > cost[0] - 0.05:  # not worth leaving the font's start point
        return loop
    return np.vstack([pts[k:], pts[:k], pts[k:k + 1]])


@functools.lru_cache(maxsize=8)
def _hershey(font: str):
    from HersheyFonts import HersheyFonts

    f = HersheyFonts()
    if font not in f.default_font_names:
        raise InputError(f"unknown Hershey font {font!r}; choose one of {', '.join(f.default_font_names)}")
    f.load_default_font(font)
    return f


def _hershey_glyph(ch: str, font: str) -> list[np.ndarray]:
    f = _hershey(font)
    cap, base = f.render_options["cap_line"], f.render_options["base_line"]
    scale = 1.0 / (base - cap)
    strokes = [np.array(s, dtype=float) for s in f.strokes_for_text(ch)]
    if not strokes:
        raise InputError(f"font {font!r} has no strokes for {ch!r}")
    xmin = min(s[:, 0].min() for s in strokes)
    return [np.column_stack([(s[:, 0] - xmin) * scale, (base - s[:, 1]) * scale]) for s in strokes]


def _heart() -> list[np.ndarray]:
    t = np.linspace(0, 2 * np.pi, 49)
    x = 16 * np.sin(t) ** 3
    y = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    x = (x - x.min()) / (y.max() - y.min())
    y = (y - y.min()) / (y.max() - y.min())
    # start at the top notch and go round: one stroke, as people draw a heart
    return [np.column_stack([x, y])]


def _arrow() -> list[np.ndarray]:
    """ICAO 'proceeding in this direction': a shaft with a head, pointing right."""
    shaft = np.array([[0.0, 0.5], [1.0, 0.5]])
    head = np.array([[0.65, 0.85], [1.0, 0.5], [0.65, 0.15]])
    return [shaft, head]


def _word(text: str, font: str, gap: float = 0.25) -> list[np.ndarray]:
    out, x0 = [], 0.0
    for ch in text:
        g = glyph(ch, font)
        out.extend(s + [x0, 0.0] for s in g.strokes)
        x0 += g.width + gap
    return out


@functools.lru_cache(maxsize=512)
def glyph(name: str, font: str = DEFAULT_FONT) -> Glyph:
    """The glyph for a symbol name: a letter (any case), a digit, 'heart', 'arrow' or the word 'SOS'."""
    key = name.upper() if len(name) == 1 else name
    if key in LETTERS or key in DIGITS:
        strokes = _hershey_glyph(key, font)
        if key == "0":  # a slashed zero, as in aviation and radio, so it is never read as the letter O
            pts = np.vstack(strokes)
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            strokes.append(np.array([[hi[0], hi[1] - 0.1 * (hi[1] - lo[1])], [lo[0], lo[1] + 0.1 * (hi[1] - lo[1])]]))
    elif key.lower() == "heart":
        key, strokes = "heart", _heart()
    elif key.lower() == "arrow":
        key, strokes = "arrow", _arrow()
    elif key.upper() in WORDS:
        key, strokes = key.upper(), _word(key.upper(), font)
        return Glyph(key, tuple(strokes), MEANINGS.get(key))
    else:
        raise InputError(f"no glyph for {name!r}: use A-Z, 0-9, {', '.join(SIGNS + WORDS)}")
    return Glyph(key, tuple(_order_strokes(strokes)), MEANINGS.get(key))


def library(font: str = DEFAULT_FONT) -> list[Glyph]:
    """Every glyph of the library, symbols first, then words."""
    return [glyph(n, font) for n in SYMBOLS + WORDS]


def metadata(font: str = DEFAULT_FONT) -> list[dict]:
    """What `dronelight glyphs --json` prints: name, kind, stroke count, meaning."""
    out = []
    for g in library(font):
        kind = ("letter" if g.name in LETTERS else "digit" if g.name in DIGITS
                else "word" if g.name in WORDS else "sign")
        out.append({"name": g.name, "kind": kind, "strokes": len(g.strokes), "meaning": g.meaning,
                    "icao": g.name in ICAO_SIGNS, "pen_up_m_per_m": round(g.pen_up_length(), 4)})
    return out


def tokenize(text: str) -> list[str]:
    """Split a message into symbol names: letters and digits one by one, `<heart>`/`<arrow>` for signs.

    Spaces are kept as ' ' (a pause, nothing painted).
    """
    out, i = [], 0
    while i < len(text):
        if text[i] == "<":
            j = text.find(">", i)
            if j < 0:
                raise InputError(f"unclosed '<' in text {text!r}")
            name = text[i + 1:j].lower()
            if name not in SIGNS:
                raise InputError(f"unknown sign <{name}> in text; signs are {', '.join(f'<{s}>' for s in SIGNS)}")
            out.append(name)
            i = j + 1
            continue
        ch = text[i].upper()
        if ch == " ":
            out.append(" ")
        elif ch in LETTERS or ch in DIGITS:
            out.append(ch)
        else:
            raise InputError(f"cannot paint {text[i]!r}: use A-Z, 0-9, space, <heart>, <arrow>")
        i += 1
    return out
