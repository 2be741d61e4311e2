"""The glyph library: every letter, digit and distress sign as strokes in a unit box, in drawing order.

Letters and digits come from the Hershey stroke fonts (the `Hershey-Fonts` package, `futural` by default);
the heart and the ICAO arrow are drawn here. A glyph's strokes are (K,2) arrays, x to the right, y up,
the cap height spanning y = 0..1; strokes are ordered and oriented the way a person draws them
(top-left first, then the nearest next stroke), so pen-up travel is short.
"""
from __future__ import annotations

import functools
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


def _order_strokes(strokes: list[np.ndarray]) -> list[np.ndarray]:
    """Join strokes that continue each other, then order greedily from the top-left, reversing where shorter."""
    strokes = [s for s in strokes if len(s) >= 2]
    merged = True
    while merged:
        merged = False
        for i in range(len(strokes)):
            for j in range(len(strokes)):
                if i != j and np.allclose(strokes[i][-1], strokes[j][0], atol=1e-6):
                    strokes[i] = np.vstack([strokes[i], strokes[j][1:]])
                    del strokes[j]
                    merged = True
                    break
            if merged:
                break
    if not strokes:
        return []

    def start_score(p):  # people start at the top-left
        return -p[1] * 2.0 + p[0]

    remaining = list(strokes)
    firsts = [(min(start_score(s[0]), start_score(s[-1])), k) for k, s in enumerate(remaining)]
    k = min(firsts)[1]
    s = remaining.pop(k)
    if start_score(s[-1]) < start_score(s[0]):
        s = s[::-1]
    out = [s]
    while remaining:
        end = out[-1][-1]
        best = min(((np.linalg.norm(c[0] - end), k, False) for k, c in enumerate(remaining)),
                   default=None)
        best_rev = min(((np.linalg.norm(c[-1] - end), k, True) for k, c in enumerate(remaining)))
        d, k, rev = min(best, best_rev)
        s = remaining.pop(k)
        out.append(s[::-1].copy() if rev else s)
    return out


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
