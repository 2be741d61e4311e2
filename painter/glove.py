"""Glove data: the `ImuRecording` object and the paper's file formats.

The glove is an Arduino with an MPU-6050 at +-2 g (16384 counts per g) and a flex sensor that gates a
gesture (hand clasped = recording). A recording file of the paper holds one gesture: a headerless CSV of
three integer columns, raw accelerometer counts on X, Y, Z, named `<letter>_<n>.csv`.
"""
from __future__ import annotations

import io
import json
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import InputError
from .fileio import as_array, atomic_write_text, read_json

COUNTS_PER_G = 16384.0
RAW_MIN, RAW_MAX = -32768, 32767
GYRO_COUNTS_PER_DPS = 131.0
PAPER_RATE_HZ = 50.0
#: the longest a gesture may last: one symbol drawn in the air takes the paper's writer 1-1.6 s, and the
#: simulator's slowest of 5700 simulated gestures (150 users, every symbol) 5.7 s. Anything longer (a clasp
#: held while climbing, a glove left moving) is not a gesture, and no model was ever shown one
MAX_GESTURE_S = 6.0
#: a glove on a hand reads gravity: the median magnitude of a gesture's samples is 0.39-3.5 g in 5700
#: simulated gestures (every symbol; an MPU-6050 at +-2 g cannot read more than 3.5) and 0.96-1.12 g in the
#: writer's. Outside this range the numbers are not g: the wrong units (1/16384 g, or 16384 g), a dead sensor
GLOVE_G = (0.25, 4.0)


def implausible(rec: "ImuRecording") -> str | None:
    """Why `rec` cannot be one gesture of a glove on a hand (longer than a gesture, or not in g), or None."""
    held = rec.extra.get("held_s", rec.duration_s)
    if held > MAX_GESTURE_S:
        return f"{held:.1f} s, longer than a gesture ({MAX_GESTURE_S:g} s)"
    g = float(np.median(np.linalg.norm(rec.accel, axis=1)))
    if not GLOVE_G[0] <= g <= GLOVE_G[1]:
        return f"it reads {g:.3g} g, a glove on a hand about 1 g"
    return None


_NAME = re.compile(r"^([A-Za-z0-9]+)_(\d+)$")


@dataclass(frozen=True)
class ImuRecording:
    """One gesture (or one stream) of glove samples: acceleration in g, optional gyro in deg/s."""

    accel: np.ndarray  # (N, 3) float, g, gravity included
    rate_hz: float = PAPER_RATE_HZ
    gyro: np.ndarray | None = None  # (N, 3) float, deg/s
    label: str | None = None
    source: str = ""
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        accel = np.asarray(self.accel, dtype=float)
        if accel.ndim != 2 or accel.shape[1] != 3:
            raise InputError(f"{self.source or 'recording'}: accel has shape {accel.shape}, expected (N,3)")
        object.__setattr__(self, "accel", accel)
        if self.gyro is not None:
            gyro = np.asarray(self.gyro, dtype=float)
            if gyro.shape != accel.shape:
                raise InputError(f"{self.source or 'recording'}: gyro shape {gyro.shape} != accel {accel.shape}")
            object.__setattr__(self, "gyro", gyro)
        if not self.rate_hz > 0:
            raise InputError(f"{self.source or 'recording'}: rate_hz must be positive, got {self.rate_hz}")

    def __len__(self) -> int:
        return len(self.accel)

    @property
    def duration_s(self) -> float:
        return len(self.accel) / self.rate_hz

    def to_json(self) -> dict:
        d = {"accel": self.accel.tolist(), "rate_hz": self.rate_hz, "label": self.label, "source": self.source}
        if self.gyro is not None:
            d["gyro"] = self.gyro.tolist()
        return d

    @classmethod
    def from_json(cls, d: dict, source: str = "recording") -> "ImuRecording":
        if not isinstance(d, dict) or "accel" not in d:
            raise InputError(f"{source}: expected an object with key 'accel'")
        accel = as_array(d["accel"], (3,), "accel", source)
        gyro = as_array(d["gyro"], (3,), "gyro", source) if d.get("gyro") is not None else None
        try:
            rate = float(d.get("rate_hz", PAPER_RATE_HZ))
        except (TypeError, ValueError):
            raise InputError(f"{source}: 'rate_hz' must be a number") from None
        label = d.get("label")
        return cls(accel=accel, rate_hz=rate, gyro=gyro, label=None if label is None else str(label),
                   source=str(d.get("source") or source))

    def rotated(self, matrix) -> "ImuRecording":
        """The same recording seen in another sensor frame: every sample (accel, gyro) multiplied by the 3x3
        rotation `matrix` (new = matrix @ old). How a glove whose board sits otherwise on the hand is read
        as the nominal one (`GestureModel.mount`)."""
        m = np.asarray(matrix, dtype=float)
        return replace(self, accel=self.accel @ m.T, gyro=None if self.gyro is None else self.gyro @ m.T,
                       extra=dict(self.extra))

    def save(self, path) -> Path:
        return atomic_write_text(path, json.dumps(self.to_json()))

    @classmethod
    def load(cls, path) -> "ImuRecording":
        return cls.from_json(read_json(path, "recording JSON"), source=str(path))

    def to_raw_counts(self) -> np.ndarray:
        """The accelerometer as the MPU-6050 reports it at +-2 g: int counts, clipped to int16."""
        return np.clip(np.round(self.accel * COUNTS_PER_G), RAW_MIN, RAW_MAX).astype(np.int64)


def label_from_name(path) -> str | None:
    """`s_3.csv` -> 'S': the symbol before the underscore, upper-cased (the case in the paper's names means
    nothing); `heart_2.csv` -> 'heart'."""
    m = _NAME.match(Path(path).stem)
    if not m:
        return None
    name = m.group(1)
    return name.lower() if name.lower() in ("heart", "arrow") else name.upper()  # the signs keep their names


def recording_number(path) -> int | None:
    """`s_3.csv` -> 3: the recording's number in the paper's naming, None for another name."""
    m = _NAME.match(Path(path).stem)
    return int(m.group(2)) if m else None


def parse_recording_csv(text: str, source: str = "recording") -> np.ndarray:
    """Parse the paper's recording CSV (headerless, 3 integer columns of raw counts) into (N,3) g."""
    rows = []
    for i, line in enumerate(io.StringIO(text), start=1):
        line = line.strip()
        if not line:
            continue
        parts = line.split(",")
        if len(parts) != 3:
            raise InputError(f"{source}: line {i} has {len(parts)} columns, expected 3 raw accelerometer counts")
        try:
            vals = [int(p) for p in parts]
        except ValueError:
            raise InputError(f"{source}: line {i} is not three integers: {line[:40]!r}") from None
        if any(v < RAW_MIN or v > RAW_MAX for v in vals):
            raise InputError(f"{source}: line {i} holds a count outside the int16 range")
        rows.append(vals)
    if len(rows) < 10:
        raise InputError(f"{source}: {len(rows)} samples, a gesture needs at least 10")
    return np.asarray(rows, dtype=float) / COUNTS_PER_G


def load_recording(path, rate_hz: float = PAPER_RATE_HZ) -> ImuRecording:
    """Load one of the paper's recording files; the label comes from the file name."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such recording") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read recording: {e.__class__.__name__}") from None
    return ImuRecording(accel=parse_recording_csv(text, str(path)), rate_hz=rate_hz,
                        label=label_from_name(path), source=str(path))


def write_recording(path, rec: ImuRecording) -> Path:
    """Write a recording in the paper's format (raw counts, headerless), atomically."""
    raw = rec.to_raw_counts()
    return atomic_write_text(path, "".join(f"{a},{b},{c}\n" for a, b, c in raw))


def _natural_key(p: Path):
    return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", p.name)]


def load_folder(folder) -> list[ImuRecording]:
    """Load every `<letter>_<n>.csv` in a folder, in natural name order (S_2 before S_10)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder of recordings")
    files = sorted((p for p in folder.glob("*.csv") if label_from_name(p)), key=_natural_key)
    if not files:
        raise InputError(f"{folder}: no recordings named <letter>_<n>.csv")
    return [load_recording(p) for p in files]


def load_dataset(*folders, symbols=None) -> tuple[list[ImuRecording], list[str]]:
    """Load one or more folders of recordings as a dataset: (recordings, labels), optionally only `symbols`."""
    recs = []
    for f in folders:
        recs += [r for r in load_folder(f) if symbols is None or r.label in symbols]
    return recs, [r.label for r in recs]


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read {what}: {e.__class__.__name__}") from None


def parse_stream(text: str, source: str = "stream") -> ImuRecording:
    """Parse one of the glove's serial captures (both formats of the paper's `streams/`).

    * headerless, 6 integer columns: raw accel X,Y,Z (16384/g) then raw gyro X,Y,Z (131 per deg/s), ~50 Hz;
    * header `t,Ax,Ay,Az,Gx,Gy,Gz`: time in s, accel in g, gyro in deg/s; the rate comes from the times.
    A garbled row (wrong column count, not a number) is skipped and counted in `extra['garbled']`.
    """
    lines = [ln.strip() for ln in io.StringIO(text) if ln.strip()]
    if not lines:
        raise InputError(f"{source}: empty stream")
    header = [h.strip().lower() for h in lines[0].split(",")]
    timed = header[:1] == ["t"]
    if timed and header != ["t", "ax", "ay", "az", "gx", "gy", "gz"]:
        raise InputError(f"{source}: header {lines[0][:60]!r}, expected t,Ax,Ay,Az,Gx,Gy,Gz")
    rows, garbled = [], 0
    for line in lines[1:] if timed else lines:
        parts = line.split(",")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            garbled += 1
            continue
        if len(vals) != (7 if timed else 6) or not all(np.isfinite(vals)):
            garbled += 1
            continue
        rows.append(vals)
    if len(rows) < 2:
        raise InputError(f"{source}: {len(rows)} readable rows, a stream needs at least 2")
    a = np.asarray(rows)
    if timed:
        t = a[:, 0]
        span = t[-1] - t[0]
        if not span > 0:
            raise InputError(f"{source}: times do not increase")
        rate = (len(t) - 1) / span
        accel, gyro = a[:, 1:4], a[:, 4:7]
    else:
        rate = PAPER_RATE_HZ
        accel, gyro = a[:, 0:3] / COUNTS_PER_G, a[:, 3:6] / GYRO_COUNTS_PER_DPS
    rec = ImuRecording(accel=accel, gyro=gyro, rate_hz=float(rate), label=None, source=source,
                       extra={"garbled": garbled, "format": "timed-g" if timed else "raw6"})
    if timed:
        rec.extra["t"] = a[:, 0]
    return rec


def load_stream(path) -> ImuRecording:
    """Load a raw glove capture (`data_from_Arduino.csv` or `imu_data.csv` style) as one unlabelled recording."""
    path = Path(path)
    return parse_stream(_read_text(path, "glove stream"), str(path))
