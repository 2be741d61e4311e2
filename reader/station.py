"""The camera station: watch frames, follow the painting light, cut the message into characters by the
LED-off gaps, composite and read each character, assemble the message and raise one alarm per message.

A camera that shakes sways its whole view: each frame is first moved back onto the background's view, by
the move of a group of the background's still points followed into it (`Station._stabilise`).

Which light is the LED: every light above the background is tracked from frame to frame (nearest blob
within a gate). A light starts on the half-resolution image (the mean of each 2x2 pixels) and, once
followed, goes on where only the brightest of its 2x2 pixels stands out (a far LED is a point a pixel
wide). A track becomes part of the painting once it has shone for `lone_on_s`, or `min_on_s` beside the
character being painted (a blinking beacon flashes shorter); lights that stay put (a street light,
flickering or not) are learnt into a static-light map and ignored; a light that comes in over the frame's
edge must first prove it is not a passer-by (so must one lit beside such a light, until it shows it does
not move with it: a car's other lamp does); a light that keeps moving steadily along a straight line for
`mover_s` (headlights, a passing aircraft) is dropped with everything it drew, since a painted stroke
slows to a stop at its ends. A light that lights again where a moving light that went out would be by
now, on the line of its last second, carries on from it (a dim glow flickering about the threshold is one
light), and a light known not to be the drone continues only along its own line, so it never takes over
the LED lit beside it.
`threshold` None follows the sensor: 8 noise spreads above the background, within AUTO_THRESHOLD. Once
a character has been read, new tracks far from where the drone paints are ignored. Each track keeps its
own small patches of light, so a character's composite holds only the painting light.

Timing: a character ends after `char_gap_s` of darkness (the planner keeps the LED off longer than that
between characters, and shorter inside one). To alarm quickly, after `peek_s` of darkness the station
reads the character so far, and if the message with it matches a rule (SOS, HELP, or a lone ICAO sign)
with at least `peek_confidence` it raises the alarm at once instead of waiting for the gap (the darkness
may still be a pen-up inside the character: half a K once read as Y at 0.58). The message ends after
`message_gap_s` of darkness; if it then reads as more than the alarm said (`X` became `X 3`) and still
matches a rule, an update alarm follows (`updates` = the first alarm's id). An alarm already raised is
never withdrawn: for a rescue team a late correction is better than a missed call.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from painter.errors import InputError
from painter.fileio import atomic_write_bytes

from .alarms import Alarm, alarm_id, match_rule
from .cnn import NONE, Reader, Reading

SCALE = 2  # lights are found on a half-resolution image
# a flickering lamp is followed as many short tracks: their times add up where one went out unmoved and the
# next lit within this many half-resolution pixels and seconds (a star jittering with a shaking camera may
# shine a second, go out for ten and light again at the same spot)
STILL_SPOT_PX, STILL_SPOT_GAP_S = 5.0, 30.0
# a light that stays within FIXED_PX (half-resolution px) for `fixed_s`, or within FIXED_PX_LONG for twice
# that, is a lamp: a far LED drawing a 1's short flag moves only 4 px in its first 1.5 s, a flickering
# lamp's centroid jitters by up to 3-4 px
FIXED_PX, FIXED_PX_LONG = 2.5, 4.0
# the automatic light threshold (8-bit brightness above the background): NOISE_K noise spreads, within these
# bounds, re-measured every NOISE_EVERY frames. 30 m away the LED stands 30-40 above a quiet sky (8 noise
# spreads: 11-15); a floor of 20 lost its strokes
NOISE_K, AUTO_THRESHOLD, NOISE_EVERY = 8.0, (12, 50), 10
# a light that lights again within LINK_GAP_S where a light moving at >= LINK_SPEED_PX_S (half-resolution)
# would be by then carries on from it (and is judged with it after LINK_OWN_S of its own; the lights it
# carries on from are kept LINEAGE_S)
LINK_GAP_S, LINK_SPEED_PX_S, LINK_OWN_S, LINEAGE_S = 1.0, 4.0, 0.3, 10.0
LIVE_S = 0.25  # a track not seen for this long has gone out
#: a light the station finds in its first PRELIT_S was shining before the watch began: it was not seen to light
#: up (the drone lights every stroke at rest), so it must shine `mover_s` to count, as one from the frame's edge
#: must. It is not a passer-by that a light lit beside it belongs to, though (that is for lights seen coming in
#: over the edge): made one, it took the painting light of a default round trip's E for its own. A car's two
#: lamps, lit when the video began, were read as N and as X and raised wrong alarms in two extreme-conditions
#: round trips (docs/notes/roundtrip.md, 2026-12-25)
PRELIT_S = 0.5
MOVER_GATE_PX = 6.0  # a known mover or lamp continues only this near where it should be (half resolution)
# any other light at most REACH_MIN_PX from where it was, or 1.5 x (its speed + REACH_SPEED_PX_S) x the time since
REACH_MIN_PX, REACH_SPEED_PX_S = 8.0, 50.0
# a camera that shakes (a mast in gusts, a hand) moves the whole view: up to STAB_POINTS still points of the
# background (refreshed every STAB_REFRESH frames) are followed into each frame (`Station._stabilise`); a point
# within STAB_STILL_PX of where it was has not moved; the frame is moved back by more than STAB_MIN_PX, at most
# STAB_MAX_FRAC of its width (full-resolution pixels)
STAB_POINTS, STAB_REFRESH, STAB_MIN_POINTS, STAB_STILL_PX, STAB_MIN_PX, STAB_MAX_FRAC = 60, 25, 4, 0.15, 0.4, 0.1
STAB_TOGETHER_PX = 0.5  # the points of one group moved within this of each other
STAB_SPREAD = 0.25  # ... and span at least this fraction of the frame's width or height
# for SHAKING_S after a frame was moved back, a pixel is lit only where it is brighter than the background
# anywhere within one half-resolution pixel (the registration is off by a fraction of a pixel)
SHAKING_S = 2.0
_NEIGHBOURS = np.ones((3, 3), np.uint8)
_LK_STOP = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01)


def parse_threshold(value, source: str = "--threshold") -> int | None:
    """A light threshold as a user gives it: "auto" (None: follow the sensor's noise) or 1..254."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return None
    try:
        v = int(value)
        if isinstance(value, float) and v != value:
            raise ValueError
    except (TypeError, ValueError):
        v = 0
    if isinstance(value, bool) or not 1 <= v <= 254:
        raise InputError(f"{source} must be auto or an integer in 1..254, got {value!r}")
    return v


EVIDENCE_TILE, EVIDENCE_GAP, EVIDENCE_CAPTION = 200, 8, 46  # px: a character's tile, the space between, its caption
EVIDENCE_MIN_WIDTH = 640  # px: the whole view below the tiles is at least this wide


def evidence_image(chars) -> np.ndarray:
    """The picture a rescue team checks an alarm by (BGR).

    Top row: every character read, cut out at its box and scaled to an `EVIDENCE_TILE` square, in the order
    painted, left to right from `EVIDENCE_GAP`, with what was read and when under it: the drone paints a
    message's characters in one place, so the whole view alone shows them on top of each other. Below: the
    whole view, every character's composite at once (where in the sky). Characters read as nothing get no
    tile; with none read, the image is the whole view alone."""
    view = chars[0].image.copy()
    for c in chars[1:]:
        cv2.max(view, c.image, dst=view)
    read = [c for c in chars if c.reading is not None and c.reading.symbol != NONE and c.reading.bbox is not None]
    if not read:
        return view
    t, g = EVIDENCE_TILE, EVIDENCE_GAP
    tiles = []
    for c in read:
        x, y, w, h = c.reading.bbox
        side = int(max(w, h) * 1.3) + 2  # a margin of 15 % each side, square so the letter keeps its shape
        cx, cy = x + w // 2, y + h // 2
        x0, y0 = cx - side // 2, cy - side // 2
        crop = np.zeros((side, side) + view.shape[2:], view.dtype)
        sx0, sy0 = max(0, x0), max(0, y0)
        sx1, sy1 = min(view.shape[1], x0 + side), min(view.shape[0], y0 + side)
        if sx1 > sx0 and sy1 > sy0:
            crop[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = c.image[sy0:sy1, sx0:sx1]
        tile = cv2.resize(crop, (t, t), interpolation=cv2.INTER_AREA if side > t else cv2.INTER_LINEAR)
        tiles.append((tile, c))
    width = max(EVIDENCE_MIN_WIDTH, g + len(tiles) * (t + g))
    vh = int(round(view.shape[0] * width / view.shape[1]))
    out = np.zeros((g + t + EVIDENCE_CAPTION + vh,) + (width,) + view.shape[2:], view.dtype)
    white = (255,) * (view.shape[2] if view.ndim == 3 else 1)
    for i, (tile, c) in enumerate(tiles):
        x = g + i * (t + g)
        out[g:g + t, x:x + t] = tile
        cv2.rectangle(out, (x - 1, g - 1), (x + t, g + t), (90,) * len(white), 1)
        cv2.putText(out, f"{c.reading.symbol}  {c.reading.confidence:.2f}", (x + 4, g + t + 20),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.6, white, 1, cv2.LINE_AA)
        cv2.putText(out, f"{c.t0:.1f}-{c.t1:.1f} s", (x + 4, g + t + 40), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    white, 1, cv2.LINE_AA)
    out[g + t + EVIDENCE_CAPTION:] = cv2.resize(view, (width, vh), interpolation=cv2.INTER_AREA)
    return out


@dataclass
class Character:
    t0: float
    t1: float
    image: np.ndarray
    reading: Reading | None = None


@dataclass
class Message:
    t0: float
    chars: list = field(default_factory=list)
    alarm: Alarm | None = None
    alarm_symbols: int = 0  # how many symbols the message had when its alarm went out

    @property
    def symbols(self) -> list[str]:
        return [c.reading.symbol for c in self.chars if c.reading and c.reading.symbol != NONE]

    @property
    def text(self) -> str:
        return _message_text(self.symbols)

    @property
    def confidence(self) -> float:
        confs = [c.reading.confidence for c in self.chars if c.reading and c.reading.symbol != NONE]
        return float(min(confs)) if confs else 0.0


def _message_text(symbols: list[str]) -> str:
    """Symbols to message text: a sign followed by digits is written 'X 3'."""
    out = ""
    for i, s in enumerate(symbols):
        if i > 0 and s.isdigit() and not symbols[i - 1].isdigit():
            out += " "
        out += s if len(s) == 1 else (" " if out else "") + s
    return " ".join(out.split())


JITTER_PX = 1.0  # a dim light's mean position per BIN_S wanders this far (half resolution) standing still
BIN_S = 0.1  # a track's path is judged on its mean position per this many seconds (a dim light's centroid jitters)


def _binned(ts: np.ndarray, p: np.ndarray, bin_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The mean time and position of `p` (at times `ts`) over consecutive bins of `bin_s` seconds."""
    k = np.floor((ts - ts[0]) / bin_s).astype(int)
    _, first, counts = np.unique(k, return_index=True, return_counts=True)
    return np.add.reduceat(ts, first) / counts, np.add.reduceat(p, first, axis=0) / counts[:, None]


def _on_line(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the points lie along and across their best-fitting line (about their mean)."""
    c = p - p.mean(axis=0)
    axes = np.linalg.svd(c, full_matrices=False)[2]
    return c @ axes[0], c @ axes[1]


def _straight(along: np.ndarray, across: np.ndarray) -> bool:
    """Do the points lie within 4 % of their length of their line (an arc of 60 deg does not), plus a pixel
    of jitter?"""
    return bool(np.sqrt(np.mean(across**2)) <= 0.04 * abs(along[-1] - along[0]) + 1.0)


def _off_line(xy, at, v) -> float:
    """How far `xy` is from the line through `at` along velocity `v` (from `at` itself if `v` is ~0)."""
    d = np.asarray(xy, float) - at
    speed = float(np.hypot(*v))
    return float(abs(d[0] * v[1] - d[1] * v[0]) / speed) if speed >= LINK_SPEED_PX_S else float(np.hypot(*d))


def _half(frame: np.ndarray, interpolation: int) -> np.ndarray:
    """The frame at 1/SCALE resolution (resized with `interpolation`), each pixel its brightest channel."""
    b, g, r = cv2.split(cv2.resize(frame, (frame.shape[1] // SCALE, frame.shape[0] // SCALE),
                                   interpolation=interpolation))
    return cv2.max(cv2.max(b, g), r)


def _brightest(frame: np.ndarray) -> np.ndarray:
    """Each half-resolution pixel as the brightest channel of the brightest of the SCALE x SCALE pixels it
    stands for. A far LED is a point a pixel or two wide: their mean divides its peak by 2-3, while a wide
    glow keeps its level either way."""
    return _half(cv2.dilate(frame, np.ones((SCALE, SCALE), np.uint8), anchor=(0, 0)), cv2.INTER_NEAREST)


def _weighted_centre(weight: np.ndarray, x: int, y: int) -> tuple[float, float]:
    """The centre of the patch `weight` (whose top-left pixel is (x, y)) weighted by it; its middle if all 0."""
    h, w = weight.shape
    tot = float(weight.sum())
    if tot <= 0:
        return x + (w - 1) / 2, y + (h - 1) / 2
    return x + float(weight.sum(axis=0) @ np.arange(w)) / tot, y + float(weight.sum(axis=1) @ np.arange(h)) / tot


def _sky_noise(img: np.ndarray, bg: np.ndarray, before: float | None) -> float:
    """The robust spread (MAD) of `img` minus its background `bg` over a grid of pixels, smoothed with the
    spread measured `before` (None: the first measure)."""
    d = img[::4, ::4].astype(np.float32) - bg[::4, ::4]
    spread = 1.4826 * float(np.median(np.abs(d - np.median(d))))
    return spread if before is None else 0.8 * before + 0.2 * spread


class Track:
    """One light followed from frame to frame: where it was, when, and the light it left."""

    def __init__(self, t: float, xy, box):
        self.t0 = self.t1 = t
        self.ts, self.xy = [t], [tuple(xy)]
        self.box = list(box)  # x0, y0, x1, y1 in full-resolution pixels
        self.patches = []  # (x0, y0, bgr patch of light above the background)
        self.mover = False
        self.from_edge = False
        self.prelit = False  # found in the watch's first PRELIT_S: shining before it began
        self.continues = True  # lit where and when the character's light was last seen (a broken-off piece)
        self.checked_s = 0.0
        self.still_s = 0.0  # how long a flickering light shone still at this spot before this track began
        self.over_light = False  # lit where the background holds a light already (a star, a window)
        self.went = False  # its path, averaged over half a second, has gone FIXED_PX_LONG (`travel`)
        self.prev = None  # the moving light this one carries on from, after a gap (a dim light that flickers)
        self.companion = None  # the passer-by from the edge it lit beside (a car's other lamp?), until judged
        self.carries_char = False  # taken as painting where the character's light was just lost
        self.start_judged = False

    @property
    def on_s(self) -> float:
        return self.t1 - self.t0

    def lineage(self) -> list["Track"]:
        """This track and the ones it carries on from, oldest first."""
        out, tr = [self], self.prev
        while tr is not None and len(out) < 50:
            out.append(tr)
            tr = tr.prev
        return out[::-1]

    def lineage_path(self, line: list["Track"] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The times and positions of its lineage (`line`, default `lineage()`), oldest first."""
        line = self.lineage() if line is None else line
        return np.concatenate([tr.ts for tr in line]), np.concatenate([np.asarray(tr.xy, float) for tr in line])

    @property
    def span_s(self) -> float:
        """Seconds since its lineage first lit."""
        return self.t1 - self.lineage()[0].t0

    def velocity(self, last_s: float = 0.5) -> np.ndarray:
        """Mean velocity (half-resolution px/s) over its last `last_s`."""
        ts, p = np.asarray(self.ts), np.asarray(self.xy, float)
        i = int(np.searchsorted(ts, ts[-1] - last_s))
        return (p[-1] - p[i]) / (ts[-1] - ts[i]) if ts[-1] > ts[i] else np.zeros(2)

    def heading(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Where it would be at `t` and its velocity (half-resolution px/s), fitted by least squares to its
        positions over its last second (over its last three seconds if that one holds under 0.3 s of them),
        the lights it carries on from included: a flickering glow's pieces may be two frames long, and the
        velocity between two jittering points swings by tens of degrees."""
        ts, p = self.lineage_path()
        for last_s in (1.0, 3.0):
            sel = ts >= ts[-1] - last_s
            if ts[sel][-1] - ts[sel][0] >= 0.3:
                break
        ts, p = ts[sel], p[sel]
        dt = ts - ts.mean()
        if dt.max() - dt.min() < 0.3:
            return np.asarray(self.xy[-1], float) + self.velocity() * (t - self.t1), self.velocity()
        v = dt @ (p - p.mean(axis=0)) / float(dt @ dt)
        return p.mean(axis=0) + v * (t - ts.mean()), v

    def moving(self) -> bool:
        """Has it lately moved at LINK_SPEED_PX_S or more (a light that others may carry on from)?"""
        return float(np.hypot(*self.velocity())) >= LINK_SPEED_PX_S

    def add(self, t: float, xy, box) -> None:
        self.t1 = t
        self.ts.append(t)
        self.xy.append(tuple(xy))
        self.box = [min(self.box[0], box[0]), min(self.box[1], box[1]), max(self.box[2], box[2]),
                    max(self.box[3], box[3])]

    def fixed(self, radius: float) -> bool:
        """Has not moved since it appeared (by `radius` half-resolution pixels; from where it was BIN_S after
        it lit, as a lamp may light with a stray spot beside it): a street light or another fixed lamp, not
        the drone."""
        ts, p = np.asarray(self.ts), np.asarray(self.xy, float)
        p = p[min(int(np.searchsorted(ts, ts[0] + BIN_S)), len(p) - 1):]  # (a stray first spot is no move)
        return float(np.abs(p - p[0]).max()) < radius

    def travel(self, window_s: float = 0.5) -> float:
        """How far it went (half-resolution px, the larger axis): the extent of its path averaged over
        `window_s`, so that a star jittering about one place in a swaying view goes nowhere however long
        it shines."""
        ts, p = np.asarray(self.ts), np.asarray(self.xy, float)
        if len(p) < 2:
            return 0.0
        k = max(1, min(len(p), int(round(window_s / max(float(np.median(np.diff(ts))), 1e-3)))))
        c = np.cumsum(np.vstack([np.zeros((1, 2)), p]), axis=0)
        mean = (c[k:] - c[:-k]) / k
        return float(np.ptp(mean, axis=0).max())

    def steady_mover(self, window_s: float, history_s: float = 6.0) -> bool:
        """Moving on a straight line without ever slowing down over the last `window_s`, on that line over its
        last `history_s` (the lights it carries on from included), and not started from rest where it first
        lit: not a painted stroke (the drone starts every stroke standing still, however long the stroke,
        and a letter's stroke bends somewhere: the middle of an S is straight for seconds); headlights and
        aircraft come into view at speed and keep their line. Judged on the mean position per BIN_S."""
        line = self.lineage()
        ts, p = self.lineage_path(line)
        sel = ts >= ts[-1] - history_s
        tb, p = _binned(ts[sel], p[sel], BIN_S)
        recent = tb >= tb[-1] - window_s
        if recent.sum() < 8:
            return False
        tb, (along, across) = tb[recent], _on_line(p[recent])
        if not (_straight(along, across) and _straight(*_on_line(p))):
            return False
        chord = abs(along[-1] - along[0])
        if chord < 30:
            return False
        edges = np.linspace(tb[0], tb[-1], 7)  # and steady: its speed along the line over sixths of the window
        speeds = np.diff(np.interp(edges, tb, along)) * np.sign(along[-1] - along[0]) / np.diff(edges)
        return speeds.min() > 0.45 * chord / (tb[-1] - tb[0]) and not line[0].started_from_rest()

    def lit_at_speed(self) -> bool:
        """Was it moving at half its usual speed or more over each of its first two steps of BIN_S when it lit
        (both: a stray first spot is no start)? A stroke's light goes on with the drone at rest; a passing
        light's glow rising over the threshold is at speed."""
        tb, p = _binned(np.asarray(self.ts), np.asarray(self.xy, float), BIN_S)
        if len(tb) < 4:
            return False
        v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(tb)
        usual = float(np.median(v[2:]))
        return usual >= LINK_SPEED_PX_S and min(v[0], v[1]) > max(0.5 * usual, JITTER_PX / BIN_S)

    @property
    def unseen_start(self) -> bool:
        """Was it never seen to light up: it came in over the frame's edge (or lit beside a light that did), or
        it shone before the watch began? Such a light must shine `mover_s` to count."""
        return self.from_edge or self.prelit

    def started_from_rest(self, first_s: float = 0.25) -> bool:
        """Its first `first_s` (after it lit away from the frame's edge) it moved less than a third as fast
        as it has moved since."""
        if self.unseen_start:
            return False
        tb, p = _binned(np.asarray(self.ts), np.asarray(self.xy, float), BIN_S)
        n = int((tb <= tb[0] + first_s).sum())
        if n < 2 or n >= len(tb) - 2:
            return False
        v_first = np.linalg.norm(p[n - 1] - p[0]) / (tb[n - 1] - tb[0])
        v_later = np.linalg.norm(np.diff(p[n - 1:], axis=0), axis=1).sum() / (tb[-1] - tb[n - 1])
        return v_first < v_later / 3


#: a pen-up inside a character may look like the end of it: an alarm raised at a peek needs this confidence
PEEK_CONFIDENCE = 0.8


class Station:
    """Feed it (time, frame) pairs; it calls each sink's `emit(alarm)` as alarms are raised."""

    def __init__(self, reader: Reader, *, station: str = "station-1", source: str = "", sinks=(),
                 evidence_dir=None, char_gap_s: float = 1.6, message_gap_s: float = 4.0, peek_s: float = 0.5,
                 min_confidence: float = 0.5, peek_confidence: float = PEEK_CONFIDENCE, threshold: int | None = None,
                 min_on_s: float = 0.2, lone_on_s: float = 0.5, mover_s: float = 2.5, fixed_s: float = 1.5,
                 log=None):
        self.reader, self.station, self.source = reader, station, source
        self.sinks = list(sinks)
        self.evidence_dir = Path(evidence_dir) if evidence_dir else None
        self.char_gap_s, self.message_gap_s, self.peek_s = char_gap_s, message_gap_s, peek_s
        self.min_confidence, self.peek_confidence = min_confidence, peek_confidence
        self.fixed_threshold = threshold  # None: follow the sensor's noise (see `_auto_threshold`)
        self.threshold = threshold or AUTO_THRESHOLD[1]
        self.noise = None  # robust spread of the frame minus the background (half-resolution brightness)
        self.noise_peak = None  # the same for the brightest of each 2x2 pixels
        self.faint_threshold = self.threshold
        self.min_on_s, self.lone_on_s, self.mover_s, self.fixed_s = min_on_s, lone_on_s, mover_s, fixed_s
        self.log = log or (lambda msg: None)
        self.shape = None
        self.bg = self.bg3 = self.bgp = self.static = None
        self.tracks: list[Track] = []  # lights seen lately
        self.ended: list[Track] = []  # moving lights that went out within LINK_GAP_S
        self.still_spots: list[list] = []  # [x, y, seconds lit, last seen]: where a light went out unmoved
        self.char_tracks: list[Track] = []  # the painting light of the character being painted
        self.region = None  # where the drone paints this message (full-resolution box)
        self.char_t0 = None
        self.last_lit = None
        self.peeked = False
        self.message: Message | None = None
        self.messages: list[Message] = []
        self.alarms: list[Alarm] = []
        self.frames = 0
        self.skipped = 0
        self.stabilised = 0  # frames moved back onto the background's view (a shaking camera)
        self._anchors = None  # still points of the background that a shaking view is followed by
        self.shaking_until = -np.inf  # until then lights are found against the background's local maximum
        self.last_t = 0.0
        self.t_first = 0.0  # the time of the first frame (set by `feed`)

    # --- per frame ------------------------------------------------------------------------------
    def feed(self, t: float, frame: np.ndarray | None) -> None:
        """Take one frame at video time `t` (a frame that failed to decode is logged and skipped)."""
        if frame is None or not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.shape[2] != 3 \
                or (self.shape is not None and frame.shape != self.shape):
            self.skipped += 1
            self.log(f"frame at {t:.2f}s could not be decoded; skipped")
            return
        self.frames += 1
        self.last_t = t
        small, peak = _half(frame, cv2.INTER_AREA), _brightest(frame)
        first = self.bg is None
        if first:
            self.t_first = t
            self._start(frame, small, peak)
        bg, bgp = cv2.convertScaleAbs(self.bg), cv2.convertScaleAbs(self.bgp)
        if not first:
            frame, small, peak = self._stabilise(t, frame, small, peak, bgp)
        if self.frames % NOISE_EVERY == 0:
            if self.fixed_threshold is None:
                self._auto_threshold(small)
            self._faint_threshold(peak)
        if t < self.shaking_until:  # a view moved back is off by a fraction of a pixel: a still edge must not
            bg, bgp = cv2.dilate(bg, _NEIGHBOURS), cv2.dilate(bgp, _NEIGHBOURS)  # light up as it sways
        diff = cv2.subtract(small, bg)
        lit = cv2.threshold(diff, self.threshold, 255, cv2.THRESH_BINARY)[1]
        # a light already followed may go on where only the brightest of its pixels stand out (a far LED),
        # within a gate of where it was
        gate = max(12.0, 0.05 * lit.shape[1])
        faint_diff = cv2.subtract(peak, bgp)
        followed = np.zeros_like(lit)
        for tr in self._live(t):
            cv2.circle(followed, (int(tr.xy[-1][0]), int(tr.xy[-1][1])), int(gate), 255, -1)
        faint = cv2.bitwise_or(lit, cv2.bitwise_and(followed, cv2.threshold(faint_diff, self.faint_threshold, 255,
                                                                            cv2.THRESH_BINARY)[1]))
        near = cv2.dilate(faint, np.ones((7, 7), np.uint8))
        cv2.accumulateWeighted(small, self.bg, 0.05, mask=cv2.bitwise_not(near))
        cv2.accumulateWeighted(peak, self.bgp, 0.05, mask=cv2.bitwise_not(near))
        if self.frames % 5 == 0:
            cv2.accumulateWeighted(frame, self.bg3, 0.2, mask=cv2.bitwise_not(cv2.resize(near, frame.shape[1::-1])))
        cv2.accumulateWeighted(lit, self.static, 1 / 60)  # lights that stay put stay in this map
        self._follow(t, frame, lit, faint, faint_diff, gate)
        self._tick(t)

    def _stabilise(self, t: float, frame: np.ndarray, small: np.ndarray, peak: np.ndarray,
                   ref: np.ndarray) -> tuple:
        """The frame (and its half-resolution images) moved back onto the background's view, if the camera
        moved. Still points of the background (stars, a skyline's corners, lamps) are followed into the frame
        (OpenCV's pyramidal Lucas-Kanade, on the brightest of each 2x2 pixels, where a star stays a sharp
        point). The view moved where a group of them moved together: at least STAB_MIN_POINTS, and a quarter
        of all followed, within STAB_TOGETHER_PX, spread over STAB_SPREAD of the frame (a car's lamps, taken
        into the background as the station started, move together too, but in one place). The others are
        moving lights, and the sensor's hot pixels, which stay where they are as the view sways. Pixels the
        move uncovers take the background's values, so the frame's edge shows no light. `ref` is the
        background of `peak` (8-bit), which `feed` has made already."""
        if self._anchors is None or self.frames % STAB_REFRESH == 0:
            self._anchors = cv2.goodFeaturesToTrack(ref, STAB_POINTS, 0.01, 4, blockSize=3)
        pts = self._anchors
        if pts is None or len(pts) < STAB_MIN_POINTS:
            return frame, small, peak
        new, ok, _ = cv2.calcOpticalFlowPyrLK(ref, peak, pts, None, winSize=(9, 9), maxLevel=3, criteria=_LK_STOP)
        found = ok.ravel() == 1
        d = (new - pts).reshape(-1, 2)[found] * SCALE  # full-resolution pixels
        where = pts.reshape(-1, 2)[found]
        is_moved = np.hypot(*d.T) > STAB_STILL_PX
        moved, where = d[is_moved], where[is_moved]
        if len(moved) < STAB_MIN_POINTS:
            return frame, small, peak
        together = (np.hypot(*(moved[:, None] - moved[None]).transpose(2, 0, 1)) <= STAB_TOGETHER_PX)
        group = together[int(np.argmax(together.sum(axis=1)))]
        # the whole view moves: the group spans the frame, not one car's lamps passing
        spread = np.ptp(where[group], axis=0) / ref.shape[::-1]
        if group.sum() < max(STAB_MIN_POINTS, 0.25 * len(d)) or spread.max() < STAB_SPREAD:
            return frame, small, peak
        dx, dy = (float(v) for v in moved[group].mean(axis=0))
        if np.hypot(dx, dy) < STAB_MIN_PX or max(abs(dx), abs(dy)) > STAB_MAX_FRAC * frame.shape[1]:
            return frame, small, peak
        self.stabilised += 1
        self.shaking_until = t + SHAKING_S
        back = cv2.convertScaleAbs(self.bg3)
        cv2.warpAffine(frame, np.float32([[1, 0, -dx], [0, 1, -dy]]), (frame.shape[1], frame.shape[0]), dst=back,
                       flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
        return back, _half(back, cv2.INTER_AREA), _brightest(back)

    def _start(self, frame, small, peak) -> None:
        self.shape = frame.shape
        self.bg = small.astype(np.float32)
        self.bgp = peak.astype(np.float32)
        self.bg3 = frame.astype(np.float32)
        med = cv2.medianBlur(small, 9)
        # lights already there when the station starts are taken as fixed until they prove otherwise
        self.static = np.where(cv2.subtract(small, med) > self.threshold, 0.6 * 255, 0).astype(np.float32)

    def _auto_threshold(self, small: np.ndarray) -> None:
        """Lights are what stands NOISE_K robust noise spreads above the background, within AUTO_THRESHOLD:
        a far LED through a long lens is faint, but the sky behind it is quiet. The spread (MAD) is that of
        the frame minus the background over a grid of pixels, smoothed over time. Until the background has
        settled (its first NOISE_EVERY frames) the threshold is the highest."""
        self.noise = _sky_noise(small, self.bg, self.noise)
        lo, hi = AUTO_THRESHOLD
        self.threshold = int(np.clip(round(NOISE_K * self.noise), lo, hi))

    def _faint_threshold(self, peak: np.ndarray) -> None:
        """A followed light goes on where the brightest of its 2x2 pixels stands the threshold, or NOISE_K of
        that image's own noise spreads (about 1.4 times the mean's), above its background: in a very noisy
        sky the threshold's cap would otherwise let noise through around every light."""
        self.noise_peak = _sky_noise(peak, self.bgp, self.noise_peak)
        self.faint_threshold = int(min(254, max(self.threshold, round(NOISE_K * self.noise_peak))))

    def _follow(self, t: float, frame: np.ndarray, lit: np.ndarray, faint: np.ndarray, weight: np.ndarray,
                gate: float) -> None:
        """Lights are the blobs of `faint` (the brightest of each 2x2 pixels above the threshold, or their
        mean), each at its brightness-weighted centre (`weight`); only a blob with pixels of `lit` (their mean
        above the threshold) may start a track: a light is seen as it was, and followed where only its peak
        stands out."""
        n, labels, stats, _ = cv2.connectedComponentsWithStats(faint, connectivity=8)
        H, W = frame.shape[:2]
        blobs, starts = [], []
        for k in range(1, n):
            x, y, w, h, area = stats[k]
            if area >= 2:
                own = labels[y:y + h, x:x + w] == k
                cx, cy = _weighted_centre(np.where(own, weight[y:y + h, x:x + w], 0).astype(np.float32), x, y)
                pad = 10
                blobs.append(((cx, cy), (max(0, (x - pad) * SCALE), max(0, (y - pad) * SCALE),
                                         min(W, (x + w + pad) * SCALE), min(H, (y + h + pad) * SCALE))))
                starts.append(bool(lit[y:y + h, x:x + w][own].any()))
        for ((cx, cy), box), may_start, best in zip(blobs, starts, self._match(t, blobs, gate)):
            if best is None and not may_start:
                continue
            # a light where lights stay put starts no track, but the painting light may pause there (at a
            # corner): it carries on if it has not moved
            # (as does a spot where a light shone unmoved for `fixed_s`, in one light or in flickers: a lamp, or
            # a star that a swaying camera makes flicker)
            spot = self._still_spot(cx, cy, t)
            lamp = spot is not None and spot[2] >= self.fixed_s
            if lamp:
                spot[3] = t  # still there
            if (lamp or self.static[int(cy), int(cx)] > 0.35 * 255) and (best is None or best.mover or np.hypot(
                    best.xy[-1][0] - cx, best.xy[-1][1] - cy) > MOVER_GATE_PX):
                continue
            if best is None:
                best = Track(t, (cx, cy), box)
                best.still_s = spot[2] if spot is not None else 0.0
                best.over_light = self._background_light(cx, cy)
                m = 0.03 * lit.shape[1]
                # a light coming in over the frame's edge is a passer-by until it proves otherwise, and so is
                # one that shone before the watch began (`prelit`: it was not seen to light up)
                best.from_edge = cx < m or cy < m or cx > lit.shape[1] - m or cy > lit.shape[0] - m
                best.prelit = t - self.t_first < PRELIT_S
                if not (self.char_tracks and self._continues(best, gate)):  # (the painting light comes first)
                    best.prev = self._carries_on(t, cx, cy, gate)
                if best.prev is not None:
                    best.from_edge = best.from_edge or best.prev.lineage()[0].from_edge
                    best.prelit = best.prelit or best.prev.lineage()[0].prelit
                # ... and so is a light that lights beside one passing by from the edge (a car's other lamp),
                # until it shows it does not move with it
                if not best.from_edge:
                    def away(o):
                        return float(np.hypot(o.xy[-1][0] - cx, o.xy[-1][1] - cy))

                    passing = [o for o in self._live(t) if o.from_edge and o.moving() and away(o) < gate]
                    best.companion = min(passing, key=away, default=None)
                    best.from_edge = best.companion is not None
                self.tracks.append(best)
            else:
                best.add(t, (cx, cy), box)
            if best.mover:
                continue
            x0, y0, x1, y1 = box
            best.patches.append((x0, y0, cv2.subtract(frame[y0:y1, x0:x1], cv2.convertScaleAbs(self.bg3[y0:y1, x0:x1]))))
        for tr in self.tracks:
            if tr.companion is not None and tr.on_s >= self.lone_on_s:
                # a car's other lamp moves with it; the LED lit beside a passing car starts from rest
                v = tr.companion.velocity()
                if np.hypot(*(tr.velocity() - v)) > 0.5 * np.hypot(*v):
                    tr.from_edge = False
                    self.log(f"light at {tr.t0:.1f}s does not move with the passer-by it lit beside")
                tr.companion = None
            # a lamp is judged after `fixed_s` on the spot: the LED starts each stroke from rest and, far
            # away, may cross only a few pixels in its first half second
            # ... within 2.5 px; one that has shone 3 s may have jittered 4 px (a flickering lamp's centroid)
            lit_s = tr.on_s + tr.still_s
            radius = FIXED_PX if lit_s < 2 * self.fixed_s else FIXED_PX_LONG
            if not tr.mover and lit_s >= self.fixed_s and tr.fixed(radius):
                tr.mover, tr.patches = True, []
                for other in self.char_tracks:  # the same lamp's earlier flickers
                    if other.fixed(radius) and np.hypot(*np.subtract(other.xy[0], tr.xy[0])) < STILL_SPOT_PX:
                        other.mover, other.patches = True, []
                self._went_out_still(tr)  # a light lit there again is this lamp
                x, y = (int(v) for v in tr.xy[0])
                self.log(f"fixed light at {x * SCALE},{y * SCALE} ignored (not the painting light)")
            # (a light that carries on from others is judged with them once it has moved on its own a while)
            if not tr.mover and tr.span_s >= self.mover_s and tr.on_s >= LINK_OWN_S and tr.span_s - tr.checked_s >= 0.2:
                tr.checked_s = tr.span_s
                if tr.steady_mover(self.mover_s):
                    tr.mover, tr.patches = True, []
                    self.log(f"light moving steadily since {tr.t0:.1f}s ignored (not the painting light)")
            # a light where one shone unmoved before, or where the background holds one, is that light
            # flickering (a star in a swaying view) until it moves
            if not tr.mover and tr not in self.char_tracks and tr.on_s >= self._on_s_needed(tr) \
                    and self._in_region(tr) and not ((tr.still_s > 0 or tr.over_light) and tr.fixed(FIXED_PX)):
                # a short light that does not carry on from the character's light is judged when it ends
                tr.continues = self._continues(tr, gate)
                tr.carries_char = bool(self.char_tracks) and tr.continues
                self.char_tracks.append(tr)
                if self.char_t0 is None:
                    self.char_t0 = tr.t0
                    if self.message is None:
                        self.message = Message(t0=round(tr.t0, 1))
        for tr in self.char_tracks:
            if not tr.mover and not tr.start_judged and tr.on_s >= self.lone_on_s:
                tr.start_judged = True
                if not tr.carries_char and tr.lit_at_speed():
                    tr.mover, tr.patches = True, []
                    self.log(f"light at {tr.t0:.1f}s lit up moving ignored (the drone starts every stroke at rest)")
        self.char_tracks = [tr for tr in self.char_tracks if not tr.mover and not self._flash(tr, t)]
        if len(self.char_tracks) > 1 and self.frames % 5 == 0:  # (a fifth of a second late at most)
            self._split_at_gap()
        if self.char_tracks:
            self.char_t0 = min(tr.t0 for tr in self.char_tracks)
            if self.message is not None and not self.message.chars:
                self.message.t0 = round(self.char_t0, 1)
        for tr in self.tracks:
            if t - tr.t1 >= LIVE_S and not tr.mover and tr.fixed(FIXED_PX_LONG):
                self._went_out_still(tr)
        self.ended = [tr for tr in self.ended if t - tr.t1 <= LINK_GAP_S] + self._went_out_moving(t)
        self.tracks = [tr for tr in self._live(t) if len(tr.ts) < 100_000]
        self.still_spots = [sp for sp in self.still_spots if t - sp[3] < STILL_SPOT_GAP_S]
        if self.char_tracks:
            lit_t = max(tr.t1 for tr in self.char_tracks)
            if self.last_lit is None or lit_t > self.last_lit:
                self.peeked = False
            self.last_lit = lit_t
        elif self.char_t0 is not None:  # what was taken for the painting light turned out to be a passer-by
            self.char_t0 = None
            if self.message is not None and not self.message.chars:
                self.message = None

    def _split_at_gap(self) -> None:
        """Lights that joined the character without painting anything (a star swaying in and out of the
        threshold, which goes nowhere however long it shines: `Track.travel`) may hold a gap between two
        characters open, and the next character's light then joins this one. Counting only the lights that
        went somewhere, a gap of `char_gap_s` before a light ends the character there."""
        order = sorted(self.char_tracks, key=lambda tr: tr.t0)
        lit = None  # when the lights that went somewhere were last seen, so far
        for k, tr in enumerate(order):
            tr.went = tr.went or tr.travel() >= FIXED_PX_LONG  # (once it went somewhere, it has)
            if not tr.went:
                continue
            if lit is not None and tr.t0 - lit >= self.char_gap_s:
                self.char_tracks, self.char_t0, self.last_lit = order[:k], order[0].t0, lit
                self._close_char()
                if tr.t0 - lit >= self.message_gap_s and self.message is not None:
                    self._close_message(lit + self.message_gap_s)
                if self.message is None:
                    self.message = Message(t0=round(tr.t0, 1))
                tr.continues, tr.carries_char = True, False  # the next character's first light
                self.char_tracks = order[k:]  # (whose char_t0 and last_lit the caller sets next, as every frame)
                return
            lit = tr.t1 if lit is None else max(lit, tr.t1)

    def _live(self, t: float) -> list[Track]:
        """The tracks seen within the last LIVE_S."""
        return [tr for tr in self.tracks if t - tr.t1 < LIVE_S]

    def _went_out_moving(self, t: float) -> list[Track]:
        """The tracks not seen for LIVE_S that were moving when they went out (others may carry on from them)."""
        return [tr for tr in self.tracks if t - tr.t1 >= LIVE_S and tr.moving()]

    def _match(self, t: float, blobs: list, gate: float) -> list:
        """For each blob ((x, y), box), the live track it continues, or None: the closest pairs first (a new
        light lit beside a passing one must not take over the passing one's track), within the gate of where
        the track was last seen; a light already known not to be the drone (a steady mover or a lamp) only
        within MOVER_GATE_PX of its line (of its spot, for a lamp): a mover's dim glow that dropped under
        the threshold for a frame must not take over the LED lighting up beside its line."""
        live = self._live(t)
        vel = [tr.velocity() if tr.mover else np.zeros(2) for tr in live]
        at = [np.asarray(tr.xy[-1]) + v * (t - tr.t1) for tr, v in zip(live, vel)]
        # ... and no farther than the track could have gone at its own speed (plus REACH_SPEED_PX_S) since
        # it was last seen, with half again to spare: a slow glow must not jump onto the LED lit 20 px away
        reach = [gate if tr.mover else min(gate, max(REACH_MIN_PX, 1.5 * (float(np.hypot(*tr.velocity()))
                                                                         + REACH_SPEED_PX_S) * (t - tr.t1)))
                 for tr in live]
        pairs = sorted((float(np.hypot(*(p - xy))), i, j) for i, (xy, _) in enumerate(blobs)
                       for j, p in enumerate(at))
        out, taken = [None] * len(blobs), set()
        for d, i, j in pairs:
            if d >= gate:
                break
            if out[i] is None and j not in taken and d < reach[j] and (
                    not live[j].mover or _off_line(blobs[i][0], at[j], vel[j]) < MOVER_GATE_PX):
                out[i] = live[j]
                taken.add(j)
        return out

    def _carries_on(self, t: float, x: float, y: float, gate: float) -> Track | None:
        """The moving light that went out within LINK_GAP_S and would be near (x, y) now had it kept its
        speed and heading (a dim light flickering about the threshold: an aircraft's glow between flashes),
        or None. A painted stroke ends at rest, so the next stroke never carries on from it."""
        best, bd = None, gate / 2
        for tr in self.ended + self._went_out_moving(t):  # (those that went out this frame join `ended` after it)
            at, v = tr.heading(t)
            d = float(np.hypot(*(at - (x, y))))
            if d < bd and _off_line((x, y), at, v) < MOVER_GATE_PX:
                best, bd = tr, d
        node = best
        while node is not None and node.prev is not None:  # what it carries on from is kept LINEAGE_S
            if node.prev.t1 < t - LINEAGE_S:
                node.prev = None
            node = node.prev
        return best

    def _still_spot(self, x: float, y: float, t: float | None = None) -> list | None:
        """The first remembered spot within STILL_SPOT_PX of (x, y) (and, given `t`, seen within
        STILL_SPOT_GAP_S of it), or None."""
        return next((sp for sp in self.still_spots if np.hypot(x - sp[0], y - sp[1]) < STILL_SPOT_PX
                     and (t is None or t - sp[3] < STILL_SPOT_GAP_S)), None)

    def _background_light(self, x: float, y: float) -> bool:
        """Does the background (of the brightest of each 2x2 pixels) hold a light at (x, y): its brightest
        pixel within one of it stands the threshold above the sky around it (15x15 pixels, the median)?
        The drone's LED lights on the sky; a star that the camera's sway lifts over the threshold and drops
        again is there in the background all along."""
        xi, yi = int(round(x)), int(round(y))
        near = self.bgp[max(0, yi - 1):yi + 2, max(0, xi - 1):xi + 2]
        sky = self.bgp[max(0, yi - 7):yi + 8, max(0, xi - 7):xi + 8]
        return near.size > 0 and float(near.max()) - float(np.median(sky)) >= self.threshold

    def _went_out_still(self, tr: Track) -> None:
        """Remember where a light went out without having moved: a flickering lamp lights there again."""
        x, y = tr.xy[0]
        sp = self._still_spot(x, y)
        if sp is None:
            self.still_spots.append([x, y, tr.still_s + tr.on_s, tr.t1])
        else:
            sp[2], sp[3] = max(sp[2], tr.still_s + tr.on_s), tr.t1

    def _on_s_needed(self, tr: Track) -> float:
        """How long a light must shine to count as painting: `min_on_s` beside the character being painted
        (a stroke, or a piece of one), `lone_on_s` elsewhere (a beacon's flashes come out this long when
        its dim glow between flashes is seen too; every planned stroke is lit for over a second), and
        `mover_s` for a light whose start was not seen (`Track.unseen_start`)."""
        if tr.unseen_start:
            return self.mover_s
        return self.min_on_s if self._near_char(tr) else self.lone_on_s

    def _flash(self, tr: Track, t: float) -> bool:
        """A light beside the character that went out within `lone_on_s` and did not carry on from the
        character's light: a beacon's flash passing the letter, not a stroke (every planned stroke is lit for
        over a second). Dropped with its light, so the darkness since the character's last stroke goes on."""
        return t - tr.t1 >= LIVE_S and tr.on_s < self.lone_on_s and not tr.continues

    def _continues(self, tr: Track, gate: float) -> bool:
        """Did `tr` light up within a quarter second and two gates of where the character's light was last
        seen (the tracker lost the LED for a moment), or is it the character's first light?"""
        if not self.char_tracks:
            return True
        last = max(self.char_tracks, key=lambda c: c.t1)
        return tr.t0 - last.t1 <= 0.25 and float(np.hypot(*np.subtract(tr.xy[0], last.xy[-1]))) <= 2 * gate

    def _near_char(self, tr: Track) -> bool:
        """Is the light within the size of the character painted so far of it? (The strokes so far may be one
        bar of an E, half the letter's height away from where the next stroke starts.)"""
        if not self.char_tracks:
            return False
        x0, y0, x1, y1 = self._char_box()
        m = max(x1 - x0, y1 - y0)
        cx, cy = (tr.box[0] + tr.box[2]) / 2, (tr.box[1] + tr.box[3]) / 2
        return x0 - m <= cx <= x1 + m and y0 - m <= cy <= y1 + m

    def _next_stroke_starting(self) -> bool:
        """A light beside the character lit up before the gap would have ended it and shines still, not yet
        the `min_on_s` it needs to count: the character's next stroke, most likely (the gap ended when it
        lit). The character waits at most `min_on_s` for it; a light from the frame's edge is no stroke."""
        deadline = self.last_lit + self.char_gap_s
        return any(not tr.mover and not tr.unseen_start and tr not in self.char_tracks and tr.t0 < deadline
                   and tr.on_s < self.min_on_s and tr.t1 >= self.last_t - 1e-9 and self._near_char(tr)
                   for tr in self.tracks)

    def _in_region(self, tr: Track) -> bool:
        if self.region is None:
            return True
        x0, y0, x1, y1 = self.region
        s = max(x1 - x0, y1 - y0)
        cx = (tr.box[0] + tr.box[2]) / 2
        cy = (tr.box[1] + tr.box[3]) / 2
        return x0 - 1.5 * s <= cx <= x1 + 1.5 * s and y0 - 0.75 * s <= cy <= y1 + 0.75 * s

    def _tick(self, t: float) -> None:
        if self.char_tracks and self.last_lit is not None:
            dark = t - self.last_lit
            if dark >= self.char_gap_s:
                if not self._next_stroke_starting():
                    self._close_char()
            elif dark >= self.peek_s and not self.peeked:
                self.peeked = True
                self._peek(t)
        if self.message is not None and not self.char_tracks and self.last_lit is not None \
                and t - self.last_lit >= self.message_gap_s:
            self._close_message(t)

    # --- characters and messages ----------------------------------------------------------------
    def _char_box(self) -> tuple:
        """(x0, y0, x1, y1): the box holding the current character's light so far (full-resolution pixels)."""
        box = [self.shape[1], self.shape[0], 0, 0]
        for tr in self.char_tracks:
            box = [min(box[0], tr.box[0]), min(box[1], tr.box[1]), max(box[2], tr.box[2]), max(box[3], tr.box[3])]
        return tuple(box)

    def _composite(self) -> tuple[np.ndarray, tuple]:
        """The current character's composite (full frame) and the box holding its light."""
        img = np.zeros(self.shape, np.uint8)
        for tr in self.char_tracks:
            for x0, y0, p in tr.patches:
                roi = img[y0:y0 + p.shape[0], x0:x0 + p.shape[1]]
                cv2.max(roi, p, dst=roi)
        return img, self._char_box()

    def _read_current(self) -> tuple[Reading, np.ndarray, tuple]:
        img, (x0, y0, x1, y1) = self._composite()
        s = max(x1 - x0, y1 - y0)
        X0, Y0 = max(0, int(x0 - 0.3 * s)), max(0, int(y0 - 0.3 * s))
        X1, Y1 = min(img.shape[1], int(x1 + 0.3 * s)), min(img.shape[0], int(y1 + 0.3 * s))
        r = self.reader.read(img[Y0:Y1, X0:X1])
        if r.bbox is not None:
            r = Reading(r.symbol, r.confidence, r.topk, (r.bbox[0] + X0, r.bbox[1] + Y0, r.bbox[2], r.bbox[3]))
        return r, img, (x0, y0, x1, y1)

    def _peek(self, t: float) -> None:
        """Read the character so far; if the message with it matches a rule, raise the alarm now."""
        if self.message is None or self.message.alarm is not None:
            return
        r, img, _ = self._read_current()
        symbols = self.message.symbols
        if r.symbol != NONE:
            symbols.append(r.symbol)
        text = _message_text(symbols)
        rule = match_rule(text)
        if rule:
            conf = min([c.reading.confidence for c in self.message.chars if c.reading.symbol != NONE] + [r.confidence])
            # the light may only be in a pen-up inside the character: alarm this early only when sure
            if conf >= self.peek_confidence:
                chars = self.message.chars + [Character(self.char_t0, self.last_lit, img, r)]
                self._raise(text, rule, conf, t, chars)

    def _close_char(self) -> None:
        r, img, box = self._read_current()
        ch = Character(self.char_t0, self.last_lit, img, r)
        if (r.symbol == NONE or r.confidence < self.min_confidence) and not self.message.symbols:
            # light read as nothing, or only doubtfully, before any symbol: a passing light taken for the
            # painting before it gave itself away (headlights, a beacon), not the start of a message
            how = "as nothing painted" if r.symbol == NONE else "only doubtfully as " + r.symbol
            self.log(f"light at {ch.t0:.1f}-{ch.t1:.1f}s read {how} ({r.confidence:.2f}); not taken as a character")
            self._drop_char_tracks()
            if not self.message.chars:
                self.message = None
            return
        self.message.chars.append(ch)
        self.log(f"character {len(self.message.chars)} at {ch.t0:.1f}-{ch.t1:.1f}s read as {r.symbol} "
                 f"({r.confidence:.2f})")
        if r.symbol != NONE and r.confidence >= self.min_confidence:  # only a confident read says where it paints
            # where the reader found the symbol, not every light that joined the character (a passing car's
            # lamps below the letter stretched the region to the frame's edge, and then joined the next one)
            if r.bbox is not None:
                box = (r.bbox[0], r.bbox[1], r.bbox[0] + r.bbox[2], r.bbox[1] + r.bbox[3])
            self.region = box if self.region is None else (min(self.region[0], box[0]), min(self.region[1], box[1]),
                                                           max(self.region[2], box[2]), max(self.region[3], box[3]))
        self._drop_char_tracks()
        text = self.message.text
        rule = match_rule(text)
        if rule and self.message.alarm is None and self.message.confidence >= self.min_confidence:
            self._raise(text, rule, self.message.confidence, self.last_lit + self.char_gap_s, self.message.chars)

    def _drop_char_tracks(self) -> None:
        """The current character is done: forget its lights."""
        done = set(map(id, self.char_tracks))
        self.tracks = [tr for tr in self.tracks if id(tr) not in done]
        self.char_tracks = []
        self.char_t0 = None
        self.peeked = False

    def _close_message(self, t: float) -> None:
        msg = self.message
        text = msg.text
        rule = match_rule(text)
        if rule and msg.confidence >= self.min_confidence:
            if msg.alarm is None:
                self._raise(text, rule, msg.confidence, t, msg.chars)
            elif rule != msg.alarm.rule or len(msg.symbols) > msg.alarm_symbols:  # it said more than the alarm
                self._raise(text, rule, msg.confidence, t, msg.chars, updates=msg.alarm.id)
        elif msg.alarm is not None and text != msg.alarm.message:
            self.log(f"message ended as {text!r}, which matches no rule; alarm {msg.alarm.message!r} stands")
        if msg.symbols:  # a message of nothing but unreadable light is not a message
            self.messages.append(msg)
        self.log(f"message {text!r} ended at {t:.1f}s" + (f", alarm {msg.alarm.rule}" if msg.alarm else ""))
        self.message = None
        self.region = None

    def _raise(self, text: str, rule: str, conf: float, t: float, chars, updates: str | None = None) -> None:
        aid = alarm_id(self.station, self.source, self.message.t0, text)
        evidence = None
        if self.evidence_dir is not None:
            try:
                ok, png = cv2.imencode(".png", evidence_image(chars))
                if not ok:
                    raise OSError("PNG encoding failed")
                # written by Python with fsync (cv2.imwrite can report success on a full device)
                path = atomic_write_bytes(self.evidence_dir / f"alarm_{aid}.png", png.tobytes())
                evidence = str(path.resolve())  # absolute: the desk and others read it from elsewhere
            except OSError as e:  # a full disk must not stop the alarm
                self.log(f"evidence image not written ({e}); the alarm is raised without it")
        alarm = Alarm(id=aid, time=round(float(t), 3), station=self.station, message=text, rule=rule,
                      confidence=round(float(conf), 4), evidence=evidence, updates=updates)
        self.message.alarm = alarm
        self.message.alarm_symbols = sum(c.reading is not None and c.reading.symbol != NONE for c in chars)
        self.alarms.append(alarm)
        for s in self.sinks:
            try:
                s.emit(alarm)
            except OSError as e:  # e.g. the alarm log's disk is full: the other sinks still carry it
                self.log(f"alarm {aid} not written to {type(s).__name__} ({e}); the other sinks still get it")

    def finish(self, t: float | None = None) -> None:
        """End of the stream: close what is open."""
        t = t if t is not None else (self.last_lit or self.last_t) + self.message_gap_s
        if self.char_tracks:
            self._close_char()
        if self.message is not None:
            self._close_message(max(t, self.last_t))

    def summary(self) -> dict:
        """Frames seen, frames skipped, frames moved back onto the view (a shaking camera), alarms raised, the
        messages read."""
        return {"frames": self.frames, "skipped_frames": self.skipped, "stabilised_frames": self.stabilised,
                "alarms": len(self.alarms), "messages": [m.text for m in self.messages]}
