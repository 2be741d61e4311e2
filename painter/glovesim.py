"""Glove simulator: a person draws a symbol in the air wearing the IMU glove; we record the MPU-6050.

Physical chain: the glyph's strokes (as the person draws them) -> hand path in a vertical plane in front
of the body (size, slant, speed of this user) -> minimum-jerk timing per stroke with pauses -> hand
acceleration -> plus gravity, seen through the wrist's rotation during the gesture and the way the glove
sits on the hand -> MPU-6050 scale error, bias, noise, +-2 g clipping, int16 quantisation at ~50 Hz.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from . import glyphs as G
from .glove import COUNTS_PER_G, ImuRecording

GRAVITY = 9.81


@dataclass(frozen=True)
class GloveUser:
    """How one person draws and wears the glove."""

    size_m: float            # letter height in the air
    speed: float             # stroke speed factor (1 = average)
    slant_deg: float         # italic slant of the letterform
    aspect: float            # width / height stretch
    mount_rpy_deg: tuple     # how the glove sits on the hand (sensor vs. hand frame)
    wrist_gain: float        # how much the wrist turns with the hand's motion (rad per m)
    bias_g: tuple            # accelerometer bias per axis
    scale: tuple             # accelerometer scale error per axis
    noise_g: float           # white noise
    rate_hz: float           # sampling rate
    pause_s: float           # pause between strokes

    def to_json(self) -> dict:
        return asdict(self)


def random_user(rng: np.random.Generator) -> GloveUser:
    """A plausible person: sizes 20-60 cm, speeds, slants, glove fits and sensor errors."""
    return GloveUser(
        size_m=float(rng.uniform(0.2, 0.6)),
        speed=float(rng.uniform(0.7, 1.4)),
        slant_deg=float(rng.normal(0, 8)),
        aspect=float(rng.uniform(0.8, 1.25)),
        mount_rpy_deg=tuple(float(x) for x in rng.normal(0, [12, 12, 15])),
        wrist_gain=float(rng.uniform(0.5, 2.0)),
        bias_g=tuple(float(x) for x in rng.normal(0, 0.02, 3)),
        scale=tuple(float(x) for x in rng.normal(1, 0.02, 3)),
        noise_g=float(rng.uniform(0.005, 0.02)),
        rate_hz=float(rng.uniform(47, 53)),
        pause_s=float(rng.uniform(0.02, 0.12)),
    )


def _min_jerk_path(points: np.ndarray, duration: float, rate: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    n = max(2, int(round(duration * rate)))
    tau = np.linspace(0, 1, n)
    u = (10 * tau**3 - 15 * tau**4 + 6 * tau**5) * s[-1]
    return np.column_stack([np.interp(u, s, points[:, k]) for k in range(points.shape[1])])


def hand_path(symbol: str, user: GloveUser, rng: np.random.Generator, rate: float = 200.0) -> np.ndarray:
    """The hand's 2-D path (x right, y up, metres) sampled at `rate`, pen-up moves included."""
    g = G.glyph(symbol)
    shear = np.tan(np.radians(user.slant_deg))
    out = []
    prev = None
    for stroke in g.strokes:
        p = stroke.copy()
        p[:, 0] = (p[:, 0] + shear * p[:, 1]) * user.aspect
        p = p * user.size_m + rng.normal(0, 0.01 * user.size_m, p.shape)  # hand-drawn wobble
        if prev is not None:
            hop = np.vstack([prev, p[0]])
            d = np.linalg.norm(p[0] - prev)
            out.append(_min_jerk_path(hop, max(0.12, 0.5 * d / (user.speed * 0.8)), rate))
        length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        dur = max(0.2, length / (user.speed * 0.9)) * rng.uniform(0.9, 1.1)
        out.append(_min_jerk_path(p, dur, rate))
        out.append(np.repeat(p[-1:], int(user.pause_s * rate), axis=0))
        prev = p[-1]
    return np.vstack(out)


def simulate_gesture(symbol: str, user: GloveUser, rng: np.random.Generator) -> ImuRecording:
    """One recording of `user` drawing `symbol`, as the glove's accelerometer reports it (g)."""
    fine = 200.0
    path = hand_path(symbol, user, rng, fine)
    # clasp timing jitter: the flex sensor starts/stops the recording a little before/after the motion
    lead, tail = rng.uniform(0.0, 0.15, 2)
    path = np.vstack([np.repeat(path[:1], int(lead * fine), 0), path, np.repeat(path[-1:], int(tail * fine), 0)])
    xyz = np.column_stack([path[:, 0], np.zeros(len(path)), path[:, 1]])  # drawing plane x-z, z up
    dt = 1 / fine
    vel = np.gradient(xyz, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    # wrist rotation: the hand tilts as it moves (pitch with height, roll with sideways position)
    centred = xyz - xyz.mean(axis=0)
    angles = np.column_stack([centred[:, 2] * user.wrist_gain, centred[:, 0] * user.wrist_gain * 0.7,
                              centred[:, 0] * user.wrist_gain * 0.3])
    hand = Rotation.from_euler("xyz", angles)
    mount = Rotation.from_euler("xyz", user.mount_rpy_deg, degrees=True)
    # specific force in the world frame (what an accelerometer measures): a - g, with g = (0,0,-9.81)
    f_world = (acc + [0, 0, GRAVITY]) / GRAVITY
    # sensor frame: the paper's glove has the hand's palm down, sensor z up -> world to sensor by hand, mount
    f_sensor = (hand * mount).inv().apply(f_world)
    # resample to the glove's rate
    n = max(10, int(len(path) / fine * user.rate_hz))
    t_fine = np.arange(len(path)) / fine
    t = np.arange(n) / user.rate_hz
    f = np.column_stack([np.interp(t, t_fine, f_sensor[:, k]) for k in range(3)])
    f = f * user.scale + user.bias_g + rng.normal(0, user.noise_g, f.shape)
    counts = np.clip(np.round(f * COUNTS_PER_G), -32768, 32767)
    return ImuRecording(accel=counts / COUNTS_PER_G, rate_hz=user.rate_hz, label=symbol,
                        source=f"synthetic:{symbol}")


def synthetic_dataset(symbols, users: int, per_user: int, seed: int = 0) -> list[ImuRecording]:
    """`per_user` recordings of every symbol by each of `users` random simulated users."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(users):
        user = random_user(rng)
        for s in symbols:
            for _ in range(per_user):
                out.append(simulate_gesture(s, user, rng))
    return out
