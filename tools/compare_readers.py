"""Compare reader models on the very same composites: each set is rendered once and every model reads it.

    .venv/bin/python tools/compare_readers.py MODEL.safetensors [MODEL ...] [--per-class 40] [--clutter 3000]
        [--priors 10,20,30] [--json]

The sets: the bench's two held-out draws (`trainset.HELD_OUT`, seeds 777 and 9191) and the training ranges
(seed 4040), `--per-class` composites of every symbol each, and `--clutter` clutter-only composites under the
held-out conditions (seed 778). Each symbol composite is read twice: cropped at `locate`'s box (what a user
gets; a symbol `locate` does not find is wrong) and at the true box (what is left to the network). A clutter
composite in which `locate` finds something, and which a model reads as a symbol, is a false positive. With
`--priors`, every model is also read at those `none` weights (`Reader.NONE_PRIOR`).

A retrain moves these figures by about 0.005-0.01 on one draw of 1520, so compare training seeds too
(docs/notes/reader.md, "Twice the training composites").
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from painter.glyphs import SYMBOLS  # noqa: E402
from reader import locate as L  # noqa: E402
from reader import trainset as TS  # noqa: E402
from reader.cnn import CLASSES, NONE, Reader  # noqa: E402

SETS = {"held_out_777": (TS.HELD_OUT, 777), "held_out_9191": (TS.HELD_OUT, 9191), "training_ranges": (TS.TRAIN, 4040)}
CLUTTER_SEED = 778


def render_sets(per_class: int, clutter: int, gammas) -> dict:
    """For every set and crop normalisation in `gammas`: locate's crops, true-box crops, labels, found."""
    out = {}
    for name, (cond, seed) in SETS.items():
        rng = np.random.default_rng(seed)
        crops = {g: ([], []) for g in gammas}
        y, found = [], []
        for s in SYMBOLS:
            for _ in range(per_class):
                img, box = TS.render_composite(s, rng, cond, with_box=True)
                u8 = (img * 255).astype(np.uint8)
                fg = L.foreground(u8)
                b = L.locate(u8, fg=fg)
                for g, (at_locate, at_truth) in crops.items():
                    at_locate.append(L.crop(u8, b if b is not None else box, fg=fg, aspect_gamma=g))
                    at_truth.append(L.crop(u8, box, fg=fg, aspect_gamma=g))
                y.append(CLASSES.index(s))
                found.append(b is not None)
        out[name] = {"y": np.array(y), "found": np.array(found),
                     "crops": {g: (np.array(a), np.array(t)) for g, (a, t) in crops.items()}}
    rng = np.random.default_rng(CLUTTER_SEED)
    crops = {g: [] for g in gammas}
    for _ in range(clutter):
        u8 = (TS.render_composite(None, rng, TS.HELD_OUT) * 255).astype(np.uint8)
        fg = L.foreground(u8)
        b = L.locate(u8, fg=fg)
        if b is not None:
            for g in gammas:
                crops[g].append(L.crop(u8, b, fg=fg, aspect_gamma=g))
    out["clutter"] = {"n": clutter, "crops": {g: np.array(c, np.float32).reshape(-1, L.INPUT_SIZE, L.INPUT_SIZE)
                                              for g, c in crops.items()}}
    return out


def score(reader: Reader, sets: dict, prior: float) -> dict:
    """Accuracy at locate's box and at the true box for every set, and the false-positive rate, at `prior`."""
    reader.NONE_PRIOR = prior  # on this instance only
    none = reader.classes.index(NONE)
    res = {}
    for name in SETS:
        d = sets[name]
        at_locate, at_truth = d["crops"][reader.aspect_gamma]
        pl = reader.classify(at_locate).argmax(1)
        pl[~d["found"]] = none
        truth = np.array([reader.classes.index(CLASSES[i]) for i in d["y"]])
        res[name] = round(float((pl == truth).mean()), 4)
        res[name + "_true_box"] = round(float((reader.classify(at_truth).argmax(1) == truth).mean()), 4)
    c = sets["clutter"]["crops"][reader.aspect_gamma]
    fp = int((reader.classify(c).argmax(1) != none).sum()) if len(c) else 0
    res["none_false_positive_rate"] = round(fp / max(1, sets["clutter"]["n"]), 4)
    return res


def compare(models, per_class: int = 40, clutter: int = 3000, priors=(Reader.NONE_PRIOR,)) -> list[dict]:
    readers = [(str(m), Reader.load(m)) for m in models]
    sets = render_sets(per_class, clutter, sorted({r.aspect_gamma for _, r in readers}))
    return [dict(model=name, none_prior=p, **score(r, sets, p)) for name, r in readers for p in priors]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+", type=Path)
    ap.add_argument("--per-class", type=int, default=40)
    ap.add_argument("--clutter", type=int, default=3000)
    ap.add_argument("--priors", default=str(Reader.NONE_PRIOR), help="comma-separated `none` weights")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        priors = tuple(float(p) for p in args.priors.split(","))
    except ValueError:
        ap.error(f"--priors must be numbers separated by commas, got {args.priors!r}")
    if args.per_class < 1 or args.clutter < 0 or any(p <= 0 for p in priors):
        ap.error("--per-class must be >= 1, --clutter >= 0 and every prior > 0")
    rows = compare(args.models, args.per_class, args.clutter, priors)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    n = args.per_class * len(SYMBOLS)
    print(f"n={n} a set, {args.clutter} clutter composites; accuracy at locate's box (at the true box)")
    for r in rows:
        sets = " | ".join(f"{k} {r[k]:.4f} ({r[k + '_true_box']:.4f})" for k in SETS)
        print(f"{r['model']} prior {r['none_prior']:g} | {sets} | false positives "
              f"{r['none_false_positive_rate'] * 100:.2f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
