"""Gesture recognition: the paper's 30 accelerometer features, its protocol, and the models built on them.

Features (the paper): Butterworth low-pass, order 3, normalised cut-off 0.2, applied with `filtfilt`; each
axis cut into 10 equal windows of floor(N/10) samples and averaged -> 30 numbers.

Models: `rf` (the paper's: a standardised random forest over the 30 features) and `strong` (a 1-D CNN over
the resampled gesture, `painter.gestnet`). Both learn an explicit "not a gesture" class from simulated
shakes, random motions, half letters and still hands, and reject a gesture whose best symbol probability is
below a threshold calibrated on held-out gestures (a set false-rejection rate).
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
from scipy.signal import butter, lfilter, lfilter_zi

from .errors import InputError
from .fileio import atomic_write_bytes, atomic_write_text, read_json
from .glove import ImuRecording, implausible

N_WINDOWS = 10
REJECT = "-"
MODEL_KINDS = ("rf", "strong")
_MODELS = Path(__file__).resolve().parent.parent / "models"
DEFAULT_MODEL = _MODELS / "gesture.safetensors"
_LEGACY_MODEL = _MODELS / "gesture.skops"


_BUTTER = butter(3, 0.2)  # the paper's low-pass, designed once
_ZI = lfilter_zi(*_BUTTER)[None, :, None]  # its steady-state initial conditions (65 us to compute), once too
#: filtfilt's default odd extension at either end: 12 samples, fewer for a gesture shorter than 13
PAD = 3 * max(map(len, _BUTTER))
SMOOTH_CHUNK = 1024  # gestures low-passed in one pass: a few (1024, longest + 2 PAD, 3) arrays at a time


def _accel(rec: ImuRecording | np.ndarray) -> np.ndarray:
    accel = rec.accel if isinstance(rec, ImuRecording) else np.asarray(rec, dtype=float)
    if accel.ndim != 2 or accel.shape[1] != 3 or len(accel) < N_WINDOWS:
        raise InputError(f"a gesture needs at least {N_WINDOWS} samples of 3 axes, got shape {accel.shape}")
    return accel


def _smoothed_many(recs) -> list[np.ndarray]:
    """The paper's low-pass of each gesture, filtfilt(butter(3, 0.2)) of each axis as scipy computes it (odd
    extension of up to `PAD` samples at either end, initial conditions from the first sample), for all gestures at
    once: their extended signals are stacked left-aligned and filtered along time in one pass each way. The
    filter is causal, so what lies after a gesture's end in its row never reaches its own samples."""
    accels = [_accel(r) for r in recs]
    if len(accels) > SMOOTH_CHUNK:  # bounded memory
        return [x for k in range(0, len(accels), SMOOTH_CHUNK) for x in _smoothed_many(accels[k:k + SMOOTH_CHUNK])]
    if not accels:
        return []
    b, a = _BUTTER
    pads = [min(PAD, len(x) - 1) for x in accels]
    lens = np.array([len(x) + 2 * p for x, p in zip(accels, pads)])
    ext = np.zeros((len(accels), lens.max(), 3))
    for i, (x, p) in enumerate(zip(accels, pads)):  # scipy's odd extension
        ext[i, :lens[i]] = np.concatenate([2 * x[0] - x[p:0:-1], x, 2 * x[-1] - x[-2:-p - 2:-1]])
    fwd, _ = lfilter(b, a, ext, axis=1, zi=_ZI * ext[:, :1])
    t = np.arange(lens.max())
    back = np.clip(lens[:, None] - 1 - t[None, :], 0, None)  # each row's own samples, last first
    rev = np.take_along_axis(fwd, back[:, :, None], axis=1)
    out, _ = lfilter(b, a, rev, axis=1, zi=_ZI * rev[:, :1])
    return [out[i, :lens[i]][::-1][p:p + len(x)] for i, (x, p) in enumerate(zip(accels, pads))]


def _smoothed(rec: ImuRecording | np.ndarray) -> np.ndarray:
    """The paper's low-pass of one gesture: filtfilt(butter(3, 0.2)) of each axis."""
    return _smoothed_many([rec])[0]


def _window_means(smooth: np.ndarray) -> np.ndarray:
    w = len(smooth) // N_WINDOWS
    return smooth[: w * N_WINDOWS].reshape(N_WINDOWS, w, 3).mean(axis=1).T.reshape(-1)


def paper_features(rec: ImuRecording | np.ndarray) -> np.ndarray:
    """The paper's 30 features of one gesture: filtfilt(butter(3, 0.2)) then 10 window means per axis."""
    return _window_means(_smoothed(rec))


def feature_matrix(recs) -> np.ndarray:
    """Paper features of many recordings, one row each."""
    return np.vstack([_window_means(s) for s in _smoothed_many(recs)])


EXEMPLAR_LEN = 32  # points a gesture is resampled to for DTW against the user's own recordings
DTW_BAND = EXEMPLAR_LEN // 8  # Sakoe-Chiba band: two gestures' timings may differ by 1/8 of the gesture


def exemplar_sequences(recs) -> np.ndarray:
    """(n, EXEMPLAR_LEN, 3): each gesture low-passed as the paper does, resampled over its whole duration."""
    smooth = _smoothed_many(recs)
    out = np.empty((len(smooth), EXEMPLAR_LEN, 3))
    for i, x in enumerate(smooth):
        pos = np.linspace(0, len(x) - 1, EXEMPLAR_LEN)
        out[i] = np.column_stack([np.interp(pos, np.arange(len(x)), x[:, k]) for k in range(3)])
    return out


def dtw_distances(A: np.ndarray, B: np.ndarray, band: int = DTW_BAND) -> np.ndarray:
    """(len(A), len(B)) dynamic-time-warping costs between sequences (n, L, 3) (Euclidean step cost, steps
    within `band` of the diagonal), all pairs at once, row by row: with t_j = c_ij + min(D[i-1, j-1],
    D[i-1, j]), the recurrence D[i, j] = min(t_j, c_ij + D[i, j-1]) is C_j + min over k <= j of (t_k - C_k),
    C the running sum of row i's step costs: a cumulative minimum, no loop over j."""
    if len(A) > 256:  # bounded memory: (2 band + 1, 256 len(B)) per step
        return np.vstack([dtw_distances(A[k:k + 256], B, band) for k in range(0, len(A), 256)])
    At = np.ascontiguousarray(np.asarray(A, np.float32).transpose(2, 1, 0))  # (3, L, a): one plane an axis
    Bt = np.ascontiguousarray(np.asarray(B, np.float32).transpose(2, 1, 0))  # (3, L, b)
    L, n = At.shape[1], len(A) * len(B)
    prev = np.full((L + 1, n), np.inf, np.float32)  # D of the last row over j = -1 .. L-1, one column a pair
    row = prev.copy()
    for i in range(L):
        lo, hi = max(0, i - band), min(L, i + band + 1)
        c = np.zeros((hi - lo, len(A), len(B)), np.float32)
        for k in range(3):
            c += np.square(At[k, i][None, :, None] - Bt[k, lo:hi, None, :])
        c = np.sqrt(c, out=c).reshape(hi - lo, n)
        if i == 0:
            t = np.full(c.shape, np.inf, np.float32)
            t[0] = c[0]
        else:
            t = c + np.minimum(prev[lo:hi], prev[lo + 1:hi + 1])  # from (i-1, j-1) or (i-1, j)
        C = np.cumsum(c, axis=0)
        row[lo + 1:hi + 1] = C + np.minimum.accumulate(t - C, axis=0)
        row[lo] = np.inf  # outside the band: unreachable (the buffer held row i-2 there)
        if hi < L:
            row[hi + 1] = np.inf
        prev, row = row, prev
    return prev[L].reshape(len(A), len(B)).astype(float)


# ----------------------------------------------------------------------------- the paper's protocol

PAPER_GRID = {"n_estimators": [50, 100, 200, 300], "max_depth": [2, 3, 4, 6]}


def paper_protocol(recs, seed: int = 0, test_size: float = 0.4, n_jobs: int = 1, grid: dict | None = None) -> dict:
    """The paper's experiment: stratified 60/40 split, StandardScaler + random forest grid-searched over
    50/100/200/300 trees and depth 2/3/4/6 with 5-fold stratified CV; test accuracy, weighted P/R.

    `grid` replaces the paper's grid (for quick checks only).
    A class with fewer than 2 recordings cannot be split by stratification (one recording cannot be in both
    train and test), so it is left out and named under `excluded`; CV uses min(5, smallest train class) folds.
    """
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.metrics import accuracy_score, confusion_matrix, precision_score, recall_score
    from sklearn.model_selection import GridSearchCV, StratifiedKFold, train_test_split
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    labels = np.array([r.label for r in recs])
    names, counts = np.unique(labels, return_counts=True)
    excluded = {str(n): int(c) for n, c in zip(names, counts) if c < 2}
    keep = ~np.isin(labels, list(excluded))
    if len(set(labels[keep])) < 2:
        raise InputError("the paper protocol needs at least two symbols with >= 2 recordings each")
    X, y = feature_matrix([r for r, k in zip(recs, keep) if k]), labels[keep]
    try:
        Xtr, Xte, ytr, yte = train_test_split(X, y, test_size=test_size, stratify=y, random_state=seed)
    except ValueError as e:  # too few recordings for every symbol to be on both sides
        raise InputError(f"{len(y)} recordings of {len(set(y))} symbols cannot be split "
                         f"{1 - test_size:.0%}/{test_size:.0%} by symbol: {e}") from None
    folds = int(min(5, np.unique(ytr, return_counts=True)[1].min()))
    if folds < 2:
        raise InputError("too few recordings per symbol for cross-validation")
    pipe = Pipeline([("scale", StandardScaler()), ("rf", RandomForestClassifier(random_state=seed))])
    grid = GridSearchCV(pipe, {f"rf__{k}": v for k, v in (grid or PAPER_GRID).items()},
                        cv=StratifiedKFold(folds, shuffle=True, random_state=seed), n_jobs=n_jobs)
    grid.fit(Xtr, ytr)
    pred = grid.predict(Xte)
    classes = sorted(set(y))
    return {
        "accuracy": float(accuracy_score(yte, pred)),
        "precision": float(precision_score(yte, pred, average="weighted", zero_division=0)),
        "recall": float(recall_score(yte, pred, average="weighted", zero_division=0)),
        "best_params": {"n_estimators": grid.best_params_["rf__n_estimators"],
                        "max_depth": grid.best_params_["rf__max_depth"]},
        "n_train": int(len(ytr)), "n_test": int(len(yte)), "classes": classes,
        "confusion": confusion_matrix(yte, pred, labels=classes).tolist(),
        "cv_folds": folds, "excluded": excluded, "seed": seed,
    }


# ----------------------------------------------------------------------------- models

class GestureModel:
    """A fitted gesture classifier with an explicit "not a gesture" class and a rejection threshold.

    `kind` 'rf': `estimator` is a scikit-learn pipeline over the paper features (saved with skops).
    `kind` 'strong': `estimator` is a `painter.gestnet.GestureNet` (saved as safetensors + JSON card).
    """

    def __init__(self, estimator, classes, threshold: float = 0.0, card: dict | None = None, kind: str = "rf"):
        self.estimator = estimator
        self.classes = [str(c) for c in classes]
        self.threshold = float(threshold)
        self.card = card or {}
        self.kind = kind
        self.exemplars = None  # strong models: (sequences, labels, DTW distance scale) of the user's recordings

    @property
    def pipeline(self):  # the name the first version used
        return self.estimator

    @property
    def symbols(self) -> list[str]:
        """The symbols this model knows (its classes without the "not a gesture" class)."""
        return [c for c in self.classes if c != REJECT]

    @property
    def mount(self) -> np.ndarray | None:
        """The rotation (3x3) that turns this glove's sensor frame into the frame the model was trained in,
        for a glove whose board sits otherwise on the hand (`fit_mount`; card key `glove_mount`); None for
        the nominal glove."""
        m = self.card.get("glove_mount")
        return None if m is None else np.asarray(m, dtype=float)

    def predict_proba(self, recs) -> np.ndarray:
        """Probabilities (n, len(classes)), columns in the order of `classes`."""
        return self._proba_and_near(list(recs))[0]

    def _network_proba(self, recs: list) -> np.ndarray:
        """The estimator's probabilities, without the user's recordings taken in (`recs` already in the
        model's sensor frame)."""
        if self.kind != "strong":
            return self.estimator.predict_proba(feature_matrix(recs))
        import torch

        from . import gestnet
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # convolutions this small: a second thread costs more than it gives
        try:
            return gestnet.predict_proba(self.estimator, recs)
        finally:
            torch.set_num_threads(threads)

    def _proba_and_near(self, recs: list) -> tuple[np.ndarray, np.ndarray]:
        """Class probabilities and how surely each gesture is among the user's own (`_exemplar_mix`; 0 for
        models without the user's recordings)."""
        near = np.zeros(len(recs))
        if not recs:
            return np.zeros((0, len(self.classes))), near
        mount = self.mount
        if mount is not None:
            recs = [r.rotated(mount) for r in recs]
        proba = self._network_proba(recs)
        if self.exemplars is not None:
            proba, near = self._exemplar_mix(proba, self._exemplar_distances(recs))
        return proba, near

    # How the user's own recordings (exemplars) change the network's answer. Chosen on the shared recordings
    # (one-shot, three-shot and one-letter-recorded-once splits, three training seeds) together with simulated
    # users and non-gestures, which must not get worse: see the README's gesture section.
    #: a gesture is among the user's own when its nearest recording of theirs is closer than NEAR x the scale
    #: (half the median distance from one of their recordings to the nearest of another symbol)
    NEAR = 1.75
    #: there, the DTW ranking of the symbols the user recorded, softmax(-(d_c / scale)^2 / SHARPNESS), is
    #: multiplied into the network's probabilities of those symbols
    SHARPNESS = 0.25
    #: the nearest of n recordings of a symbol lies about n^-COUNT_EXPONENT as far as one recording does
    #: (median DTW distances, 12 simulated users drawing 10 symbols 12 times: 0.155; the writer's 49: 0.13), so
    #: the ranking scales each symbol's distance by (n_c / n_most)^COUNT_EXPONENT: a letter recorded once is
    #: not outranked by one recorded 12 times for having fewer recordings to be near (the writer's J_1)
    COUNT_EXPONENT = 0.15
    #: there, a symbol the user did not record keeps UNRECORDED^w of its probability before all are
    #: renormalised: a prior that near the user's own gestures takes their recorded symbols as 1 / UNRECORDED
    #: times as likely as the others (docs/notes/gesture.md, "The symbols a user recorded, taken as likelier")
    UNRECORDED = 0.2
    #: a gesture this surely among the user's own is never rejected
    BYPASS = 0.9

    def _exemplar_mix(self, proba: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The network's probabilities `proba` with the user's recordings taken in (`dist`: DTW distance to
        the nearest recording of each class, inf where the user recorded none); and each gesture's nearness.

        Nearness w = sigmoid((NEAR s - d_min) / (0.1 s)). The probabilities of the symbols the user recorded
        become p_c Q_c^w, renormalised so that together they keep the network's share: near the user's own
        gestures the DTW ranking Q is a second opinion as strong as the network, far from them it has no
        say. Q ranks the distances as if every symbol had as many recordings as the most recorded one
        (`COUNT_EXPONENT`); the nearness takes them as they are. Then the symbols the user did not record
        are multiplied by UNRECORDED^w and every probability renormalised: near the user's gestures the
        network must find an unrecorded symbol 1 / UNRECORDED times as likely as a recorded one to keep it
        (the writer's K read as Q, a symbol he never recorded); far from them (w = 0) nothing changes."""
        _, labels, scale = self.exemplars
        classes = np.array(self.classes)
        rec = np.isfinite(dist).all(axis=0)
        d = dist[:, rec]
        n = np.array([np.count_nonzero(labels == c) for c in classes[rec]])
        z = -((d * (n / n.max()) ** self.COUNT_EXPONENT / scale) ** 2) / self.SHARPNESS
        q = np.exp(z - z.max(axis=1, keepdims=True))
        q /= q.sum(axis=1, keepdims=True)
        w = 1 / (1 + np.exp(np.clip((d.min(axis=1) - self.NEAR * scale) / (0.1 * scale), -50, 50)))
        group = proba[:, rec].sum(axis=1, keepdims=True)
        inner = np.maximum(proba[:, rec], 1e-12) * q ** w[:, None]
        out = proba.copy()
        out[:, rec] = group * inner / inner.sum(axis=1, keepdims=True)
        unrecorded = ~rec & (classes != REJECT)
        out[:, unrecorded] *= (self.UNRECORDED ** w)[:, None]
        return out / out.sum(axis=1, keepdims=True), w

    def _exemplar_distances(self, recs) -> np.ndarray:
        """DTW distance (`dtw_distances`) from each gesture to the nearest of the user's recordings of each
        class (n, len(classes)); inf for the classes the user did not record."""
        seqs, labels, _ = self.exemplars
        d = dtw_distances(exemplar_sequences(recs), seqs)
        out = np.full((len(recs), len(self.classes)), np.inf)
        for j, c in enumerate(self.classes):
            mask = labels == c
            if mask.any():
                out[:, j] = d[:, mask].min(axis=1)
        return out

    def predict(self, recs) -> list[tuple[str, float]]:
        """(label or '-', confidence) for each recording.

        '-' when the best symbol's probability is below the calibrated threshold (the "not a gesture" class
        takes probability from the symbols, so a shake or half a letter falls below it), unless the gesture is
        surely among the user's own (`BYPASS`) and its symbol one the user recorded; and always, with
        confidence 1, for a recording that cannot be a gesture (`glove.implausible`: longer than
        `MAX_GESTURE_S`, or not in g). The shipped network read 30 s of a still hand as M, and a random
        forest a gesture sent in g but read as raw counts as L."""
        recs = list(recs)
        proba, near = self._proba_and_near(recs)
        sym = np.flatnonzero([c != REJECT for c in self.classes])
        recorded = set(self.exemplars[1]) if self.exemplars is not None else set()
        out = []
        for rec, p, w in zip(recs, proba, near):
            if implausible(rec):  # longer than any gesture, or not in g: whatever the network makes of it
                out.append((REJECT, 1.0))
                continue
            best = int(sym[np.argmax(p[sym])])
            bypass = w >= self.BYPASS and self.classes[best] in recorded
            if p[best] < self.threshold and not bypass:
                out.append((REJECT, float(1 - p[best])))
            else:
                out.append((self.classes[best], float(p[best])))
        return out

    def save(self, path) -> Path:
        """Save without pickle (skops for rf, safetensors for strong) plus a JSON card beside it."""
        path = Path(path)
        card = dict(self.card, classes=self.classes, threshold=self.threshold, kind=self.kind, file=path.name)
        if self.kind == "strong":
            from safetensors.torch import save as st_save
            state = {k: v.contiguous() for k, v in self.estimator.state_dict().items()}
            if self.exemplars is not None:
                import torch
                state["exemplar_sequences"] = torch.from_numpy(np.ascontiguousarray(self.exemplars[0], np.float32))
                card.update(exemplar_labels=[str(x) for x in self.exemplars[1]], exemplar_scale=self.exemplars[2])
            atomic_write_bytes(path, st_save(state, metadata={"card": json.dumps(card)}))
        else:
            import skops.io as sio
            atomic_write_bytes(path, sio.dumps(self.estimator, compression=zipfile.ZIP_DEFLATED, compresslevel=9))
        atomic_write_text(path.with_suffix(".json"), json.dumps(card, indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path) -> "GestureModel":
        """Load a model file (skops or safetensors, told apart by content); pickle files are refused."""
        path = Path(path)
        if path.suffix == ".json" and path.is_file():  # the card: load the model it was written beside
            name = read_json(path, "model card").get("file")
            if not isinstance(name, str) or not (path.parent / name).is_file():
                raise InputError(f"{path}: model card names no model file beside it")
            path = path.parent / name
        if not path.is_file():
            raise InputError(f"{path}: no such gesture model")
        with open(path, "rb") as f:
            head = f.read(4)
        return _load_skops(path) if head[:2] == b"PK" else _load_strong(path)


def _load_skops(path: Path) -> GestureModel:
    import skops.io as sio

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
    return GestureModel(pipeline, card.get("classes", list(pipeline.classes_)), card.get("threshold", 0.0), card, "rf")


def _load_strong(path: Path) -> GestureModel:
    from safetensors import SafetensorError, safe_open

    from . import gestnet

    try:
        with safe_open(str(path), framework="pt") as f:
            card = json.loads((f.metadata() or {}).get("card", "{}"))
            state = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError) as e:
        raise InputError(f"{path}: not a gesture model (skops or safetensors): {e.__class__.__name__}") from None
    try:
        classes = card["classes"]
        canonical = bool(card.get("canonical", False))
        if card.get("ensemble"):
            net = gestnet.GestureEnsemble([gestnet.GestureNet(len(classes), int(m.get("width") or 64), canonical,
                                                              int(m.get("context") or 0))
                                           for m in card["ensemble"]])
        else:
            net = gestnet.GestureNet(len(classes), int(card.get("width", 64)), canonical,
                                     int(card.get("context") or 0))
        seqs = state.pop("exemplar_sequences", None)
        state.pop("exemplar_features", None)  # paper-feature exemplars of models before 2026-12-14: not used
        net.load_state_dict(state)
    except (KeyError, RuntimeError, TypeError) as e:
        raise InputError(f"{path}: safetensors file is not a strong gesture model ({e.__class__.__name__})") from None
    net.eval()
    model = GestureModel(net, classes, card.get("threshold", 0.0), card, "strong")
    if seqs is not None and len(card.get("exemplar_labels", [])) == len(seqs):
        model.exemplars = (seqs.numpy().astype(float), np.array(card["exemplar_labels"]), float(card["exemplar_scale"]))
    return model


def _calibrate(proba: np.ndarray, classes: list[str], y_true: np.ndarray, frr: float) -> float:
    """The rejection threshold: the `frr` quantile of the best symbol probability on held-out true gestures."""
    sym = np.array([c != REJECT for c in classes])
    pos = np.array([t != REJECT for t in y_true])
    if not pos.any():
        return 0.0
    best = proba[pos][:, sym].max(axis=1)
    return float(np.quantile(best, frr))


def _with_negatives(recs, negatives):
    X = list(recs) + list(negatives)
    y = np.array([r.label for r in recs] + [REJECT] * len(negatives))
    return X, y


def train_rf(recs, seed: int = 0, n_estimators: int = 200, max_depth: int | None = 16, negatives=(),
             frr: float = 0.02, card: dict | None = None, reject_quantile: float | None = None) -> GestureModel:
    """A standardised random forest on the paper features, with `negatives` as the "not a gesture" class;
    the threshold is the `frr` quantile of out-of-bag best-symbol probabilities of true gestures."""
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    frr = reject_quantile if reject_quantile is not None else frr
    X, y = _with_negatives(recs, negatives)
    rf = RandomForestClassifier(n_estimators=n_estimators, max_depth=max_depth, random_state=seed, min_samples_leaf=2,
                                oob_score=True, n_jobs=1)
    pipe = make_pipeline(StandardScaler(), rf)
    pipe.fit(feature_matrix(X), y)
    classes = [str(c) for c in pipe.classes_]
    oob = rf.oob_decision_function_
    ok = np.isfinite(oob).all(axis=1)
    threshold = _calibrate(oob[ok], classes, y[ok], frr) if ok.any() else 0.0
    card = dict(card or {}, model="rf", n_train=int(len(y)), n_negatives=len(negatives),
                oob_accuracy=round(float(rf.oob_score_), 4), calibration=f"oob, false rejection {frr}")
    return GestureModel(pipe, classes, threshold, card, "rf")


#: the share of training draws that are the user's own (real) recordings, however many simulated gestures
#: beside them. A fixed weight per recording (10 until 2026-12-25) made 5 recordings 3.8 % of a 5-letter model
#: of 100 simulated users but 49 recordings 0.17 % of the shipped model of 6000 users, whose command (at 1000
#: users) then read the writer's recordings it was not trained on as Q: 0.75 / 0.75 of them on two splits,
#: against 0.92 / 0.92 at 5 % (`tools/bench_gesture.py --writer-users 1000`; docs/notes/gesture.md, "the
#: user's recordings drawn a twentieth of the time")
REAL_SHARE = 0.05


def real_weight(n_real: int, n_simulated: int, share: float = REAL_SHARE) -> float:
    """The sampling weight of one real recording among `n_simulated` simulated gestures (weight 1 each) that
    makes the real ones `share` of the draws; never below 1 (a real recording counts at least as much as a
    simulated one)."""
    if not 0 <= share < 1:
        raise ValueError(f"real share must be in [0, 1), got {share}")
    if n_real == 0 or n_simulated == 0:
        return 1.0
    return max(1.0, share * n_simulated / ((1 - share) * n_real))


def train_strong(recs, seed: int = 0, negatives=(), epochs: int = 20, width: int = 64, frr: float = 0.01,
                 real_share: float = REAL_SHARE, card: dict | None = None, progress=None, calibration=None,
                 canonical: bool = True, context: int | None = None) -> GestureModel:
    """The user-independent CNN (`painter.gestnet`); the recordings that are not synthetic (the user's own)
    are drawn `real_share` of the time among the simulated ones (`real_weight`). The rejection threshold is
    the `frr` quantile of the best symbol probability on `calibration` (gestures of users left out of
    training; label None = not a gesture), or, without it, on 10 % of the gestures held out of training (same
    users: an optimistic calibration)."""
    from . import gestnet

    X, y = _with_negatives(recs, negatives)
    classes = sorted(set(y) - {REJECT}) + ([REJECT] if REJECT in set(y) else [])
    yi = np.array([classes.index(c) for c in y])
    rng = np.random.default_rng(seed)
    calibration = list(calibration or [])
    val = rng.random(len(y)) < 0.1 if len(y) >= 50 and not calibration else np.zeros(len(y), bool)
    raw, dur = gestnet.raw_sequences(X)
    real = np.array([not str(r.source).startswith("synthetic") for r in X])
    tr = ~val
    weight = real_weight(int((real & tr).sum()), int((~real & tr).sum()), real_share)
    w = np.where(real, weight, 1.0)
    net = gestnet.fit(raw[tr], dur[tr], yi[tr], len(classes), w[tr], epochs=epochs, width=width, seed=seed,
                      progress=progress, canonical=canonical, context=context, user=real[tr])
    cal = calibration or [X[i] for i in np.flatnonzero(val)]
    cal_y = _labels(calibration) if calibration else y[val]
    threshold, stats = _calibrated(net, classes, cal, cal_y, frr)
    card = dict(card or {}, model="strong", seed=seed, width=width, context=net.context, epochs=epochs,
                canonical=canonical,
                n_train=int(tr.sum()), n_negatives=len(negatives), n_real=int(real.sum()), real_share=real_share,
                real_weight=round(weight, 3), user_augmentation=dict(gestnet.AUG_USER),
                **stats,
                calibration=(f"{'users left out of training' if calibration else '10% held out'}, "
                             f"false rejection {frr}"))
    model = GestureModel(net, classes, threshold, card, "strong")
    model.exemplars = _exemplars([r for r, is_real in zip(X, real) if is_real and r.label != REJECT])
    return model


def _labels(recs) -> np.ndarray:
    """Labels of recordings, REJECT for a non-gesture (label None)."""
    return np.array([REJECT if r.label is None else r.label for r in recs])


def _calibrated(net, classes: list[str], cal, cal_y: np.ndarray, frr: float) -> tuple[float, dict]:
    """The rejection threshold of a strong net on calibration gestures `cal` (false rejection `frr`), and
    what it does there: accuracy (a rejection counts as wrong), false rejections, non-gestures rejected."""
    from . import gestnet

    stats = {"val_accuracy": None, "n_calibration": len(cal)}
    if not len(cal):
        return 0.0, stats
    proba = gestnet.predict_proba(net, cal)
    threshold = _calibrate(proba, classes, cal_y, frr)
    sym = np.array([c != REJECT for c in classes])
    rejected = proba[:, sym].max(axis=1) < threshold
    letters = cal_y != REJECT
    pred = np.array(classes)[np.flatnonzero(sym)[proba[:, sym].argmax(axis=1)]]
    stats["val_accuracy"] = round(float(np.mean((pred == cal_y)[letters] & ~rejected[letters])), 4)
    stats["calibration_false_rejection"] = round(float(rejected[letters].mean()), 4)
    if (~letters).any():
        stats["calibration_non_gestures_rejected"] = round(float(rejected[~letters].mean()), 4)
    return threshold, stats


def ensemble(models: list[GestureModel], calibration, frr: float = 0.01, card: dict | None = None) -> GestureModel:
    """One strong model of several trained apart (`gestnet.GestureEnsemble`: their probabilities averaged),
    its rejection threshold calibrated again on `calibration` (gestures of users none of them was trained on;
    label None = not a gesture). An ensemble among `models` gives its members (so a shipped ensemble can be
    extended). The members must know the same symbols; the first one's exemplars (the user's own recordings)
    are kept, and the glove mount they were fitted to (`fit_mount`), which must be the same for all."""
    from . import gestnet

    for m in models:
        if m.kind != "strong":
            raise InputError("only strong models can be combined")
    if len({json.dumps(m.card.get("glove_mount")) for m in models}) > 1:
        raise InputError("the models are fitted to different glove mounts; combine them as trained, then fit "
                         "the glove once with `dronelight gesture mount`")
    mount = {k: models[0].card[k] for k in ("glove_mount", "glove_mount_fit") if k in models[0].card}
    models = [member for m in models for member in _members(m)]
    if len(models) < 2:
        raise InputError("an ensemble needs at least two models")
    for m in models:
        if m.classes != models[0].classes:
            raise InputError("the models know different symbols; train them with the same --letters")
    try:
        net = gestnet.GestureEnsemble([m.estimator for m in models])
    except ValueError as e:
        raise InputError(str(e)) from None
    net.eval()
    calibration = list(calibration)
    threshold, stats = _calibrated(net, models[0].classes, calibration, _labels(calibration), frr)
    members = [{k: m.card.get(k) for k in ("command", "seed", "width", "context", "epochs", "canonical", "data",
                                           "val_accuracy")}
               for m in models]
    card = dict(card or {}, model="strong", canonical=net.canonical, ensemble=members, **stats, **mount,
                calibration=f"users left out of every member's training, false rejection {frr}")
    model = GestureModel(net, models[0].classes, threshold, card, "strong")
    model.exemplars = models[0].exemplars
    return model


def _members(model: GestureModel) -> list[GestureModel]:
    """An ensemble's members as models of their own (their cards from the ensemble's); a single model as is."""
    if not model.card.get("ensemble"):
        return [model]
    out = []
    for net, card in zip(model.estimator.members, model.card["ensemble"]):
        member = GestureModel(net, model.classes, model.threshold, dict(card), "strong")
        member.exemplars = model.exemplars
        out.append(member)
    return out


def _exemplars(recs):
    """The user's own recordings as exemplars: sequences (`exemplar_sequences`), labels, and a distance scale
    (half the median DTW distance from a recording to the nearest recording of another symbol)."""
    if len({r.label for r in recs}) < 2:
        return None
    seqs = exemplar_sequences(recs)
    labels = np.array([r.label for r in recs])
    d = dtw_distances(seqs, seqs)
    other = np.where(labels[:, None] != labels[None, :], d, np.inf).min(axis=1)
    return seqs, labels, float(0.5 * np.median(other))


def train(recs, model: str = "strong", seed: int = 0, negatives=(), **kw) -> GestureModel:
    """Train a model of `model` kind ('rf' or 'strong')."""
    if model == "rf":
        return train_rf(recs, seed=seed, negatives=negatives, **{k: v for k, v in kw.items() if k in ("card", "frr")})
    if model == "strong":
        return train_strong(recs, seed=seed, negatives=negatives, **kw)
    raise InputError(f"unknown model kind {model!r}; choose from {', '.join(MODEL_KINDS)}")


def evaluate(model: GestureModel, recs) -> dict:
    """Accuracy (a rejected gesture counts as wrong), rejections, per-class accuracy and confusion counts."""
    recs = [r for r in recs]
    if not recs:
        raise InputError("no recordings to evaluate")
    truth = [r.label for r in recs]
    pred = [lab for lab, _ in model.predict(recs)]
    per_class, confusion = {}, {}
    for t, p in zip(truth, pred):
        confusion.setdefault(t, {}).setdefault(p, 0)
        confusion[t][p] += 1
    for t in confusion:
        per_class[t] = round(confusion[t].get(t, 0) / sum(confusion[t].values()), 4)
    return {"accuracy": float(np.mean([t == p for t, p in zip(truth, pred)])), "n": len(recs),
            "rejected": int(sum(p == REJECT for p in pred)), "per_class": per_class, "confusion": confusion}


#: `fit_mount` refines the best of the 24 square mounts by turns of these sizes (deg) about each axis
MOUNT_STEPS_DEG = (20.0, 10.0, 5.0, 2.5)
#: the nominal mount is kept unless another reads the recordings better by this much (mean log probability
#: of their labels, nats). On one recording each of SOHELP by 30 simulated users of the nominal glove, the
#: best turn gained 0-0.16 (one 0.47); of 30 boards at random orientations, those that read worse than 0.93
#: as they were gained 0.57-4.2, the others at most 0.11 (they read as well unturned).
MOUNT_KEEP_NATS = 0.25


def fit_mount(model: GestureModel, recs) -> tuple[GestureModel, dict]:
    """A copy of `model` for a glove whose board sits otherwise on the hand (turned, upside down, on its
    side), and what was found, from the user's labelled recordings `recs` (one of each of a few symbols
    is enough).

    The mount is the rotation of the sensor frame under which the model's network gives the recorded
    labels the highest mean log probability: the best of the 24 ways a board can sit square to the hand,
    then refined by ever smaller turns about each axis (`MOUNT_STEPS_DEG`), unless the board as it is reads
    them nearly as well (`MOUNT_KEEP_NATS`). The strong network sees gravity's direction only through its
    input's gravity frame, so turns that leave the gesture's plane where it was read alike: the rotation
    found is one of those that read best, not necessarily the board's own. The user's recordings are
    not taken in as exemplars: a model already holding exemplars keeps them. The shipped model, trained on
    the paper's glove, reads 0.35 of simulated users' symbols from a board turned 180 deg about its z axis."""
    from scipy.spatial.transform import Rotation

    recs = [r for r in recs if r.label is not None]
    if not recs:
        raise InputError("no labelled recordings to fit the glove's mount to")
    unknown = sorted({r.label for r in recs} - set(model.symbols))
    if unknown:
        raise InputError(f"the model does not know {unknown}; it knows {''.join(model.symbols)}")
    if len({r.label for r in recs}) < 2:  # many turns read one symbol well: they would not tell the mount
        raise InputError("fitting a glove's mount needs recordings of at least two different symbols")
    col = np.array([model.classes.index(r.label) for r in recs])

    def score(rot: Rotation) -> float:
        p = model._network_proba([r.rotated(rot.as_matrix()) for r in recs])
        return float(np.mean(np.log(np.maximum(p[np.arange(len(recs)), col], 1e-9))))

    square = Rotation.create_group("O")
    scores = [score(square[i]) for i in range(len(square))]
    best, best_score = square[int(np.argmax(scores))], max(scores)
    for step in MOUNT_STEPS_DEG:
        improved = True
        while improved:
            improved = False
            for axis in np.vstack([np.eye(3), -np.eye(3)]):
                cand = Rotation.from_rotvec(np.radians(step) * axis) * best
                sc = score(cand)
                if sc > best_score + 1e-6:
                    best, best_score, improved = cand, sc, True
    as_it_is = score(Rotation.identity())
    if as_it_is >= best_score - MOUNT_KEEP_NATS:  # the glove sits as the model's did
        best, best_score = Rotation.identity(), as_it_is
    card = {k: v for k, v in model.card.items() if k not in ("glove_mount", "glove_mount_fit")}
    card["glove_mount"] = np.round(best.as_matrix(), 6).tolist()
    card["glove_mount_fit"] = {"recordings": len(recs), "symbols": sorted({r.label for r in recs}),
                               "mean_log_p": round(best_score, 4), "mean_log_p_as_it_is": round(as_it_is, 4)}
    fitted = GestureModel(model.estimator, model.classes, model.threshold, card, model.kind)
    fitted.exemplars = model.exemplars
    return fitted, {"glove_mount": card["glove_mount"], "angle_deg": round(float(np.degrees(best.magnitude())), 1),
                    "rotvec_deg": np.round(np.degrees(best.as_rotvec()), 1).tolist(), "n": len(recs),
                    "accuracy_before": evaluate(model, recs)["accuracy"],
                    "accuracy_after": evaluate(fitted, recs)["accuracy"]}


def default_model() -> GestureModel:
    """The shipped model (`models/gesture.safetensors`, or the older `models/gesture.skops`)."""
    return GestureModel.load(DEFAULT_MODEL if DEFAULT_MODEL.exists() else _LEGACY_MODEL)
