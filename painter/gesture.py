"""Gesture recognition: the paper's 30 accelerometer features and the classifiers built on them.

Features (the paper): Butterworth low-pass, order 3, normalised cut-off 0.2, applied with `filtfilt`; each
axis cut into 10 equal windows of floor(N/10) samples and averaged -> 30 numbers.
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
from scipy.signal import butter, filtfilt

from .errors import InputError
from .fileio import atomic_write_text, read_json
from .glove import ImuRecording

N_WINDOWS = 10
REJECT = "-"


def paper_features(rec: ImuRecording | np.ndarray) -> np.ndarray:
    """The paper's 30 features of one gesture: filtfilt(butter(3, 0.2)) then 10 window means per axis."""
    accel = rec.accel if isinstance(rec, ImuRecording) else np.asarray(rec, dtype=float)
    if accel.ndim != 2 or accel.shape[1] != 3 or len(accel) < N_WINDOWS:
        raise InputError(f"a gesture needs at least {N_WINDOWS} samples of 3 axes, got shape {accel.shape}")
    b, a = butter(3, 0.2)
    padlen = min(3 * max(len(a), len(b)), len(accel) - 1)
    smooth = filtfilt(b, a, accel, axis=0, padlen=padlen)
    w = len(accel) // N_WINDOWS
    return smooth[: w * N_WINDOWS].reshape(N_WINDOWS, w, 3).mean(axis=1).T.reshape(-1)


def feature_matrix(recs) -> np.ndarray:
    return np.vstack([paper_features(r) for r in recs])


class GestureModel:
    """A fitted classifier over paper features with a rejection threshold on its top probability."""

    def __init__(self, pipeline, classes, threshold: float = 0.0, card: dict | None = None):
        self.pipeline = pipeline
        self.classes = list(classes)
        self.threshold = float(threshold)
        self.card = card or {}

    def predict_proba(self, recs) -> np.ndarray:
        return self.pipeline.predict_proba(feature_matrix(recs))

    def predict(self, recs) -> list[tuple[str, float]]:
        """(label or '-', confidence) for each recording."""
        proba = self.predict_proba(recs)
        out = []
        for p in proba:
            k = int(np.argmax(p))
            label = str(self.pipeline.classes_[k])
            out.append((label if p[k] >= self.threshold else REJECT, float(p[k])))
        return out

    def save(self, path) -> Path:
        """Save as skops (no pickle) plus a JSON card beside it."""
        import skops.io as sio

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.skops")
        sio.dump(self.pipeline, tmp, compression=zipfile.ZIP_DEFLATED, compresslevel=9)
        tmp.replace(path)
        card = dict(self.card, classes=self.classes, threshold=self.threshold, kind="skops")
        atomic_write_text(path.with_suffix(".json"), json.dumps(card, indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path) -> "GestureModel":
        """Load a skops model, trusting only the scikit-learn types a gesture model is built of."""
        import skops.io as sio

        path = Path(path)
        if not path.exists():
            raise InputError(f"{path}: no such gesture model")
        try:
            untrusted = sio.get_untrusted_types(file=path)
            allowed = [t for t in untrusted if t.startswith(("sklearn.", "numpy.", "scipy."))]
            if set(untrusted) - set(allowed):
                raise InputError(f"{path}: model holds types that are not trusted: {sorted(set(untrusted) - set(allowed))}")
            pipeline = sio.load(path, trusted=allowed)
        except InputError:
            raise
        except Exception as e:  # skops raises many kinds on a file that is not a skops archive
            raise InputError(f"{path}: not a skops gesture model ({e.__class__.__name__}); pickle files are refused") from None
        card_path = path.with_suffix(".json")
        card = read_json(card_path, "model card") if card_path.exists() else {}
        return cls(pipeline, card.get("classes", list(pipeline.classes_)), card.get("threshold", 0.0), card)


def train_rf(recs, seed: int = 0, n_estimators: int = 150, max_depth: int | None = 16,
             reject_quantile: float = 0.02, card: dict | None = None) -> GestureModel:
    """A standardised random forest on the paper features; the rejection threshold is set so that
    `reject_quantile` of held-out training gestures would be rejected (calibrated on out-of-bag votes)."""
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    X = feature_matrix(recs)
    y = np.array([r.label for r in recs])
    rf = RandomForestClassifier(n_estimators=n_estimators, max_depth=max_depth, random_state=seed, min_samples_leaf=2,
                                oob_score=True, n_jobs=1)
    pipe = make_pipeline(StandardScaler(), rf)
    pipe.fit(X, y)
    oob = rf.oob_decision_function_
    oob = oob[np.isfinite(oob).all(axis=1)]
    threshold = float(np.quantile(oob.max(axis=1), reject_quantile)) if len(oob) else 0.0
    card = dict(card or {}, model="rf", n_train=int(len(y)), oob_accuracy=round(float(rf.oob_score_), 4))
    return GestureModel(pipe, pipe.classes_, threshold, card)


DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "models" / "gesture.skops"


def default_model() -> GestureModel:
    return GestureModel.load(DEFAULT_MODEL)
