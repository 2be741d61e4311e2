"""Glove simulator: a person draws a symbol in the air wearing the IMU glove; we record the MPU-6050.

The physical chain, one step per function:

1. `letterform`: the strokes as *this* person draws the symbol (upper or lower case, stroke order and
   direction variants, slant, width), from the glyph library's Hershey strokes.
2. `hand_trajectory`: the hand's 3-D path in front of the body: the letter 20-60 cm tall in a roughly
   vertical plane; every stroke piece between two corners is a minimum-jerk movement (Flash & Hogan), the
   hand pauses between strokes and travels through the air to the next one; physiological tremor.
3. `hand_attitude`: how the hand is held (fingers pitched down, rolled, yawed) and how the wrist turns as the
   hand moves (pitch with height, roll and yaw with sideways travel, slow wobble), with the way the glove
   sits on this user's hand on top.
4. `simulate_gesture`: specific force (acceleration minus gravity) seen in the sensor frame, MPU-6050 scale
   error, zero-g bias, noise, +-2 g clipping, int16 quantisation, ~50 Hz sampling with loop jitter, and the
   flex sensor's clasp starting and stopping the recording a little before or after the motion.

Non-gestures for training the "not a gesture" answer (`simulate_non_gesture`): shakes, random hand motions,
half letters (clasp released early) and a still hand.
"""
from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from . import glyphs as G
from .glove import COUNTS_PER_G, GYRO_COUNTS_PER_DPS, RAW_MAX, RAW_MIN, ImuRecording

GRAVITY = 9.81
FINE_HZ = 250.0
#: Lower-case forms never used: they are another symbol's form (l = I = 1, i = I with a dot).
_NO_LOWER = {"L", "I"}
NON_GESTURES = ("shake", "random", "half", "still", "wander", "tilt")
NON_GESTURE_STREAM = 3  # salts a non-gesture's random stream apart from the user of the same seed and index
SIM_CHUNK = 50  # users (or non-gestures) a simulation task makes
#: A "wander" is the hand clasped and drifting about for WANDER_S seconds, shapeless: a slow meander (a
#: smoothed random velocity, turning every 0.1-0.5 s) over 5-40 cm. The other kinds last 0.2-2.3 s, and
#: before this kind the shipped network read 46 of 60 such wanders as a letter (arrow, Z, 7).
WANDER_S = (2.0, 5.8)
#: A "tilt" is the wrist turning the clasped hand while the hand stays about where it is: TILT_DEG about a
#: random axis over TILT_S seconds, then held (or turned back). Gravity moves between the sensor's axes as
#: in a letter, with little translation: the sensor swings on a TILT_LEVER_M lever about the axis it turns
#: about, and the hand shifts by up to TILT_SHIFT_M meanwhile. The paper's `imu_data.csv` is 38 s of such
#: tilts; before this kind the shipped network read 31 of 200 as a letter, 24 of them an arrow (an ICAO sign).
TILT_S = (0.4, 3.5)
TILT_DEG = (20.0, 90.0)
TILT_LEVER_M = (0.03, 0.12)
TILT_SHIFT_M = 0.06
#: The share of people who draw at an uneven pace. For them the speed drifts over a letter by up to
#: +-PACE_DRIFT in log speed from the middle to either end. The drift is a habit per symbol: one starts an S
#: slowly and finishes it fast, another opens an L fast. Their speed also wanders within one gesture, with
#: an sd of PACE_WANDER in log speed over about a sixth of the letter. The others keep an even pace.
UNEVEN_PACE_P = 0.3
PACE_DRIFT = 0.7
PACE_WANDER = 0.3
#: When the flex sensor starts and stops the recording, seconds before the motion starts / after it ends
#: (negative: the motion is cut).
CLASP_LEAD_S = (-0.05, 0.1)
CLASP_TAIL_S = (-0.05, 0.1)
#: A person's letters, width over height against the font's (drawn uniformly in this range).
ASPECT = (0.75, 1.3)
#: How the DroneLight glove's board sits on the back of the hand: x to the wrist, y to the right, z up.
BOARD_YAW_DEG = 180.0


@dataclass(frozen=True)
class GloveUser:
    """How one person draws and wears the glove (every number is physical: metres, seconds, degrees, g)."""

    size_m: float            # letter height in the air
    tempo_s: float           # duration of one straight movement a letter-height long
    effort_g: float          # the hand's largest acceleration while drawing (moves needing more are slower)
    slant_deg: float         # italic slant of the letterform
    aspect: float            # width / height stretch
    lower_p: float           # how often this person draws a letter in lower case
    variant_p: float         # how often a symbol is drawn with another stroke order / direction
    style_seed: int          # fixes this person's letterform choices (people are consistent)
    plane_tilt_deg: float    # the drawing plane leans back from vertical
    pitch_deg: float         # fingers pointing down from horizontal (hand pose while drawing)
    roll_deg: float
    yaw_deg: float
    mount_rpy_deg: tuple     # how the glove's board sits on the hand (nominal: x to the wrist, y right, z up)
    approach_m: float        # the hand may still travel to the start point after the clasp
    wrist_pitch_rad_m: float  # wrist pitch per metre of height change
    wrist_roll_rad_m: float   # forearm roll per metre of sideways travel
    wrist_yaw_rad_m: float    # forearm yaw per metre of sideways travel
    wobble_deg: float        # slow attitude wobble
    tremor_g: float          # physiological tremor, acceleration amplitude (8-12 Hz)
    pause_s: float           # pause between strokes
    path_wobble: float       # hand-drawn imprecision of the path, fraction of the letter height
    blend: float             # how much one movement overlaps the next (0: stops at every corner)
    bias_g: tuple            # accelerometer zero-g offset per axis
    scale: tuple             # accelerometer sensitivity error per axis
    noise_g: float           # glove vibration while drawing, white at 50 Hz (plus the sensor's own 4 mg)
    rate_hz: float           # the Arduino loop's sampling rate

    def to_json(self) -> dict:
        return asdict(self)


def random_user(rng: np.random.Generator) -> GloveUser:
    """A plausible person: letters 20-60 cm, tempo and effort, slants, hand poses, glove fits, sensor errors.

    Most of what the accelerometer sees is the hand's translation: the wrist turns only a little as the hand
    travels (real glove recordings integrate twice to the letter's shape), and the glove's board, loosely held
    by the fabric, vibrates (tenths of a g at 50 Hz, far above the MPU-6050's own noise)."""
    u = rng.uniform
    size = float(u(0.2, 0.6))
    # isochrony: people draw big letters faster, so durations vary much less than sizes
    return GloveUser(
        size_m=size, tempo_s=float(u(0.3, 0.9) * (size / 0.4) ** 0.25), effort_g=float(u(0.8, 2.5)),
        slant_deg=float(rng.normal(0, 8)), aspect=float(u(*ASPECT)), lower_p=float(u(0, 0.3)),
        variant_p=float(u(0, 0.5)), style_seed=int(rng.integers(1 << 30)),
        plane_tilt_deg=float(rng.normal(0, 10)), pitch_deg=float(u(-50, 40)), roll_deg=float(rng.normal(0, 15)),
        yaw_deg=float(rng.normal(0, 15)),
        mount_rpy_deg=tuple(float(x) for x in rng.normal(0, [8, 8, 10]) + [0, 0, BOARD_YAW_DEG]),
        wrist_pitch_rad_m=float(u(-0.3, 0.8)), wrist_roll_rad_m=float(u(-0.5, 0.5)),
        wrist_yaw_rad_m=float(u(-0.5, 0.5)), wobble_deg=float(u(0, 3)), tremor_g=float(u(0.002, 0.02)),
        pause_s=float(u(0.0, 0.12)), path_wobble=float(u(0.005, 0.04)), blend=float(u(0.0, 0.6)),
        approach_m=float(u(0, 0.15)), bias_g=tuple(float(x) for x in rng.normal(0, [0.03, 0.03, 0.05])),
        scale=tuple(float(x) for x in rng.normal(1, 0.02, 3)), noise_g=float(u(0.02, 0.12)),
        rate_hz=float(u(46, 55)),
    )


def _unit_height(strokes: list[np.ndarray]) -> list[np.ndarray]:
    pts = np.vstack(strokes)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    h = max(hi[1] - lo[1], 0.25 * (hi[0] - lo[0]), 1e-6)
    return [(s - lo) / h for s in strokes]


def letterform(symbol: str, user: GloveUser, rng: np.random.Generator) -> list[np.ndarray]:
    """The strokes as this person draws `symbol`: unit height, slanted and stretched, in drawing order."""
    name = G.glyph(symbol).name
    style = np.random.default_rng([user.style_seed, zlib.crc32(name.encode())])
    lower = len(name) == 1 and name.isalpha() and name not in _NO_LOWER and style.random() < user.lower_p
    strokes = G._order_strokes(G._hershey_glyph(name.lower(), G.DEFAULT_FONT)) if lower else list(G.glyph(name).strokes)
    strokes = [s.copy() for s in strokes]
    flip = rng.random() < 0.1  # even a consistent writer sometimes draws it another way
    out = []
    for s in strokes:
        if np.linalg.norm(s[0] - s[-1]) < 0.05 and len(s) > 4 and (style.random() < user.variant_p) != flip:
            k = int(style.integers(1, len(s) - 1))  # a closed loop started elsewhere (O from the bottom)
            s = np.vstack([s[k:], s[1:k + 1]])
        if (style.random() < user.variant_p) != flip:
            s = s[::-1].copy()                       # a stroke drawn the other way round
        out.append(s)
    strokes = out
    if len(strokes) > 1 and (style.random() < 0.5 * user.variant_p) != flip:
        k = int(style.integers(1, len(strokes)))
        strokes.insert(0, strokes.pop(k))            # another stroke first
    strokes = _unit_height(strokes)
    shear = np.tan(np.radians(user.slant_deg))
    return [np.column_stack([(s[:, 0] + shear * s[:, 1]) * user.aspect, s[:, 1]]) for s in strokes]


def _resample_polyline(p: np.ndarray, step: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    if s[-1] < 1e-9:
        return p[:1].copy()
    u = np.linspace(0, s[-1], max(2, int(np.ceil(s[-1] / step)) + 1))
    return np.column_stack([np.interp(u, s, p[:, k]) for k in range(p.shape[1])])


def _split_at_corners(p: np.ndarray, max_turn_deg: float = 55.0) -> list[np.ndarray]:
    """Cut a stroke where its direction turns sharply: the hand stops there and starts a new movement."""
    if len(p) < 3:
        return [p]
    d = np.diff(p, axis=0)
    ang = np.degrees(np.arctan2(d[:, 2], d[:, 0]))  # in the drawing plane (x right, z up)
    turn = np.abs((np.diff(ang) + 180) % 360 - 180)
    cuts = [i + 1 for i in np.flatnonzero(turn > max_turn_deg)]
    bounds = [0] + cuts + [len(p) - 1]
    return [p[a:b + 1] for a, b in zip(bounds, bounds[1:]) if b > a]


def _min_jerk_course(tau: np.ndarray) -> np.ndarray:
    """The minimum-jerk time course (Flash & Hogan): the share of the way done at time share `tau` (0..1)."""
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def _min_jerk(points: np.ndarray, duration: float, rate: float) -> np.ndarray:
    """Travel along `points` with the minimum-jerk time course (rest to rest): straight moves."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    n = max(2, int(round(duration * rate)))
    u = _min_jerk_course(np.linspace(0, 1, n)) * s[-1]
    return np.column_stack([np.interp(u, s, points[:, k]) for k in range(points.shape[1])])


def _power_law(points: np.ndarray, duration: float, rate: float) -> np.ndarray:
    """Travel along a curved piece with the two-thirds power law (speed ~ curvature^(-1/3)), starting and
    ending at rest with minimum-jerk-like ramps: how people draw curves. The hand plans a smooth curve: the
    font's polygon is rounded over a few centimetres and the speed changes over a tenth of the piece."""
    if len(points) < 5:
        return _min_jerk(points, duration, rate)
    ends = points[[0, -1]]
    points = gaussian_filter1d(points, 3.0, axis=0, mode="nearest")
    points[[0, -1]] = ends
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    if s[-1] < 1e-6 or np.any(seg < 1e-9):
        return _min_jerk(points, duration, rate)
    d1 = np.gradient(points, s, axis=0)
    d2 = np.gradient(d1, s, axis=0)
    curv = np.linalg.norm(np.cross(d1, d2), axis=1) / np.maximum(np.linalg.norm(d1, axis=1) ** 3, 1e-9)
    width = max(3.0, 0.08 * len(points))
    v = np.exp(gaussian_filter1d(np.log(np.clip(curv, 1.0 / s[-1], None) ** (-1.0 / 3.0)), width, mode="nearest"))
    # from rest and back to rest as a minimum-jerk start does: distance ~ t^3 there, so speed ~ distance^(2/3)
    # (a ramp in distance that starts flatter than that leaves the hand creeping near the ends for a long time
    # and then jerking into motion)
    ramp = np.clip(np.minimum(s, s[-1] - s) / (0.15 * s[-1]), 0, 1)
    v = v * np.maximum(ramp, 1e-4) ** (2.0 / 3.0)
    t = np.concatenate([[0], np.cumsum(seg / (0.5 * (v[1:] + v[:-1])))])
    t = t * duration / t[-1]
    n = max(2, int(round(duration * rate)))
    tq = np.linspace(0, duration, n)
    return np.column_stack([np.interp(tq, t, points[:, k]) for k in range(points.shape[1])])


def _peak_accel(traj: np.ndarray, rate: float) -> float:
    """The largest hand acceleration (m/s^2) along a trajectory, after the arm's low-pass."""
    smooth = gaussian_filter1d(traj, 0.02 * rate, axis=0, mode="nearest")
    acc = np.gradient(np.gradient(smooth, axis=0), axis=0) * rate**2
    return float(np.linalg.norm(acc, axis=1).max())


def _move(piece: np.ndarray, duration: float, rate: float, max_accel: float = np.inf) -> np.ndarray:
    """A straight piece is one minimum-jerk move; a curved one follows the power law. A move that would need
    more than `max_accel` (m/s^2, the user's effort) is slowed down: acceleration scales with 1/duration^2."""
    length = np.linalg.norm(np.diff(piece, axis=0), axis=1).sum()
    chord = np.linalg.norm(piece[-1] - piece[0])
    law = _min_jerk if chord > 0.97 * length else _power_law
    traj = law(piece, duration, rate)
    peak = _peak_accel(traj, rate) if len(traj) > 4 else 0.0
    if peak > max_accel:
        traj = law(piece, duration * np.sqrt(peak / max_accel), rate)
    return traj


def _superpose(moves, blend: float, rate: float) -> np.ndarray:
    """Join movements as overlapping submovements (Flash & Henis): the next one starts before the last ends
    (by `blend` of its duration), so a fluent writer does not stop at every corner."""
    starts, t = [], 0.0
    for traj, pause in moves:
        starts.append(int(round(t * rate)))
        dur = len(traj) / rate
        t += dur * (1 - blend) + (pause if blend < 0.2 else 0.0)
    n = max(s + len(m) for s, (m, _) in zip(starts, moves))
    xyz = np.repeat(moves[0][0][:1], n, axis=0)
    for s0, (traj, _) in zip(starts, moves):
        disp = traj - traj[0]
        xyz[s0:s0 + len(traj)] += disp
        xyz[s0 + len(traj):] += disp[-1]
    return xyz


def _change_pace(xyz: np.ndarray, pace: float, rng: np.random.Generator, rate: float,
                 max_accel: float = np.inf) -> np.ndarray:
    """The same path at another pace: the hand's speed drifts by exp(2 * pace) from the start of the letter to
    its end (pace > 0: a slow, careful start and a fast finish), plus a slow random wander of the speed (sd
    PACE_WANDER in log speed), the duration unchanged. The path is retimed before it is differentiated, so a
    quickened part brings the larger accelerations it needs (~ speed^2); if that is more than `max_accel`
    (m/s^2), the whole letter is drawn more slowly, as `_move` slows a single movement."""
    n = len(xyz)
    if n < 8:
        return xyz
    wander = gaussian_filter1d(rng.normal(0, 1, n), 0.15 * n, mode="nearest")
    log_speed = pace * np.linspace(-1, 1, n) + PACE_WANDER * wander / (wander.std() + 1e-12)
    dt = np.exp(-log_speed)
    dt /= dt.mean()
    t = np.concatenate([[0], np.cumsum(0.5 * (dt[1:] + dt[:-1]))])

    def retimed(stretch: float) -> np.ndarray:
        grid = np.arange(0, t[-1] * stretch, 1.0) / stretch
        return np.column_stack([np.interp(grid, t, xyz[:, k]) for k in range(xyz.shape[1])])

    out = retimed(1.0)
    peak = _peak_accel(out, rate)
    return retimed(np.sqrt(peak / max_accel)) if peak > max_accel else out


def hand_trajectory(strokes: list[np.ndarray], user: GloveUser, rng: np.random.Generator,
                    rate: float = FINE_HZ, pace: float | None = None) -> np.ndarray:
    """The hand's path (N,3) in metres, world frame x right, y forward, z up, sampled at `rate`.

    Timing follows quasi-isochrony: a movement of length L lasts tempo * sqrt(L / letter height), so a
    letter takes about a second or two whatever its size (bigger letters are drawn faster). With `pace`
    (`_pace_habit`), the speed drifts over the letter and wanders (`_change_pace`)."""
    size = user.size_m * rng.uniform(0.9, 1.1)
    tempo = user.tempo_s * rng.uniform(0.85, 1.15)
    a_max = user.effort_g * GRAVITY * rng.uniform(0.85, 1.15)

    def duration(length: float, factor: float = 1.0) -> float:
        return max(0.1, factor * tempo * np.sqrt(length / size))

    moves, prev = [], None  # (trajectory from rest to rest, pause after it)
    if rng.random() < 0.5 and user.approach_m > 0.01:  # clasped before reaching the first point
        first = np.array([strokes[0][0, 0] * size, 0, strokes[0][0, 1] * size])
        d = rng.normal(0, 1, 3) * [1, 0.3, 1] + [0, 0, -1]
        prev = first + user.approach_m * rng.uniform(0.3, 1) * d / np.linalg.norm(d)
    for stroke in strokes:
        p = _resample_polyline(stroke * size, 0.01)
        p3 = np.column_stack([p[:, 0], np.zeros(len(p)), p[:, 1]])
        if prev is not None:  # travel through the air to the next stroke, a little off the plane, quickly
            mid = (prev + p3[0]) / 2 + [0, -rng.uniform(0.0, 0.04), 0]
            hop = _resample_polyline(np.vstack([prev, mid, p3[0]]), 0.01)
            d = np.linalg.norm(p3[0] - prev)
            moves.append((_move(hop, duration(d, 0.7), rate, 1.3 * a_max), user.pause_s * rng.uniform(0, 1.5)))
        for piece in _split_at_corners(p3):
            length = np.linalg.norm(np.diff(piece, axis=0), axis=1).sum()
            moves.append((_move(piece, duration(length), rate, a_max), rng.uniform(0.0, 0.03)))
        prev = p3[-1]
    xyz = _superpose(moves, user.blend * rng.uniform(0.7, 1.3), rate)
    if pace is not None:
        xyz = _change_pace(xyz, pace, rng, rate, max(_peak_accel(xyz, rate), 1.3 * a_max))
    wob = gaussian_filter1d(rng.normal(0, 1, xyz.shape), 0.12 * rate, axis=0, mode="nearest")
    xyz = xyz + wob * [1, 0.5, 1] * (user.path_wobble * size / (wob.std(axis=0) + 1e-12))  # hand-drawn imprecision
    xyz = gaussian_filter1d(xyz, 0.02 * rate, axis=0, mode="nearest")  # the arm is a low-pass
    t = np.arange(len(xyz)) / rate
    f_tremor = rng.uniform(8, 12)
    amp = user.tremor_g * GRAVITY / (2 * np.pi * f_tremor) ** 2
    xyz = xyz + amp * np.sin(2 * np.pi * f_tremor * t[:, None] + rng.uniform(0, 2 * np.pi, 3))
    tilt = Rotation.from_euler("x", user.plane_tilt_deg, degrees=True)  # plane leans back
    return tilt.apply(xyz - xyz.mean(axis=0))


# hand frame: x along the fingers (forward), y to the left, z out of the back of the hand (up)
_HAND_TO_WORLD = Rotation.from_matrix([[0, -1, 0], [1, 0, 0], [0, 0, 1]])


def hand_attitude(xyz: np.ndarray, user: GloveUser, rng: np.random.Generator, rate: float = FINE_HZ) -> Rotation:
    """Sensor-to-world rotation at every sample: hand pose, wrist turning with the motion, glove fit."""
    n = len(xyz)
    wob = gaussian_filter1d(rng.normal(0, 1, (n, 3)), 0.25 * rate, axis=0, mode="nearest")
    wob = np.radians(user.wobble_deg) * wob / (wob.std(axis=0) + 1e-9)
    x, z = xyz[:, 0], xyz[:, 2]
    yaw = np.radians(user.yaw_deg) + user.wrist_yaw_rad_m * x + wob[:, 0]
    pitch = np.radians(user.pitch_deg) + user.wrist_pitch_rad_m * z + wob[:, 1]
    roll = np.radians(user.roll_deg) + user.wrist_roll_rad_m * x + wob[:, 2]
    # hand frame: yaw about world up, then pitch about the hand's y (fingers down), then roll about x
    hand = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))
    mount = Rotation.from_euler("xyz", user.mount_rpy_deg, degrees=True)
    return _HAND_TO_WORLD * hand * mount


def _record(xyz: np.ndarray, attitude: Rotation, user: GloveUser, rng: np.random.Generator, label, source,
            rate: float = FINE_HZ) -> ImuRecording:
    """What the MPU-6050 on the glove reports while the hand follows `xyz` with `attitude`."""
    dt = 1 / rate
    acc = np.gradient(np.gradient(xyz, dt, axis=0), dt, axis=0)
    f_world = (acc + [0, 0, GRAVITY]) / GRAVITY           # specific force, in g
    f_sensor = attitude.inv().apply(f_world)
    omega = (attitude[:-1].inv() * attitude[1:]).as_rotvec() * rate  # body rates, rad/s
    omega = np.degrees(np.vstack([omega, omega[-1:]]))
    # the clasp: recording starts/stops a little before or after the motion (negative = motion cut)
    lead, tail = rng.uniform(*CLASP_LEAD_S), rng.uniform(*CLASP_TAIL_S)
    pad = lambda a, k: np.vstack([np.repeat(a[:1], max(k, 0), 0), a[max(-k, 0):]])  # noqa: E731
    i0, i1 = int(lead * rate), int(tail * rate)
    # the glove's board rattles on the fabric while the hand moves: vibration grows with the hand's acceleration
    shake = np.clip(gaussian_filter1d(np.linalg.norm(acc, axis=1), 0.05 * rate) / (0.5 * GRAVITY), 0.1, 1.5)[:, None]
    f_sensor = pad(pad(f_sensor, i0)[::-1], i1)[::-1]
    omega = pad(pad(omega, i0)[::-1], i1)[::-1]
    shake = pad(pad(shake, i0)[::-1], i1)[::-1]
    duration = len(f_sensor) / rate
    n = max(12, int(duration * user.rate_hz))
    t = (np.arange(n) + rng.uniform(-0.15, 0.15, n)) / user.rate_hz  # Arduino loop jitter
    t = np.clip(t, 0, (len(f_sensor) - 1) / rate)
    t_fine = np.arange(len(f_sensor)) / rate
    f = np.column_stack([np.interp(t, t_fine, f_sensor[:, k]) for k in range(3)])
    w = np.column_stack([np.interp(t, t_fine, omega[:, k]) for k in range(3)])
    vib = np.interp(t, t_fine, shake[:, 0])[:, None]
    f = f * user.scale + user.bias_g + rng.normal(0, 1, f.shape) * (0.004 + user.noise_g * vib)
    counts = np.clip(np.round(f * COUNTS_PER_G), RAW_MIN, RAW_MAX)
    gyro = np.clip(np.round((w + rng.normal(0, 0.5, w.shape)) * GYRO_COUNTS_PER_DPS), RAW_MIN, RAW_MAX)
    return ImuRecording(accel=counts / COUNTS_PER_G, rate_hz=user.rate_hz, gyro=gyro / GYRO_COUNTS_PER_DPS,
                        label=label, source=source)


def _pace_habit(user: GloveUser, name: str) -> float | None:
    """How this person's speed drifts over `name` (log speed, see `_change_pace`); None for the people who
    draw at an even pace (`UNEVEN_PACE_P`). Drawn from the user's style seed: a person keeps the habit at
    every recording of a symbol."""
    if np.random.default_rng([user.style_seed, 2]).random() >= UNEVEN_PACE_P:
        return None
    return PACE_DRIFT * float(np.random.default_rng([user.style_seed, zlib.crc32(name.encode()), 1]).uniform(-1, 1))


def simulate_gesture(symbol: str, user: GloveUser, rng: np.random.Generator, keep_path: bool = False
                     ) -> ImuRecording:
    """One recording of `user` drawing `symbol`, as the glove's accelerometer reports it (g).

    With `keep_path`, the hand's path (N,3, metres, x right, y forward, z up, at FINE_HZ) is kept in the
    recording's `extra["hand_xyz"]`: what the person drew, for a report. The recording is the same either way."""
    name = G.glyph(symbol).name
    pace = _pace_habit(user, name)
    if pace is not None:
        pace += rng.normal(0, 0.15)  # and never quite the same twice
    xyz = hand_trajectory(letterform(symbol, user, rng), user, rng, pace=pace)
    rec = _record(xyz, hand_attitude(xyz, user, rng), user, rng, name, f"synthetic:{name}")
    if keep_path:
        rec.extra["hand_xyz"] = xyz
    return rec


def simulate_non_gesture(kind: str, user: GloveUser, rng: np.random.Generator, symbols=G.SYMBOLS) -> ImuRecording:
    """A clasped-hand motion that is not a symbol: 'shake', 'random' motion, 'half' a letter, 'still' hand,
    a long shapeless 'wander', or a 'tilt' of the wrist with the hand in its place."""
    rate = FINE_HZ
    turn = None  # a turn of the whole hand on top of its attitude (a tilt)
    if kind == "shake":
        dur = rng.uniform(0.5, 1.8)
        t = np.arange(int(dur * rate)) / rate
        direction = rng.normal(0, 1, 3)
        amp = rng.uniform(0.01, 0.08) * np.sin(np.pi * t / dur)  # grows and fades
        xyz = (amp * np.sin(2 * np.pi * rng.uniform(2.5, 8) * t))[:, None] * direction / np.linalg.norm(direction)
    elif kind == "random":
        k = int(rng.integers(2, 7))
        pts = rng.uniform(-0.5, 0.5, (k, 2)) * user.size_m * rng.uniform(0.5, 1.5)
        xyz = hand_trajectory([np.vstack([[0, 0], pts]) if rng.random() < 0.5 else pts], user, rng,
                              pace=_pace_habit(user, "random"))
    elif kind == "half":
        symbol = str(rng.choice(list(symbols)))
        full = hand_trajectory(letterform(symbol, user, rng), user, rng, pace=_pace_habit(user, G.glyph(symbol).name))
        keep = rng.uniform(0.3, 0.6)
        xyz = full[: max(int(keep * len(full)), 20)] if rng.random() < 0.7 else full[-max(int(keep * len(full)), 20):]
    elif kind == "still":
        xyz = _still_hand(int(rng.uniform(0.6, 1.6) * rate), rng)
    elif kind == "wander":
        v = gaussian_filter1d(rng.normal(0, 1, (int(rng.uniform(*WANDER_S) * rate), 3)),
                              rate * rng.uniform(0.1, 0.5), axis=0)
        xyz = np.cumsum(v, axis=0)
        xyz -= xyz[0]
        xyz *= rng.uniform(0.05, 0.4) / max(float(np.ptp(xyz, axis=0).max()), 1e-9)
        xyz[:, 1] *= rng.uniform(0.1, 0.6)  # mostly in the plane the hand draws in (x right, z up)
    elif kind == "tilt":
        xyz, turn = _tilt(rng, rate)
    else:
        raise ValueError(f"unknown non-gesture kind {kind!r}; choose from {NON_GESTURES}")
    xyz = np.asarray(xyz)
    attitude = hand_attitude(xyz, user, rng)
    if turn is not None:
        attitude = turn * attitude
    return _record(xyz, attitude, user, rng, None, f"synthetic:not-a-gesture:{kind}")


def _still_hand(n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` samples (FINE_HZ) of a clasped hand held still: millimetres of smooth jitter about its place."""
    return gaussian_filter1d(rng.normal(0, 0.004, (n, 3)), 10, axis=0)


def _tilt(rng: np.random.Generator, rate: float = FINE_HZ):
    """The 'tilt' non-gesture's path and turn: the wrist turns TILT_DEG about a random axis with a
    minimum-jerk profile, and holds the new pose or turns back; the hand shifts a little meanwhile and
    jitters as a still hand does."""
    n = int(rng.uniform(*TILT_S) * rate)
    s = np.linspace(0, 1, n)
    if rng.random() < 0.5:  # there, and held
        profile = _min_jerk_course(np.minimum(s / rng.uniform(0.5, 1.0), 1.0))
    else:  # there and back
        profile = np.sin(np.pi * s) ** 2
    axis = rng.normal(0, 1, 3) * [1, 1, 0.5]  # a wrist mostly flexes or rolls the hand (about level axes)
    turn = Rotation.from_rotvec(np.outer(profile * np.radians(rng.uniform(*TILT_DEG)), axis / np.linalg.norm(axis)))
    lever, shift = rng.normal(0, 1, (2, 3))
    lever *= rng.uniform(*TILT_LEVER_M) / np.linalg.norm(lever)
    shift *= rng.uniform(0, TILT_SHIFT_M) / np.linalg.norm(shift)
    xyz = turn.apply(lever) - lever + profile[:, None] * shift + _still_hand(n, rng)  # swings about the wrist
    return xyz, turn


def simulate_user(seed: int, index: int, symbols, per_user: int) -> tuple[GloveUser, list[ImuRecording]]:
    """Simulated user `index` of `seed` and their `per_user` recordings of every symbol. Each user draws from
    their own random stream, so a user is the same however many users are simulated, in whatever order or
    process (`gesture synth` writes the users `gesture train` trains on)."""
    rng = np.random.default_rng([seed, index])
    user = random_user(rng)
    return user, [simulate_gesture(s, user, rng) for s in symbols for _ in range(per_user)]


def _users_task(spec: dict) -> list[tuple[GloveUser, list[ImuRecording]]]:
    """Executor task: users spec["start"] .. + spec["n"] of spec["seed"]."""
    return [simulate_user(spec["seed"], i, spec["symbols"], spec["per_user"])
            for i in range(spec["start"], spec["start"] + spec["n"])]


def _non_gestures_task(spec: dict) -> list[ImuRecording]:
    """Executor task: non-gestures spec["start"] .. + spec["n"] of spec["seed"], each of its own stream."""
    out = []
    for i in range(spec["start"], spec["start"] + spec["n"]):
        rng = np.random.default_rng([spec["seed"], i, NON_GESTURE_STREAM])
        out.append(simulate_non_gesture(NON_GESTURES[i % len(NON_GESTURES)], random_user(rng), rng,
                                        spec["symbols"]))
    return out


def _run(task, total: int, seed: int, executor, desc: str, **extra) -> list:
    """`task` over `total` items in chunks, in order, in this process or on `executor` (the same result)."""
    from .executor import chunks

    specs = chunks(total, SIM_CHUNK, seed, **extra)
    parts = executor.map(task, specs, desc=desc, failures="raise") if executor is not None else map(task, specs)
    return [item for part in parts for item in part]


def synthetic_dataset(symbols, users: int, per_user: int, seed: int = 0, return_users: bool = False,
                      executor=None):
    """`per_user` recordings of every symbol by each of `users` random simulated users (`simulate_user`),
    simulated here or on an `executor` (`painter.executor.Executor`) with the same result.

    With `return_users`, also the list of `GloveUser`s and the user index of every recording.
    """
    people = _run(_users_task, users, seed, executor, "simulated users", symbols=list(symbols),
                  per_user=per_user)
    out = [rec for _, recs in people for rec in recs]
    who = [i for i, (_, recs) in enumerate(people) for _ in recs]
    return (out, [user for user, _ in people], who) if return_users else out


def synthetic_non_gestures(n: int, seed: int = 0, symbols=G.SYMBOLS, executor=None) -> list[ImuRecording]:
    """`n` non-gestures of every kind in turn, each by a fresh random user (label None), each from its own
    random stream; simulated here or on an `executor` with the same result."""
    return _run(_non_gestures_task, n, seed, executor, "non-gestures", symbols=list(symbols))
