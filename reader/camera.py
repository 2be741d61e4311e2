"""A pinhole camera with lens distortion, placed by a position and a look-at point (world z up).

A camera is a small JSON file:
{"width": 1280, "height": 720, "hfov_deg": 60, "distortion": [k1, k2, p1, p2],
 "position": [x, y, z], "look_at": [x, y, z], "roll_deg": 0, "fps": 30, "shutter_s": 0.033}
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from painter.errors import InputError
from painter.fileio import atomic_write_text, read_json


@dataclass(frozen=True)
class Camera:
    """A night camera: resolution, horizontal field of view, OpenCV distortion (k1, k2, p1, p2), a pose
    from `position` and `look_at` (world z up) and `roll_deg` (the camera turned about its optical axis,
    clockwise as its operator sees it from behind: a camera not set level), frame rate and shutter
    (exposure) time in seconds."""

    width: int = 1280
    height: int = 720
    hfov_deg: float = 60.0
    distortion: tuple = (0.0, 0.0, 0.0, 0.0)
    position: tuple = (0.0, -6.0, 1.5)
    look_at: tuple = (0.0, 0.0, 1.5)
    fps: float = 30.0
    shutter_s: float = 1 / 30
    roll_deg: float = 0.0

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix: square pixels, focal length from the horizontal field of view, centred."""
        f = (self.width / 2) / np.tan(np.radians(self.hfov_deg) / 2)
        return np.array([[f, 0, self.width / 2], [0, f, self.height / 2], [0, 0, 1.0]])

    def rotation(self) -> np.ndarray:
        """World-to-camera rotation (camera x right, y down, z forward)."""
        c = np.asarray(self.position, float)
        fwd = np.asarray(self.look_at, float) - c
        fwd /= np.linalg.norm(fwd)
        up = np.array([0, 0, 1.0])
        right = np.cross(fwd, up)
        if np.linalg.norm(right) < 1e-6:
            right = np.array([1.0, 0, 0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        if self.roll_deg:
            c, s = np.cos(np.radians(self.roll_deg)), np.sin(np.radians(self.roll_deg))
            right, down = c * right + s * down, c * down - s * right
        return np.vstack([right, down, fwd])

    def to_camera(self, pts: np.ndarray) -> np.ndarray:
        """World points (N,3) in camera coordinates (x right, y down, z forward)."""
        return (np.asarray(pts, float) - np.asarray(self.position, float)) @ self.rotation().T

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N,2) of world points (through OpenCV's lens model) and a mask of the valid ones.

        A point is valid when it lies in front of the camera and inside the radius where the radial
        distortion polynomial still grows (beyond it OpenCV's model folds far points back into the image).
        """
        pts = np.asarray(pts, float).reshape(-1, 3)
        R = self.rotation()
        tvec = -R @ np.asarray(self.position, float)
        rvec, _ = cv2.Rodrigues(R)
        uv, _ = cv2.projectPoints(pts, rvec, tvec, self.K, np.asarray(self.distortion, float))
        pc = self.to_camera(pts)
        depth = pc[:, 2]
        r2 = (pc[:, 0] ** 2 + pc[:, 1] ** 2) / np.maximum(depth, 1e-9) ** 2
        return uv.reshape(-1, 2), (depth > 0.05) & (r2 < self._r2_max())

    def _r2_max(self) -> float:
        """Squared normalised radius up to which r * (1 + k1 r^2 + k2 r^4) increases monotonically."""
        k1, k2 = self.distortion[0], self.distortion[1]
        # d/dr [r + k1 r^3 + k2 r^5] = 1 + 3 k1 s + 5 k2 s^2 with s = r^2: first positive root
        roots = np.roots([5 * k2, 3 * k1, 1.0]) if k2 != 0 else (np.array([-1 / (3 * k1)]) if k1 else [])
        s = [r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and r.real > 0]
        return float(min(s)) if s else np.inf

    def pixels_per_metre(self, distance_m: float) -> float:
        """Image scale (pixels per metre) of a plane facing the camera at `distance_m`, at the centre."""
        return float(self.K[0, 0] / max(distance_m, 1e-9))

    def distance_to(self, pts: np.ndarray) -> np.ndarray:
        """Distance in metres from the camera centre to each world point."""
        return np.linalg.norm(np.asarray(pts, float) - np.asarray(self.position, float), axis=-1)

    def to_json(self) -> dict:
        """The camera as a JSON object (the format of `--camera cam.json`)."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_json(cls, d, source: str = "camera") -> "Camera":
        """Build a camera from a JSON object; every key is optional, bad values raise `InputError`."""
        if not isinstance(d, dict):
            raise InputError(f"{source}: a camera is a JSON object (width, height, hfov_deg, ...)")
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise InputError(f"{source}: unknown camera key(s) {', '.join(sorted(unknown))}")
        kw = {}
        try:
            for k, v in d.items():
                if k in ("width", "height"):
                    kw[k] = int(v)
                    if not 16 <= kw[k] <= 8192:
                        raise ValueError
                elif k in ("hfov_deg", "fps", "shutter_s"):
                    kw[k] = float(v)
                    if not (np.isfinite(kw[k]) and kw[k] > 0):
                        raise ValueError
                elif k == "roll_deg":
                    kw[k] = float(v)
                    if not -180 <= kw[k] <= 180:
                        raise ValueError
                else:
                    want = 4 if k == "distortion" else 3
                    kw[k] = tuple(float(x) for x in v)
                    if len(kw[k]) != want or not np.all(np.isfinite(kw[k])):
                        raise ValueError
        except (TypeError, ValueError):
            raise InputError(f"{source}: camera key {k!r} has a bad value {v!r}") from None
        cam = cls(**kw)
        if not 5 <= cam.hfov_deg <= 170:
            raise InputError(f"{source}: hfov_deg must be in 5..170")
        if np.allclose(cam.position, cam.look_at):
            raise InputError(f"{source}: position and look_at must differ")
        if cam.shutter_s > 1.0 / cam.fps * 1.001:
            raise InputError(f"{source}: shutter_s {cam.shutter_s} is longer than one frame (1/fps = "
                             f"{1.0 / cam.fps:.4f} s)")
        return cam

    def save(self, path) -> Path:
        """Write the camera JSON atomically."""
        return atomic_write_text(path, json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def load(cls, path) -> "Camera":
        """Read a camera JSON file (`InputError` when missing or malformed)."""
        return cls.from_json(read_json(path, "camera JSON"), source=str(path))
