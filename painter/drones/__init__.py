"""Drones: what was flown (`FlightLog`), how good it was (`flight_metrics`), and the backends that fly a plan.

Backends: `sim` (SimDrone, quadrotor dynamics), `crazyflie` (cflib) and `mavlink` (pymavlink); each turns a
`FlightPlan` into a `FlightLog`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fileio import as_array, atomic_write_text, read_json
from ..plan import FlightPlan, kinematics


@dataclass(frozen=True)
class FlightLog:
    """What was actually flown: `t` (N,) s, `xyz` (N,3) m, `rgb` (N,3) LED 0..1, the backend's name.

    `plan_start_s` is the log time at which the plan's t = 0 was flown (after take-off); `aborted` says why
    the flight was cut short (low battery, link lost), empty when the whole plan was flown.
    """

    t: np.ndarray
    xyz: np.ndarray
    rgb: np.ndarray
    backend: str
    plan_start_s: float = 0.0
    text: str = ""
    aborted: str = ""

    def to_json(self) -> dict:
        return {"backend": self.backend, "plan_start_s": self.plan_start_s, "text": self.text,
                "aborted": self.aborted, "t": self.t.tolist(), "xyz": self.xyz.tolist(), "rgb": self.rgb.tolist()}

    @classmethod
    def from_json(cls, d, source: str = "flight log") -> "FlightLog":
        if not isinstance(d, dict):
            raise InputError(f"{source}: a flight log is a JSON object with keys t, xyz, rgb, backend")
        missing = [k for k in ("t", "xyz", "rgb", "backend") if k not in d]
        if missing:
            raise InputError(f"{source}: flight log lacks key(s) {', '.join(missing)}")
        t = as_array(d["t"], (), "t", source)
        xyz = as_array(d["xyz"], (3,), "xyz", source)
        rgb = as_array(d["rgb"], (3,), "rgb", source)
        if not (len(t) == len(xyz) == len(rgb)) or len(t) < 2:
            raise InputError(f"{source}: t, xyz and rgb must have the same length (>= 2)")
        if np.any(np.diff(t) <= 0):
            raise InputError(f"{source}: times must increase strictly")
        try:
            start = float(d.get("plan_start_s", 0.0))
        except (TypeError, ValueError):
            raise InputError(f"{source}: plan_start_s must be a number") from None
        return cls(t=t, xyz=xyz, rgb=np.clip(rgb, 0, 1), backend=str(d["backend"]), plan_start_s=start,
                   text=str(d.get("text", "")), aborted=str(d.get("aborted", "") or ""))

    def save(self, path) -> Path:
        return atomic_write_text(path, json.dumps(self.to_json()))

    @classmethod
    def load(cls, path) -> "FlightLog":
        return cls.from_json(read_json(path, "flight log"), source=str(path))

    @property
    def led_on(self) -> np.ndarray:
        return self.rgb.max(axis=1) > 0

    def led_switches(self) -> int:
        """How many times the LED changed state (off->on or on->off)."""
        return int(np.count_nonzero(np.diff(self.led_on.astype(int))))


def _smoothed_kinematics(log: FlightLog) -> tuple[np.ndarray, np.ndarray]:
    """Speed and acceleration of the flown path; a Savitzky-Golay fit keeps estimator noise out of them."""
    from scipy.signal import savgol_filter

    dt = float(np.median(np.diff(log.t)))
    win = min(len(log.t) - (1 - len(log.t) % 2), max(5, int(round(0.25 / dt)) | 1))
    if win < 5:
        return kinematics(log.t, log.xyz)
    v = savgol_filter(log.xyz, win, 3, deriv=1, delta=dt, axis=0)
    a = savgol_filter(log.xyz, win, 3, deriv=2, delta=dt, axis=0)
    return np.linalg.norm(v, axis=1), np.linalg.norm(a, axis=1)


def flight_metrics(plan: FlightPlan, log: FlightLog) -> dict:
    """Tracking error while painting (flown vs planned at the same plan time, LED on) and the flown speed and
    acceleration while the plan is flown (take-off and touch-down excluded: they are not the plan's)."""
    tp = log.t - log.plan_start_s
    inside = (tp >= plan.t[0]) & (tp <= plan.t[-1])
    ref = np.column_stack([np.interp(tp[inside], plan.t, plan.xyz[:, k]) for k in range(3)])
    on = np.interp(tp[inside], plan.t, plan.led_on.astype(float)) > 0.5
    err = np.linalg.norm(log.xyz[inside] - ref, axis=1)[on]
    speed, acc = _smoothed_kinematics(log)
    if inside.any():
        speed, acc = speed[inside], acc[inside]
    return {
        "duration_s": round(float(log.t[-1] - log.t[0]), 3),
        "rms_error_m": round(float(np.sqrt(np.mean(err**2))) if err.size else float("nan"), 4),
        "max_error_m": round(float(err.max()) if err.size else float("nan"), 4),
        "max_speed_mps": round(float(speed.max()), 3),
        "max_accel_mps2": round(float(acc.max()), 3),
        "led_switches": log.led_switches(),
    }
