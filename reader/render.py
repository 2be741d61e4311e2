"""Film a flight as a night camera would. Frames are BGR uint8 arrays (OpenCV's convention).

The LED is a point source whose energy falls with the square of its distance and follows its colour; over
each frame's shutter its path is integrated (motion blur), then the lens spreads it (a core, a wide glow)
and the sensor clips it, with bloom where it saturates. The sky (gradient, stars, moon glow, city lights)
and the sensor's gain, shot and read noise and hot pixels are drawn once into a small bank of background
frames (compressed like a video codec would); each frame copies one and only touches the small regions
where lights are. That keeps rendering far faster than real time.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from painter.drones import FlightLog
from painter.errors import InputError

from .camera import Camera

SCENES = ("clear", "night", "city")
DISTRACTOR_KINDS = ("beacon", "headlights", "streetlight")
REF_DISTANCE_M = 6.0
SATURATION = 255.0
_CORE_PX = 1.2  # half-width of the LED's image core (optics + pixel footprint)
_BLOCK = 16  # codec block alignment of the regions that are re-compressed
MAX_SHAKE_PX = 200.0  # camera shake, rms pixels: beyond this the view leaves the frame
MAX_LED_SIZE_M = 0.5  # the painting light's size: a light bar half a metre long paints no 1 m letter


# --- the still scene and the sensor ---------------------------------------------------------------------

def _sky(cam: Camera, scene: str, rng: np.random.Generator, moon: bool | None, stars: float) -> np.ndarray:
    """Linear sky brightness (HxWx3 float32 BGR, sensor units at gain 1) of a scene."""
    h, w = cam.height, cam.width
    y = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    top, bottom = {"clear": ([22, 12, 6], [46, 30, 20]), "night": ([8, 4, 2], [22, 15, 11]),
                   "city": ([18, 14, 12], [38, 62, 90])}[scene]
    top, bottom = np.float32(top), np.float32(bottom)
    img = np.empty((h, w, 3), np.float32)
    img[:] = top + (bottom - top) * y ** 1.5
    n_stars = int({"clear": 300, "night": 140, "city": 25}[scene] * stars * w * h / (1280 * 720))
    if n_stars:
        sx, sy = rng.integers(0, w, n_stars), rng.integers(0, int(h * 0.85), n_stars)
        mag = rng.pareto(1.6, n_stars).astype(np.float32) * 25 + 15
        tint = rng.uniform(0.8, 1.2, (n_stars, 3)).astype(np.float32)
        np.add.at(img, (sy, sx), (mag[:, None] * tint))
    if moon if moon is not None else scene in ("clear", "night"):
        cx, cy = w * rng.uniform(0.55, 1.05), h * rng.uniform(-0.15, 0.3)
        yy, xx = np.ogrid[:h, :w]
        r2 = ((xx - cx) ** 2 + (yy - cy) ** 2).astype(np.float32) / (0.15 * w) ** 2
        glow = np.exp(-0.5 * r2) * 30 + 6 / (1 + r2)
        img += glow[..., None] * np.float32([30, 32, 34]) / 30
    if scene == "city":
        _city(img, rng)
    return cv2.GaussianBlur(img, (0, 0), 0.6)


def _city(img: np.ndarray, rng: np.random.Generator) -> None:
    """A skyline along the bottom: dark buildings with lit windows, and street lamps."""
    h, w = img.shape[:2]
    x = 0
    while x < w:
        bw, bh = int(rng.integers(w // 30, w // 10)), int(rng.uniform(0.06, 0.2) * h)
        y0 = h - bh
        img[y0:, x:x + bw] *= 0.35
        for wy in range(y0 + 4, h - 3, max(4, h // 90)):
            for wx in range(x + 3, x + bw - 3, max(4, w // 160)):
                if rng.random() < 0.3:
                    col = np.float32(rng.choice([[90, 190, 255], [200, 220, 240], [60, 140, 230]]))
                    img[wy:wy + 2, wx:wx + 2] = col * rng.uniform(0.4, 1.0)
        x += bw + int(rng.integers(0, w // 40))
    lamps = np.zeros((h, w), np.float32)
    for _ in range(max(3, w // 120)):
        lx, ly = int(rng.integers(0, w)), int(rng.uniform(0.82, 0.97) * h)
        cv2.circle(lamps, (lx, ly), max(1, w // 700), 1.0, -1, cv2.LINE_AA)
    glow = cv2.GaussianBlur(lamps, (0, 0), max(2.0, w / 250)) * 6 + lamps
    img += glow[..., None] * np.float32([90, 190, 330])


class Sensor:
    """Gain, shot noise, read noise and hot pixels of the camera's sensor, in 8-bit units.

    A signal `s` (at gain 1) becomes `gain * s` with noise of standard deviation
    sqrt(shot * gain * (gain * s) + (gain * read)^2), then is clipped at saturation.
    """

    def __init__(self, cam: Camera, rng: np.random.Generator, *, gain: float, read: float, shot: float,
                 hot_pixels: float):
        self.gain, self.read, self.shot = gain, read, shot
        n_hot = int(round(hot_pixels * cam.width * cam.height / 1e6))
        flat = rng.choice(cam.width * cam.height, n_hot, replace=False) if n_hot else np.zeros(0, int)
        self.hot = np.unravel_index(flat, (cam.height, cam.width))
        self.hot_level = rng.uniform(120, 400, n_hot).astype(np.float32) * gain
        self._table = rng.standard_normal(1 << 18, dtype=np.float32)

    def normal(self, shape: tuple, rng: np.random.Generator) -> np.ndarray:
        """Standard normal noise of `shape`: a random stretch of a pre-drawn table (fast for small regions)."""
        size = int(np.prod(shape))
        if size > len(self._table) // 2:
            return rng.standard_normal(shape, dtype=np.float32)
        start = int(rng.integers(len(self._table) - size))
        return self._table[start:start + size].reshape(shape)

    def mean_and_sd(self, signal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean response and noise standard deviation (float32) to a linear `signal` at gain 1."""
        s = signal * np.float32(self.gain)
        sd = np.sqrt(np.float32(self.shot * self.gain) * np.maximum(s, 0) + np.float32((self.gain * self.read) ** 2))
        return s, sd


def _codec(img: np.ndarray, quality: int | None) -> np.ndarray:
    """The blocking and smoothing of a lossy codec (a JPEG round trip at `quality`)."""
    if quality is None or img.size == 0:
        return img
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else img


def _background_bank(cam: Camera, sky: np.ndarray, sensor: Sensor, rng, n: int, quality,
                     hot: bool = True) -> list[np.ndarray]:
    """`n` noisy, compressed still frames of the scene; each video frame starts as a copy of one (without the
    sensor's hot pixels when `hot` is False: a shaking camera's scene moves, its hot pixels stay).

    One tall field of normal noise is drawn; frame k takes the rows from 37 k on, so every pixel gets an
    independent value in each frame for the price of one draw.
    """
    mean, sd = sensor.mean_and_sd(sky)
    h = sky.shape[0]
    z = rng.standard_normal((h + 37 * (n - 1),) + sky.shape[1:], dtype=np.float32)
    bank = []
    for k in range(n):
        f = cv2.add(mean, cv2.multiply(sd, z[37 * k:37 * k + h]))
        if hot:
            f[sensor.hot] += sensor.hot_level[:, None]
        bank.append(_codec(cv2.convertScaleAbs(cv2.max(f, 0.0)), quality))  # rounds and saturates at 255
    return bank


# --- lights ----------------------------------------------------------------------------------------------

def _splat(frame: np.ndarray, paths: list[np.ndarray], bgr: np.ndarray, energy: float, sensor: Sensor, rng,
           quality, glow: float = 0.35, halo_px: float = 5.0, core_px: float = _CORE_PX) -> None:
    """Add lights that moved along pixel paths `paths` ((K,2) each) during the exposure to `frame`, in place.

    `energy` is the light's total signal (gain 1, 8-bit units) had it stood still on one core; spread along
    its path it gets dimmer per pixel; `bgr` is its colour 0..1. Saturated pixels bloom into their
    neighbours and turn whiter.
    """
    h, w = frame.shape[:2]
    pad = int(3 * halo_px + core_px) + 4
    allpts = np.concatenate(paths)
    lo = np.floor(allpts.min(axis=0)).astype(int) - pad
    hi = np.ceil(allpts.max(axis=0)).astype(int) + pad
    X0, Y0 = max(lo[0] // _BLOCK * _BLOCK, 0), max(lo[1] // _BLOCK * _BLOCK, 0)
    X1, Y1 = min(-(-hi[0] // _BLOCK) * _BLOCK, w), min(-(-hi[1] // _BLOCK) * _BLOCK, h)
    if X1 <= X0 or Y1 <= Y0:
        return
    core = np.zeros((Y1 - Y0, X1 - X0), np.float32)
    length = 0.0
    for uv in paths:
        pts = np.round((uv - [X0, Y0]) * 16).astype(np.int32).reshape(-1, 1, 2)
        length = float(np.sum(np.hypot(*np.diff(uv, axis=0).T))) if len(uv) > 1 else 0.0
        if length < 0.5:
            cv2.circle(core, tuple(int(v) for v in pts[0, 0]), int(core_px * 16), 1.0, -1, cv2.LINE_AA, shift=4)
        else:
            cv2.polylines(core, [pts], False, 1.0, max(1, int(round(2 * core_px))), cv2.LINE_AA, shift=4)
    core = cv2.GaussianBlur(core, (0, 0), 0.7)
    peak = energy * sensor.gain * (2 * core_px) / max(2 * core_px, length)
    core *= np.float32(peak)
    halo = cv2.GaussianBlur(core, (0, 0), halo_px) * np.float32(glow * halo_px / 2)
    excess = np.maximum(core - SATURATION, 0)
    bloom = cv2.GaussianBlur(excess, (0, 0), 2.0) * np.float32(0.6) if peak > SATURATION else None
    bgr = np.asarray(bgr, np.float32)
    tint = bgr * np.float32(0.85) + np.float32(0.15 * bgr.mean())  # colour crosstalk of the Bayer filter
    light = (core + halo)[..., None] * tint
    if bloom is not None:
        light += bloom[..., None] * (np.float32(0.5) + 0.5 * tint)
        light += np.minimum(excess, 3 * SATURATION)[..., None] * np.float32(0.25)  # clipped cores go white
    sd = np.sqrt(np.float32(sensor.shot * sensor.gain) * light)
    light += sd * sensor.normal(light.shape, rng)
    out = np.clip(frame[Y0:Y1, X0:X1].astype(np.float32) + light + np.float32(0.5), 0, 255).astype(np.uint8)
    frame[Y0:Y1, X0:X1] = _codec(out, quality)


@dataclass
class Distractor:
    """A light that is not the drone: a crossing aircraft beacon, car headlights or a flickering lamp."""

    kind: str
    p0: np.ndarray  # pixel position at the start of its crossing
    p1: np.ndarray  # ... and at its end
    start_s: float
    cross_s: float  # how long one crossing takes (repeats)
    bgr: tuple
    energy: float
    period_s: float = 1.0
    phase: float = 0.0
    core_px: float = _CORE_PX
    halo_px: float = 4.0

    def positions(self, ts: np.ndarray) -> np.ndarray:
        """Pixel positions at times `ts` (its crossing repeats every `cross_s`)."""
        a = ((ts - self.start_s) / self.cross_s) % 1.0
        return self.p0 + (self.p1 - self.p0) * a[:, None]

    def level(self, t: float, rng: np.random.Generator) -> float:
        """Brightness 0..1 of the light at frame time `t`."""
        if self.kind == "beacon":  # anti-collision strobe: a short flash every period
            return 1.0 if ((t + self.phase) % self.period_s) < 0.1 else 0.06
        if self.kind == "streetlight":  # a failing lamp: flickers and drops out now and then
            return float(rng.uniform(0.5, 1.0)) if rng.random() < 0.85 else float(rng.uniform(0.0, 0.15))
        return 1.0


def make_distractors(n: int, cam: Camera, rng: np.random.Generator, kinds=DISTRACTOR_KINDS) -> list[Distractor]:
    """`n` distractor lights, cycling through `kinds`, placed at random in the picture."""
    out, w, h = [], cam.width, cam.height
    for i in range(n):
        kind = kinds[i % len(kinds)]
        if kind not in DISTRACTOR_KINDS:
            raise InputError(f"distractor kind must be one of {', '.join(DISTRACTOR_KINDS)}, got {kind!r}")
        if kind == "beacon":
            y = rng.uniform(0.05, 0.4) * h
            p0, p1 = np.array([-0.05 * w, y]), np.array([1.05 * w, y + rng.uniform(-0.15, 0.15) * h])
            if rng.random() < 0.5:
                p0, p1 = p1, p0
            out.append(Distractor(kind, p0, p1, rng.uniform(-20, 0), rng.uniform(15, 40), (0.25, 0.25, 1.0),
                                  rng.uniform(400, 1200), rng.uniform(0.9, 1.5), rng.uniform(0, 1)))
        elif kind == "headlights":
            y = rng.uniform(0.9, 0.98) * h
            p0, p1 = np.array([-0.1 * w, y]), np.array([1.1 * w, y + rng.uniform(-0.02, 0.02) * h])
            if rng.random() < 0.5:
                p0, p1 = p1, p0
            out.append(Distractor(kind, p0, p1, rng.uniform(-10, 0), rng.uniform(4, 12), (0.85, 0.95, 1.0),
                                  rng.uniform(800, 2000), core_px=2.0, halo_px=6.0))
        else:
            p = np.array([rng.uniform(0.05, 0.95) * w, rng.uniform(0.55, 0.9) * h])
            out.append(Distractor(kind, p, p, 0.0, 1.0, (0.35, 0.75, 1.0), rng.uniform(400, 900), core_px=2.5,
                                  halo_px=7.0))
    return out


def _led_energy(dist_m: np.ndarray, led: float) -> np.ndarray:
    """The LED's signal falls with the square of its distance."""
    return led * (REF_DISTANCE_M / np.maximum(dist_m, 0.3)) ** 2


# --- the video -------------------------------------------------------------------------------------------

def camera_shake(n: int, fps: float, rms_px: float, rng: np.random.Generator, sway_hz: float = 1.0) -> np.ndarray:
    """(n, 2) pixel offsets of the view over n frames: a camera on a mast or tripod swaying in gusts, or held by
    hand. Each axis is a stationary Gauss-Markov sway (an AR(1) process, its power mostly below `sway_hz`)
    of rms `rms_px`, plus a frame-to-frame jitter of a fifth of that (the mount's vibration)."""
    from scipy.signal import lfilter

    a = float(np.exp(-2 * np.pi * sway_hz / fps))
    e = rng.standard_normal((2, n))
    sway = lfilter([np.sqrt(1 - a * a)], [1, -a], e, axis=1, zi=a * rng.standard_normal((2, 1)))[0]
    jitter = rng.standard_normal((2, n)) * 0.2
    return ((sway + jitter) * (rms_px / np.sqrt(1.04))).T


def render_frames(log: FlightLog, cam: Camera | None = None, *, scene: str = "night", distractors: int = 0,
                  seed: int = 0, noise: float = 2.5, gain: float = 1.0, shot: float = 0.4,
                  hot_pixels: float = 40.0, led: float = 900.0, moon: bool | None = None, stars: float = 1.0,
                  distractor_kinds=DISTRACTOR_KINDS, codec_quality: int | None = 85, bank: int = 6,
                  start_s: float | None = None, end_s: float | None = None, shake_px: float = 0.0,
                  led_size_m: float = 0.0):
    """Yield the video frames of `log` as seen by `cam` (HxWx3 uint8 BGR, a new array each frame).

    noise: read noise (8-bit units at gain 1); gain: sensor gain (brightens signal and noise); shot: shot
    noise scale; hot_pixels: per megapixel; led: the LED's signal at 6 m standing still through a 1/30 s
    exposure (255 = saturated); moon: moon glow (None = the scene's default); stars: star density factor;
    codec_quality: JPEG-like compression of every frame (None = none; a video file adds its own);
    distractor_kinds: which distractors to cycle through; bank: how many background frames to draw;
    shake_px: camera shake, the rms sway of the view in pixels along each axis (`camera_shake`);
    led_size_m: the painting light's size (a Crazyflie's LED ring is ~0.05 m across, a light bar longer): its
    image core is as wide as that at its distance, or `_CORE_PX` at the least (0: a point source).
    Frame i shows the exposure that ends at start_s + i / fps.
    """
    cam = cam or Camera()
    if scene not in SCENES:
        raise InputError(f"scene must be one of {', '.join(SCENES)}, got {scene!r}")
    if (distractors < 0 or noise < 0 or gain <= 0 or shot < 0 or bank < 1 or not 0 <= shake_px <= MAX_SHAKE_PX
            or not 0 <= led_size_m <= MAX_LED_SIZE_M):
        raise InputError("render needs distractors >= 0, noise >= 0, gain > 0, shot >= 0, bank >= 1, "
                         f"shake 0..{MAX_SHAKE_PX:g} px, LED size 0..{MAX_LED_SIZE_M:g} m")
    rng = np.random.default_rng(seed)
    sensor = Sensor(cam, rng, gain=gain, read=noise, shot=shot, hot_pixels=hot_pixels)
    frames_bank = _background_bank(cam, _sky(cam, scene, rng, moon, stars), sensor, rng, bank, codec_quality,
                                   hot=shake_px == 0)
    dis = make_distractors(distractors, cam, rng, distractor_kinds)
    t0 = float(log.t[0]) if start_s is None else float(start_s)
    t1 = float(log.t[-1]) if end_s is None else float(end_s)
    n = max(int(np.floor((t1 - t0) * cam.fps + 1e-9)) + 1, 0)
    # (its own random stream: a video without shake is the same, bit for bit, as before shake existed)
    sway = camera_shake(n, cam.fps, shake_px, np.random.default_rng([seed, 0x5AC])) if shake_px > 0 else None
    hot_u8 = np.clip(sensor.hot_level, 0, 255).astype(np.uint8)[:, None]
    shutter = min(cam.shutter_s, 1.0 / cam.fps)
    uv_all, valid = cam.project(log.xyz)
    dist = cam.distance_to(log.xyz)
    energy = _led_energy(dist, led)
    core_all = np.maximum(_CORE_PX, 0.5 * led_size_m * cam.K[0, 0] / np.maximum(dist, 0.3))
    lit_all = log.led_on & valid
    px_speed = np.hypot(*np.gradient(uv_all, log.t, axis=0).T)
    last = -1
    for i in range(n):
        t = t0 + i / cam.fps
        k = int(rng.integers(bank - 1)) if bank > 1 else 0
        k = k + (k >= last) if bank > 1 else 0  # never the same background twice in a row
        last = k
        frame = frames_bank[k].copy()
        off = np.zeros(2)
        if sway is not None:  # the whole view moves; the sensor's hot pixels do not
            off = sway[i]
            frame = cv2.warpAffine(frame, np.float32([[1, 0, off[0]], [0, 1, off[1]]]), (cam.width, cam.height),
                                   flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            frame[sensor.hot] = np.maximum(frame[sensor.hot], hot_u8)
        a, b = np.searchsorted(log.t, t - shutter), np.searchsorted(log.t, t, side="right")
        if a < len(log.t) and b > 0 and lit_all[max(a - 1, 0):b + 1].any():
            sub = int(np.clip(np.ceil(px_speed[max(a - 1, 0):b + 1].max() * shutter), 2, 96))
            ts = np.linspace(t - shutter, t, sub)
            idx = np.clip(np.searchsorted(log.t, ts), 0, len(log.t) - 1)
            on = log.led_on[idx] & valid[idx] & (ts >= log.t[0]) & (ts <= log.t[-1])
            if on.any():
                uv = np.column_stack([np.interp(ts, log.t, uv_all[:, 0]), np.interp(ts, log.t, uv_all[:, 1])]) + off
                rgb = log.rgb[idx][on].mean(axis=0)
                e = float(energy[idx][on].mean()) * on.mean() * shutter * 30.0
                _splat(frame, [uv[on]], rgb[::-1], e, sensor, rng, codec_quality,
                       core_px=float(core_all[idx][on].mean()))
        for d in dis:
            lev = d.level(t, rng)
            if lev > 0:
                ts = np.linspace(t - shutter, t, 4)
                pos = d.positions(ts) + off
                dxs = (-0.012 * cam.width, 0.012 * cam.width) if d.kind == "headlights" else (0.0,)
                _splat(frame, [pos + [dx, 0] for dx in dxs], np.asarray(d.bgr), d.energy * lev, sensor, rng,
                       codec_quality, glow=0.5, halo_px=d.halo_px, core_px=d.core_px)
        yield frame


def random_conditions(rng: np.random.Generator, *, width: int = 1280, height: int = 720,
                      min_letter_px: float = 60.0) -> tuple[Camera, dict]:
    """A random camera (distance, angle, field of view, lens, frame rate, shutter) aimed at a letter painted
    around (0, 0, 1.5), and random render options (scene, distractors, sensor, LED, codec), for evaluating
    on conditions nothing was tuned on. The camera keeps a 1 m letter at least `min_letter_px` tall."""
    dist = rng.uniform(4.0, 14.0)
    az = np.radians(rng.uniform(-35, 35))
    cam_z = rng.uniform(0.3, 3.0)
    look = (rng.normal(0, 0.15), 0.0, 1.5 + rng.normal(0, 0.15))
    f_min = min_letter_px * dist  # pixels of focal length for a 1 m letter at `dist`
    hfov_max = np.degrees(2 * np.arctan(width / 2 / f_min))
    fps = float(rng.choice([25.0, 30.0, 60.0]))
    cam = Camera(width=width, height=height, hfov_deg=float(np.clip(rng.uniform(30, 80), 10, max(hfov_max, 10))),
                 distortion=(rng.uniform(-0.25, 0.05), rng.uniform(0.0, 0.05), rng.normal(0, 0.002),
                             rng.normal(0, 0.002)),
                 position=(dist * np.sin(az), -dist * np.cos(az), cam_z), look_at=look, fps=fps,
                 shutter_s=rng.uniform(0.3, 1.0) / fps)
    options = dict(scene=str(rng.choice(SCENES)), distractors=int(rng.integers(0, 5)),
                   noise=rng.uniform(1.0, 5.0), gain=rng.uniform(0.7, 3.0), shot=rng.uniform(0.2, 0.8),
                   hot_pixels=rng.uniform(0, 100), led=rng.uniform(300, 3000), moon=bool(rng.random() < 0.5),
                   stars=rng.uniform(0.3, 1.5), codec_quality=int(rng.integers(50, 96)),
                   seed=int(rng.integers(2**31)))
    return cam, options


CODECS = ("mp4v", "h264")


class _Ffmpeg:
    """An H.264 writer through the ffmpeg command: fragmented MP4 (a keyframe and a fragment every second),
    so a recording cut short (power loss, full disk) still plays up to the last fragment."""

    def __init__(self, tmp: Path, fps: float, size: tuple[int, int], path: Path):
        exe = shutil.which("ffmpeg")
        if exe is None:
            raise InputError(f"{path}: codec h264 needs the ffmpeg command (apt install ffmpeg)")
        if size[0] % 2 or size[1] % 2:
            raise InputError(f"{path}: H.264 needs an even width and height, got {size[0]}x{size[1]}")
        gop = str(max(1, int(round(fps))))
        self.proc = subprocess.Popen(
            [exe, "-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "bgr24",
             "-s", f"{size[0]}x{size[1]}", "-r", f"{fps}", "-i", "-", "-c:v", "libx264", "-preset", "superfast",
             "-crf", "20", "-pix_fmt", "yuv420p", "-g", gop, "-movflags", "+frag_keyframe+empty_moov+default_base_moof",
             "-f", "mp4", str(tmp)], stdin=subprocess.PIPE, stderr=subprocess.PIPE)
        self.path = path

    def write(self, frame: np.ndarray) -> None:
        try:
            self.proc.stdin.write(np.ascontiguousarray(frame).data)
        except BrokenPipeError:
            self.release()
            raise InputError(f"{self.path}: ffmpeg stopped: {self._error()}") from None

    def _error(self) -> str:
        err = self.proc.stderr.read().decode(errors="replace").strip().splitlines() if self.proc.stderr else []
        return err[-1] if err else f"exit code {self.proc.returncode}"

    def release(self, ok: bool = False) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
            except BrokenPipeError:
                pass
            if not ok:
                self.proc.kill()
            self.proc.wait()
        if ok and self.proc.returncode != 0:
            raise InputError(f"{self.path}: ffmpeg failed: {self._error()}")


def write_video(frames, path, fps: float, size: tuple[int, int] | None = None, codec: str = "mp4v") -> int:
    """Write frames to a video file atomically; returns the frame count.

    codec: 'mp4v' (MPEG-4 part 2 through OpenCV; MJPEG for .avi) or 'h264' (fragmented MP4 through the
    ffmpeg command, readable up to the cut if the file is truncated). Nothing is left at `path` unless
    every frame was written (a temporary file is renamed at the end).
    """
    if codec not in CODECS:
        raise InputError(f"video codec must be one of {', '.join(CODECS)}, got {codec!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower() or ".mp4"
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{suffix}")
    fourcc = cv2.VideoWriter_fourcc(*("MJPG" if suffix == ".avi" else "mp4v"))
    writer = None
    n = 0
    try:
        for f in frames:
            if writer is None:
                h, w = f.shape[:2]
                size = (w, h)
                if codec == "h264":
                    writer = _Ffmpeg(tmp, fps, size, path)
                else:
                    writer = cv2.VideoWriter(str(tmp), fourcc, fps, (w, h))
                    if not writer.isOpened():
                        raise InputError(f"{path}: OpenCV cannot write a {suffix} video here")
            elif (f.shape[1], f.shape[0]) != size:
                raise InputError(f"{path}: frame {n} is {f.shape[1]}x{f.shape[0]}, the video is {size[0]}x{size[1]}")
            writer.write(f)
            n += 1
        if writer is None:
            raise InputError(f"{path}: no frames to write")
        w_, writer = writer, None
        w_.release(ok=True) if codec == "h264" else w_.release()
        os.replace(tmp, path)
    finally:
        if writer is not None:
            writer.release()
        tmp.unlink(missing_ok=True)
    return n
