"""Flight plans: text -> glyph strokes -> a timed 3-D path with the LED on while a stroke is painted.

World frame (the camera's view): x to the right, y away from the camera, z up; letters are painted in the
x-z plane at y = 0. Each stroke is cut only at its sharp corners (the drone stops there); gentle bends are
rounded and flown through at the speed their curvature allows; every rest-to-rest move is then smoothed in
time so the motion is jerk-continuous, and checked numerically against v_max and a_max (see "the time law").
In the `inplace` layout the LED is off CHAR_GAP_S between characters and never longer than
PEN_UP_DARK_MAX_S inside one, so a camera can cut the message into characters by darkness alone.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import glyphs as G
from .errors import InputError
from .fileio import as_array, atomic_write_text, read_json

RATE_HZ = 100.0
DEFAULT_VOLUME = {"min": [-2.5, -2.5, 0.0], "max": [2.5, 2.5, 5.0]}
CORNER_DEG = 50.0            # a vertex turning more than this is a corner: the drone stops there
STROKE_HOLD_S = 0.15         # LED on at rest at the end of each stroke
LATERAL_SHARE = 0.75         # share of a_max that curves may use as centripetal acceleration
SMOOTH_BOXES_S = (0.10, 0.05)  # time-smoothing kernels: jerk-continuous motion
SMOOTH_REACH_S = 0.15        # how far in time the smoothing mixes speeds
PATH_STEP_M = 0.002
PEN_UP_DARK_MAX_S = 1.4      # inplace: no pen-up inside a character may keep the LED off longer (station cuts at 1.6 s)
CHAR_GAP_S = 2.0  # LED off between characters, longer than any pen-up inside one, so a camera can cut the message in time
LIMIT_TOLERANCE = 0.01


@dataclass(frozen=True)
class FlightPlan:
    """A timed path: `t` (M,) s, `xyz` (M,3) m, `rgb` (M,3) 0..1 (all zero = LED off), what it paints."""

    t: np.ndarray
    xyz: np.ndarray
    rgb: np.ndarray
    text: str
    limits: dict
    chars: tuple = field(default=())  # ({"symbol": "S", "t0": .., "t1": ..}, ...) painting time of each char

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def led_on(self) -> np.ndarray:
        return self.rgb.max(axis=1) > 0

    def to_json(self) -> dict:
        return {"text": self.text, "limits": self.limits, "chars": list(self.chars),
                "t": self.t.tolist(), "xyz": self.xyz.tolist(), "rgb": self.rgb.tolist()}

    @classmethod
    def from_json(cls, d, source: str = "plan") -> "FlightPlan":
        """Build a plan from JSON, refusing one that breaks its geofence or its speed/acceleration limits."""
        if not isinstance(d, dict):
            raise InputError(f"{source}: a flight plan is a JSON object with keys t, xyz, rgb, text, limits")
        missing = [k for k in ("t", "xyz", "rgb", "text", "limits") if k not in d]
        if missing:
            raise InputError(f"{source}: flight plan lacks key(s) {', '.join(missing)}")
        t = as_array(d["t"], (), "t", source)
        xyz = as_array(d["xyz"], (3,), "xyz", source)
        rgb = as_array(d["rgb"], (3,), "rgb", source)
        if not (len(t) == len(xyz) == len(rgb)) or len(t) < 2:
            raise InputError(f"{source}: t, xyz and rgb must have the same length (>= 2)")
        limits = check_limits(d["limits"], source)
        if not isinstance(d["text"], str):
            raise InputError(f"{source}: text must be a string, got {d['text']!r}")
        plan = cls(t=t, xyz=xyz, rgb=rgb, text=d["text"], limits=limits, chars=_check_chars(d.get("chars"), source))
        validate(plan, source)
        return plan

    def save(self, path) -> Path:
        return atomic_write_text(path, json.dumps(self.to_json()))

    @classmethod
    def load(cls, path) -> "FlightPlan":
        return cls.from_json(read_json(path, "flight plan"), source=str(path))


def _check_chars(chars, source: str) -> tuple:
    """The plan's characters: objects with a symbol and the painting times t0 <= t1."""
    if chars is None:
        return ()
    if not isinstance(chars, list):
        raise InputError(f"{source}: chars must be a list of {{symbol, t0, t1}}")
    for i, c in enumerate(chars):
        ok = isinstance(c, dict) and isinstance(c.get("symbol"), str) and all(
            isinstance(c.get(k), (int, float)) and not isinstance(c.get(k), bool) and np.isfinite(c[k])
            for k in ("t0", "t1"))
        if not ok or c["t0"] > c["t1"]:
            raise InputError(f"{source}: chars[{i}] must be {{symbol: str, t0: number, t1: number >= t0}}")
    return tuple(chars)


def check_limits(limits, source: str = "plan") -> dict:
    """Validate a limits object {"v_max", "a_max", "volume": {"min", "max"}} and fill in the default volume."""
    if not isinstance(limits, dict):
        raise InputError(f"{source}: 'limits' must be an object with v_max and a_max")
    out = {}
    for k in ("v_max", "a_max"):
        try:
            v = float(limits[k])
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{source}: limits.{k} must be a positive number") from None
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"{source}: limits.{k} must be a positive number, got {limits[k]!r}")
        out[k] = v
    out["volume"] = check_volume(limits.get("volume", DEFAULT_VOLUME), source)
    return out


def check_volume(vol, source: str = "plan", name: str = "limits.volume") -> dict:
    """Validate a flight volume {"min": [x,y,z], "max": [x,y,z]} (max above min on every axis)."""
    try:
        lo, hi = np.asarray(vol["min"], float), np.asarray(vol["max"], float)
        assert lo.shape == hi.shape == (3,) and np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    except (KeyError, TypeError, ValueError, AssertionError):
        raise InputError(f"{source}: {name} must be {{'min': [x,y,z], 'max': [x,y,z]}}") from None
    if np.any(hi <= lo):
        raise InputError(f"{source}: {name} max must be above min on every axis")
    return {"min": lo.tolist(), "max": hi.tolist()}


def kinematics(t: np.ndarray, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Speed and acceleration magnitude along a sampled path (central differences)."""
    v = np.gradient(xyz, t, axis=0)
    a = np.gradient(v, t, axis=0)
    return np.linalg.norm(v, axis=1), np.linalg.norm(a, axis=1)


def check_geofence(plan: FlightPlan, volume: dict, source: str = "plan", whose: str = "the") -> None:
    """Raise `InputError` if any point of the plan lies outside `volume` ({"min": [x,y,z], "max": [...]})."""
    lo, hi = np.asarray(volume["min"], float), np.asarray(volume["max"], float)
    out = np.any((plan.xyz < lo - 1e-9) | (plan.xyz > hi + 1e-9), axis=1)
    if out.any():
        i = int(np.argmax(out))
        raise InputError(f"{source}: the plan leaves {whose} flight volume {lo.tolist()}..{hi.tolist()} at "
                         f"t={plan.t[i]:.2f}s, point {np.round(plan.xyz[i], 3).tolist()}; refusing to fly it")


def validate(plan: FlightPlan, source: str = "plan") -> None:
    """Raise `InputError` if the plan leaves its flight volume or exceeds its limits anywhere."""
    if np.any(np.diff(plan.t) <= 0):
        raise InputError(f"{source}: times must increase strictly")
    if np.any(plan.rgb < 0) or np.any(plan.rgb > 1):
        raise InputError(f"{source}: LED colours must lie in 0..1")
    check_geofence(plan, plan.limits["volume"], source)
    speed, acc = kinematics(plan.t, plan.xyz)
    tol = 1 + LIMIT_TOLERANCE
    if speed.max() > plan.limits["v_max"] * tol:
        raise InputError(f"{source}: speed {speed.max():.2f} m/s exceeds v_max {plan.limits['v_max']} m/s")
    if acc.max() > plan.limits["a_max"] * tol:
        raise InputError(f"{source}: acceleration {acc.max():.2f} m/s^2 exceeds a_max {plan.limits['a_max']} m/s^2")


# --- the time law ---------------------------------------------------------------------------------
#
# Each rest-to-rest move (a pen-down piece between sharp corners, or a pen-up hop) is planned in three steps:
# 1. geometry: the polyline with its gentle vertices rounded by tangent circular fillets (sharp corners, where
#    the direction turns by more than CORNER_DEG, end the move: the drone stops there instead of cutting it);
# 2. a curvature-aware speed profile along the arc length: v(s) <= v_max and v^2 kappa <= LATERAL_SHARE a_max
#    (slow in tight curves), tangential acceleration within what the lateral part leaves of a_max, found by
#    forward and backward passes (time-optimal under those limits);
# 3. smoothing in time: the sampled 3-D positions are convolved with two box kernels, which makes the motion
#    jerk-continuous (rest-to-rest with zero acceleration at both ends) and, as the kernels are positive with
#    unit mass, can never raise the peak speed or the peak acceleration magnitude.
# `painter.export.crazyflie_pieces` then fits 7th-order polynomial pieces (the Crazyflie's format) to it.

def _vertex_turns(p: np.ndarray) -> np.ndarray:
    d = np.diff(p, axis=0)
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return np.degrees(np.arccos(np.clip(np.sum(d[:-1] * d[1:], axis=1), -1, 1)))


def _dedupe(p: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > eps])
    return p[keep]


def _split_at_corners(p: np.ndarray, corner_deg: float = CORNER_DEG) -> list[np.ndarray]:
    """Cut a polyline where it turns by more than `corner_deg`: the drone stops there instead of cutting it."""
    p = _dedupe(p)
    if len(p) < 3:
        return [p]
    cuts = [i + 1 for i in np.nonzero(_vertex_turns(p) > corner_deg)[0]]
    pieces, start = [], 0
    for c in cuts + [len(p) - 1]:
        if c > start:
            pieces.append(p[start:c + 1])
        start = c
    return pieces


def _filleted_path(p: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ~`step` metres along polyline `p` with its inner vertices rounded by tangent circular
    fillets, and the curvature (1/m) at each point. A fillet uses at most half of each adjacent edge."""
    p = _dedupe(p)
    if len(p) < 2:
        return p[:1], np.zeros(1)
    edges = np.diff(p, axis=0)
    elen = np.linalg.norm(edges, axis=1)
    u = edges / elen[:, None]
    pts, kap = [p[0][None]], [np.zeros(1)]
    cur = p[0]
    for i in range(1, len(p) - 1):
        a, b = u[i - 1], u[i]
        theta = float(np.arccos(np.clip(np.dot(a, b), -1, 1)))
        d = 0.5 * min(elen[i - 1], elen[i])
        if theta < 1e-4:
            continue
        t_in, t_out = p[i] - a * d, p[i] + b * d
        _line(pts, kap, cur, t_in, step)
        r = d / np.tan(theta / 2)
        n_in = b - a * np.dot(a, b)
        n_in /= np.linalg.norm(n_in)  # towards the centre of the fillet
        centre = t_in + n_in * r
        m = max(2, int(np.ceil(r * theta / step)))
        ang = np.linspace(0, theta, m + 1)[1:]
        arc = centre + (-n_in[None] * np.cos(ang)[:, None] + a[None] * np.sin(ang)[:, None]) * r
        pts.append(arc)
        kap.append(np.full(m, 1.0 / r))
        cur = t_out
    _line(pts, kap, cur, p[-1], step)
    return np.vstack(pts), np.concatenate(kap)


def _line(pts: list, kap: list, a: np.ndarray, b: np.ndarray, step: float) -> None:
    n = int(np.ceil(np.linalg.norm(b - a) / step))
    if n >= 1:
        s = np.linspace(0, 1, n + 1)[1:]
        pts.append(a + (b - a) * s[:, None])
        kap.append(np.zeros(n))


def _speed_profile(path: np.ndarray, kappa: np.ndarray, v_max: float, a_max: float, share: float) -> np.ndarray:
    """Fastest speed at each path point that starts and ends at rest, keeps v <= v_max, the lateral
    acceleration v^2 kappa <= share * a_max and the total acceleration within a_max."""
    ds = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cap = np.minimum(v_max, np.sqrt(share * a_max / np.maximum(kappa, 1e-9)))
    # the time smoothing mixes neighbouring speeds: respect the tightest curve within reach
    reach = int(np.ceil(SMOOTH_REACH_S * v_max / max(float(np.median(ds)) if len(ds) else 1.0, 1e-6)))
    if reach > 0 and len(cap) > 1:
        from scipy.ndimage import minimum_filter1d
        cap = minimum_filter1d(cap, 2 * reach + 1, mode="nearest")
    cap[0] = cap[-1] = 0.0
    v = cap.copy()
    for order in (range(1, len(v)), range(len(v) - 2, -1, -1)):
        for j in order:
            k = j - 1 if order.step == 1 else j + 1
            lat = min(v[k] ** 2 * kappa[k], a_max)
            at = np.sqrt(max(a_max**2 - lat**2, (0.3 * a_max) ** 2))
            v[j] = min(v[j], np.sqrt(v[k] ** 2 + 2 * at * ds[min(j, k)]))
    return v


def _box_smooth(p: np.ndarray) -> np.ndarray:
    """Convolve a rest-to-rest sampled path with the smoothing boxes; it grows by their length, ends at rest."""
    for width in SMOOTH_BOXES_S:
        n = max(1, int(round(width * RATE_HZ)))
        if n == 1:
            continue
        padded = np.vstack([np.repeat(p[:1], n - 1, axis=0), p, np.repeat(p[-1:], n - 1, axis=0)])
        k = np.ones(n) / n
        p = np.column_stack([np.convolve(padded[:, j], k, mode="valid") for j in range(p.shape[1])])
    return p


def _move(p: np.ndarray, v_max: float, a_max: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth rest-to-rest traversal of polyline `p` within the limits; returns (times from 0, points) at
    RATE_HZ. Checked numerically; where a check fails the move is replanned with more margin."""
    p = _dedupe(np.asarray(p, float))
    if len(p) < 2 or np.linalg.norm(p[-1] - p[0]) + np.linalg.norm(np.diff(p, axis=0), axis=1).sum() < 1e-6:
        return np.array([0.0]), p[:1]
    path, kappa = _filleted_path(p, PATH_STEP_M)
    v_lim, a_lim, share = v_max * 0.995, a_max * 0.97, LATERAL_SHARE
    for _ in range(12):
        v = _speed_profile(path, kappa, v_lim, a_lim, share)
        ds = np.linalg.norm(np.diff(path, axis=0), axis=1)
        s = np.concatenate([[0], np.cumsum(ds)])
        tj = np.concatenate([[0], np.cumsum(2 * ds / np.maximum(v[1:] + v[:-1], 1e-9))])
        n = int(np.ceil(tj[-1] * RATE_HZ)) + 1
        tt = np.arange(n) / RATE_HZ
        sk = np.interp(tt, tj, s)
        raw = np.column_stack([np.interp(sk, s, path[:, j]) for j in range(3)])
        pts = _box_smooth(raw)
        pts[0], pts[-1] = p[0], p[-1]
        tt = np.arange(len(pts)) / RATE_HZ
        speed, acc = kinematics(tt, pts)
        if speed.max() <= v_max * 0.99 and acc.max() <= a_max * 0.98:  # a margin for the polynomial fit
            return tt, pts
        v_lim, a_lim, share = v_lim * 0.97, a_lim * 0.93, share * 0.9
    return tt, pts


def _hold(point: np.ndarray, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    n = max(1, int(round(seconds * RATE_HZ)))
    return np.arange(1, n + 1) / RATE_HZ, np.repeat(point[None], n, axis=0)


def _glyph_strokes_3d(name: str, height: float, x0: float, base: float, font: str) -> list[np.ndarray]:
    g = G.glyph(name, font)
    strokes = []
    for s in g.strokes:
        x = x0 + s[:, 0] * height
        z = base + s[:, 1] * height
        strokes.append(np.column_stack([x, np.zeros_like(x), z]))
    return strokes


def plan_text(text: str, *, height: float = 1.0, v_max: float = 1.0, a_max: float = 2.0,
              layout: str = "inplace", color=(1.0, 1.0, 1.0), base: float = 1.0,
              volume: dict | None = None, font: str = G.DEFAULT_FONT) -> FlightPlan:
    """Plan a message: each character's strokes painted with the LED on, pen-up moves with it off.

    `inplace` paints every character at the same spot (LED off >= 1 s between them); `row` side by side.
    Raises `InputError` if the plan would leave the flight volume.
    """
    if layout not in ("inplace", "row"):
        raise InputError(f"layout must be 'inplace' or 'row', got {layout!r}")
    for name, v in (("height", height), ("v-max", v_max), ("a-max", a_max)):
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"--{name} must be a positive number, got {v}")
    color = np.asarray(color, dtype=float)
    if color.shape != (3,) or np.any(color < 0) or np.any(color > 1) or color.max() == 0:
        raise InputError("colour must be three numbers in 0..1, not all zero")
    limits = check_limits({"v_max": v_max, "a_max": a_max, "volume": volume or DEFAULT_VOLUME})
    tokens = [tok for tok in G.tokenize(text)]
    if not any(tok != " " for tok in tokens):
        raise InputError("nothing to paint: the text has no letters, digits or signs")

    # where each character goes
    placed, x = [], 0.0
    for tok in tokens:
        if tok == " ":
            x += 0.5 * height
            placed.append((tok, None))
            continue
        w = G.glyph(tok, font).width * height
        x0 = -w / 2 if layout == "inplace" else x
        placed.append((tok, _glyph_strokes_3d(tok, height, x0, base, font)))
        x += w + 0.3 * height
    if layout == "row":  # centre the row on x = 0
        shift = -(x - 0.3 * height) / 2
        placed = [(tok, None if st is None else [s + [shift, 0, 0] for s in st]) for tok, st in placed]

    ts, ps, cs, chars = [np.array([0.0])], None, [], []
    first = next(st for _, st in placed if st)[0][0]
    ps = [first[None]]
    cs = [np.zeros((1, 3))]
    now = 0.0

    def append(tt, pts, on):
        nonlocal now
        if len(tt) <= 1 and tt[-1] == 0:
            return
        keep = tt > 0
        ts.append(now + tt[keep])
        ps.append(pts[keep])
        cs.append(np.repeat((color if on else np.zeros(3))[None], keep.sum(), axis=0))
        now = float(ts[-1][-1])

    tt, pts = _hold(first, 0.5)
    append(tt, pts, False)
    for ci, (tok, strokes) in enumerate(placed):
        if strokes is None:
            tt, pts = _hold(ps[-1][-1], CHAR_GAP_S)
            append(tt, pts, False)
            continue
        if len(chars) > 0:  # LED off >= CHAR_GAP_S before a new character
            t_off0 = now
            tt, pts = _move(np.vstack([ps[-1][-1], strokes[0][0]]), v_max, a_max)
            append(tt, pts, False)
            if now - t_off0 < CHAR_GAP_S:
                tt, pts = _hold(ps[-1][-1], CHAR_GAP_S - (now - t_off0))
                append(tt, pts, False)
        t0 = now
        for k, stroke in enumerate(strokes):
            if k > 0:
                tt, pts = _move(np.vstack([ps[-1][-1], stroke[0]]), v_max, a_max)
                if layout == "inplace" and tt[-1] > PEN_UP_DARK_MAX_S:
                    raise InputError(
                        f"a pen-up inside {tok!r} would keep the LED off {tt[-1]:.2f} s at letter height {height} m, "
                        f"longer than the {PEN_UP_DARK_MAX_S} s allowed inside a character (the camera station cuts "
                        f"characters at darkness); use a smaller --height or a higher --v-max/--a-max")
                append(tt, pts, False)
            for piece in _split_at_corners(stroke):
                tt, pts = _move(piece, v_max, a_max)
                append(tt, pts, True)
            tt, pts = _hold(ps[-1][-1], STROKE_HOLD_S)
            append(tt, pts, True)
        chars.append({"symbol": tok, "t0": round(t0, 4), "t1": round(now, 4)})
    tt, pts = _hold(ps[-1][-1], 0.5)
    append(tt, pts, False)

    t = np.concatenate(ts)
    xyz = np.vstack(ps)
    rgb = np.vstack(cs)
    plan = FlightPlan(t=np.round(t, 6), xyz=xyz, rgb=rgb, text=text, limits=limits, chars=tuple(chars))
    validate(plan, f"plan for {text!r}")
    return plan
