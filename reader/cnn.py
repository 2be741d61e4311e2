"""A small CNN that reads one painted symbol from a normalised 64x64 crop of a long exposure.

Classes: every symbol of the glyph library (A-Z, 0-9, heart, arrow) plus `none` (nothing painted, or
clutter only). Weights are a safetensors file beside a JSON card; loading never unpickles anything.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from painter.errors import InputError
from painter.fileio import atomic_write_text, read_json
from painter.glyphs import SYMBOLS

from . import locate as L

NONE = "none"
CLASSES = tuple(SYMBOLS) + (NONE,)


class ReaderNet(nn.Module):
    """The 64x64 crop averaged down to 32x32, four conv stages (16-32-64-96 channels, the last three with a
    second 3x3 convolution after their pool) and a small head: about 229k parameters.

    Each stage pools before its batch norm and ReLU, so both run on a quarter of the pixels (2026-12-19). Half
    the resolution makes a training step about 2.3 times as fast as the same stages on the full 64x64 crop,
    and the extra convolutions buy back depth with it: at the same minutes of CPU (short runs, 400
    composites a class; docs/notes/reader.md, "Half the pixels, twice the depth") held-out 0.834 / 0.845
    and 0.830 / 0.841 for the single-convolution stages on 64x64 (10 epochs, seeds 0 / 1) against 0.853 /
    0.869 and 0.859 / 0.859 for this network (24 epochs)."""

    def __init__(self, n_classes: int = len(CLASSES)):
        super().__init__()

        def stage(cin, cout, second: bool):
            layers = [nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.MaxPool2d(2), nn.BatchNorm2d(cout),
                      nn.ReLU(inplace=True)]
            if second:
                layers += [nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)]
            return nn.Sequential(*layers)

        self.features = nn.Sequential(nn.AvgPool2d(2), stage(1, 16, False), stage(16, 32, True), stage(32, 64, True),
                                      stage(64, 96, True))
        self.head = nn.Sequential(nn.Flatten(), nn.Dropout(0.2), nn.Linear(96 * 2 * 2, 48), nn.ReLU(inplace=True),
                                  nn.Linear(48, n_classes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))

    def for_inference(self) -> "ReaderNet":
        """A copy for reading only, in evaluation mode, weights in channels-last order (what the CPU
        convolutions run fastest)."""
        import copy

        return copy.deepcopy(self).eval().to(memory_format=torch.channels_last)


@dataclass(frozen=True)
class Reading:
    """What the reader saw in one composite."""

    symbol: str
    confidence: float
    topk: tuple  # ((symbol, probability), ...)
    bbox: tuple | None  # (x, y, w, h) in the composite

    def to_json(self) -> dict:
        return {"symbol": self.symbol, "confidence": round(self.confidence, 4),
                "topk": [[s, round(p, 4)] for s, p in self.topk],
                "bbox": list(self.bbox) if self.bbox is not None else None}

    @classmethod
    def from_json(cls, d: dict) -> "Reading":
        return cls(d["symbol"], float(d["confidence"]), tuple((s, float(p)) for s, p in d["topk"]),
                   tuple(d["bbox"]) if d.get("bbox") is not None else None)


class Reader:
    """A loaded CNN and the classes it outputs; `read` takes a composite image, `classify` crops. (It reads
    with an inference copy of `net` made on first use: train the network before wrapping it.)"""

    def __init__(self, net: ReaderNet, classes=CLASSES, card: dict | None = None, aspect_gamma: float = 0.0):
        self.net = net.eval()
        self._fast = None  # what `classify` runs: `ReaderNet.for_inference` of `net`, made on first use
        self.classes = tuple(classes)
        self.card = card or {}
        self.aspect_gamma = float(aspect_gamma)  # the crop normalisation it was trained with (locate.crop)

    #: the `none` class's probability is weighed this much more before the decision (then renormalised): a
    #: crop must look ten times more like a symbol than like clutter to be read as one. A lone straight
    #: headlight streak is otherwise read as I now and then. Swept for every shipped model on the bench's
    #: clutter-only composites and held-out symbols (README, "The `none` prior"). The shipped model (half the
    #: pixels, twice the depth, half letters as `none`, 2026-12-21; 9000 clutter composites of seeds 778, 5
    #: and 6; held-out draws 777 and 9191, 1520 each): 10 reads 1.24 % of the clutter as a symbol and 0.853 /
    #: 0.886 of the held-out symbols; 15: 1.09 % and 0.851 / 0.884; 20: 0.88 % and 0.848 / 0.882. The model
    #: before it: 10: 1.09 % and 0.862 / 0.866; 15: 0.91 % and 0.861 / 0.864; 20: 0.78 % and 0.856 / 0.861. The
    #: model of 2026-12-24 (bold trails, a car's two lamps; 9000 composites with lamp pairs among the clutter,
    #: held-out 777): 10: 1.19 % and 0.849; 20: 0.97 % and 0.838; 30: 0.88 % and 0.835. The model of 2026-12-25
    #: (2000 composites a class; 3000 clutter composites of seed 778, held-out 777, cached crops): 10: 0.87 % and
    #: 0.863; 20: 0.70 % and 0.861; 30: 0.53 % and 0.857.
    NONE_PRIOR = 10.0

    @torch.inference_mode()
    def classify(self, crops: np.ndarray) -> np.ndarray:
        """Class probabilities (B, C) for crops (B, 64, 64) in 0..1, with the `none` prior (`NONE_PRIOR`)."""
        if self._fast is None:
            self._fast = self.net.for_inference() if isinstance(self.net, ReaderNet) else self.net
        x = torch.from_numpy(np.ascontiguousarray(crops, dtype=np.float32)).unsqueeze(1)
        p = torch.softmax(self._fast(x.contiguous(memory_format=torch.channels_last)), dim=1).numpy()
        if NONE in self.classes:
            p[:, self.classes.index(NONE)] *= self.NONE_PRIOR
            p /= p.sum(axis=1, keepdims=True)
        return p

    def read(self, img: np.ndarray, k: int = 3) -> Reading:
        """Locate the trail in a composite and read it; `none` (bbox None) when nothing is painted."""
        fg = L.foreground(img)
        bbox = L.locate(img, fg=fg)
        if bbox is None:
            return Reading(NONE, 1.0, ((NONE, 1.0),), None)
        p = self.classify(L.crop(img, bbox, fg=fg, aspect_gamma=self.aspect_gamma)[None])[0]
        order = np.argsort(p)[::-1][:k]
        top = tuple((self.classes[i], float(p[i])) for i in order)
        return Reading(top[0][0], top[0][1], top, tuple(int(v) for v in bbox))

    def save(self, path, card: dict | None = None) -> Path:
        from safetensors.torch import save_file

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        save_file({k: v.contiguous() for k, v in self.net.state_dict().items()}, str(tmp),
                  metadata={"classes": json.dumps(list(self.classes)), "crop_aspect_gamma": str(self.aspect_gamma)})
        tmp.replace(path)
        card = dict(card or self.card, classes=list(self.classes), crop_aspect_gamma=self.aspect_gamma,
                    parameters=sum(p.numel() for p in self.net.parameters()))
        atomic_write_text(path.with_suffix(".json"), json.dumps(card, indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path) -> "Reader":
        from safetensors import SafetensorError, safe_open

        path = Path(path)
        if not path.exists():
            raise InputError(f"{path}: no such reader model")
        try:
            with safe_open(str(path), framework="pt") as f:
                meta = f.metadata() or {}
                state = {k: f.get_tensor(k) for k in f.keys()}
        except (SafetensorError, OSError, ValueError, Exception) as e:
            raise InputError(f"{path}: not a safetensors reader model ({e.__class__.__name__}); "
                             "pickle files are refused") from None
        # crops are tiny: one thread reads them fastest, and leaves the other cores to the video decoder
        torch.set_num_threads(1)
        classes = tuple(json.loads(meta.get("classes", json.dumps(list(CLASSES)))))
        net = ReaderNet(len(classes))
        try:
            net.load_state_dict(state)
        except RuntimeError as e:
            lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
            detail = lines[1] if len(lines) > 1 else lines[0] if lines else ""
            raise InputError(f"{path}: not a reader model: its weights do not fit the reader network "
                             f"({detail[:160].rstrip('.')}...)") from None
        try:
            gamma = float(meta.get("crop_aspect_gamma", 0.0))  # models from before it was recorded: square crops
        except ValueError:
            raise InputError(f"{path}: crop_aspect_gamma in its metadata is not a number") from None
        card_path = path.with_suffix(".json")
        card = read_json(card_path, "model card") if card_path.exists() else {}
        return cls(net, classes, card, gamma)


DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "models" / "reader.safetensors"


def default_reader() -> Reader:
    """The shipped reader (models/reader.safetensors)."""
    return Reader.load(DEFAULT_MODEL)
