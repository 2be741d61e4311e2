"""Render conditions for the round-trip evaluation: ranges a trial's camera, wind, noise and scene are drawn from.

A conditions file is JSON; every field is optional and falls back to the default below. A range is
[low, high] (drawn uniformly); `scene` is a list of scene names to choose from.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from painter.errors import InputError
from painter.fileio import read_json

from .camera import Camera
from .render import MAX_LED_SIZE_M, MAX_SHAKE_PX, SCENES

_RANGES = ("distance_m", "yaw_deg", "pitch_deg", "roll_deg", "shake_px", "hfov_deg", "fps", "noise", "wind_mps",
           "distractors", "letter_height_m", "led_size_m")


@dataclass(frozen=True)
class Conditions:
    distance_m: tuple = (5.0, 8.0)      # camera to the painting plane
    yaw_deg: tuple = (-20.0, 20.0)      # camera off the plane's normal, sideways
    pitch_deg: tuple = (-5.0, 15.0)     # camera below (positive: looking up) the letter's centre
    roll_deg: tuple = (0.0, 0.0)        # camera not set level: turned about its optical axis, clockwise
    shake_px: tuple = (0.0, 0.0)        # camera shake: rms sway of the view per axis, pixels (mast in gusts, hand)
    led_size_m: tuple = (0.0, 0.0)      # the painting light's size (0: a point; a Crazyflie LED ring ~0.05 m)
    hfov_deg: tuple = (50.0, 70.0)
    fps: tuple = (25.0, 30.0)
    noise: tuple = (2.0, 4.0)           # read-noise standard deviation, in 8-bit levels
    wind_mps: tuple = (0.0, 0.3)        # gust strength
    distractors: tuple = (0, 1)
    letter_height_m: tuple = (1.0, 1.0)
    scene: tuple = ("night", "clear")
    width: int = 960
    height: int = 540
    station_threshold: int | None = None  # the station's `watch --threshold` (None: auto)

    @classmethod
    def from_json(cls, d, source: str = "conditions") -> "Conditions":
        if not isinstance(d, dict):
            raise InputError(f"{source}: conditions are a JSON object of ranges")
        unknown = set(d) - set(cls.__dataclass_fields__) - {"description"}
        if unknown:
            raise InputError(f"{source}: unknown condition(s) {', '.join(repr(k) for k in sorted(unknown))}")
        kw = {}
        for k, v in d.items():
            if k == "description":
                continue
            if k in _RANGES:
                try:
                    lo, hi = (float(x) for x in v)
                except (TypeError, ValueError):
                    raise InputError(f"{source}: {k} must be a range [low, high]") from None
                if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
                    raise InputError(f"{source}: {k} must be a finite range with low <= high")
                if k in ("distance_m", "hfov_deg", "fps", "letter_height_m") and lo <= 0:
                    raise InputError(f"{source}: {k} must be positive")
                if k in ("noise", "wind_mps", "distractors", "shake_px", "led_size_m") and lo < 0:
                    raise InputError(f"{source}: {k} must be >= 0")
                if k == "shake_px" and hi > MAX_SHAKE_PX:
                    raise InputError(f"{source}: shake_px must be at most {MAX_SHAKE_PX:g}")
                if k == "led_size_m" and hi > MAX_LED_SIZE_M:
                    raise InputError(f"{source}: led_size_m must be at most {MAX_LED_SIZE_M:g}")
                if k == "roll_deg" and not -180 <= lo <= hi <= 180:
                    raise InputError(f"{source}: roll_deg must be within -180..180")
                kw[k] = (lo, hi)
            elif k == "scene":
                scenes = [v] if isinstance(v, str) else v
                if not isinstance(scenes, list) or not scenes or any(s not in SCENES for s in scenes):
                    raise InputError(f"{source}: scene must be a list of {', '.join(SCENES)}")
                kw[k] = tuple(scenes)
            elif k == "station_threshold":
                from .station import parse_threshold  # (the station loads the reader: only when needed)

                kw[k] = parse_threshold(v, f"{source}: station_threshold")
            else:  # width, height
                try:
                    kw[k] = int(v)
                    assert 64 <= kw[k] <= 4096
                except (TypeError, ValueError, AssertionError):
                    raise InputError(f"{source}: {k} must be an integer in 64..4096") from None
        if kw.get("hfov_deg", (50, 70))[1] >= 170:
            raise InputError(f"{source}: hfov_deg must stay below 170")
        return cls(**kw)

    @classmethod
    def load(cls, path) -> "Conditions":
        return cls.from_json(read_json(path, "conditions JSON"), source=str(path))

    def to_json(self) -> dict:
        out = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}
        return dict(out, station_threshold=self.station_threshold or "auto")

    def draw(self, rng: np.random.Generator, target=(0.0, 0.0, 1.5)) -> dict:
        """One trial's conditions: a camera looking at `target`, and the rest."""
        u = lambda k: float(rng.uniform(*getattr(self, k)))  # noqa: E731
        d, yaw, pitch = u("distance_m"), np.radians(u("yaw_deg")), np.radians(u("pitch_deg"))
        target = np.asarray(target, float)
        pos = target + d * np.array([np.sin(yaw) * np.cos(pitch), -np.cos(yaw) * np.cos(pitch), -np.sin(pitch)])
        pos[2] = max(pos[2], 0.3)
        fps = u("fps")
        hfov = u("hfov_deg")
        # (drawn only when asked for: the trials of a seed stay those of conditions without it)
        roll = u("roll_deg") if self.roll_deg != (0.0, 0.0) else 0.0
        shake = u("shake_px") if self.shake_px != (0.0, 0.0) else 0.0
        led_size = u("led_size_m") if self.led_size_m != (0.0, 0.0) else 0.0
        cam = Camera(width=self.width, height=self.height, hfov_deg=hfov, position=tuple(pos),
                     look_at=tuple(target), fps=fps, shutter_s=1 / fps, roll_deg=roll)
        lo, hi = self.distractors
        return {"camera": cam, "noise": u("noise"), "wind_mps": u("wind_mps"),
                "distractors": int(rng.integers(int(lo), int(hi) + 1)),
                "letter_height_m": u("letter_height_m"),
                "scene": self.scene[int(rng.integers(len(self.scene)))], "station_threshold": self.station_threshold,
                "shake_px": shake, "led_size_m": led_size}
