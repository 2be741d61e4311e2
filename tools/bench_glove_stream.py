#!/usr/bin/env python3
"""Benchmark: does a glove without a flex sensor get its letters cut out of the stream, one by one?

    .venv/bin/python tools/bench_glove_stream.py [--streams 20] [--letters 5] [--noise 0.2,0.5,1,2,3]
        [--rest 1.0:2.0] [--seed 1] [--json]

Each stream is `--letters` of the paper's 49 real recordings drawn at random, with a rest of `--rest`
seconds before each one in which the hand rests where the last letter left it and moves to the next one's
start pose (a smooth step over the middle 40 % of the rest), plus the rest noise of the paper's own glove
stream (`streams/imu_data.csv`: its first second and its quiet end, 0.016-0.032 g an axis) times each
`--noise` factor. `painter.glovesource.Segmenter` cuts the stream by motion alone, as `dronelight paint`
does for a glove whose lines have no flex column, and the shipped gesture model reads the pieces.

Figures, per noise factor: `letters_read`, the fraction of letters read right in streams whose pieces
read as letters are exactly as many as the letters (a stream with one piece too many or too few counts
all its letters wrong); `in_one_piece`, the fraction of letters that lie in exactly one piece which covers
60 % of it and adds at most 0.5 s. And the paper's stream itself (38 s of tilts of the glove): its pieces,
their lengths, and what the model reads them as. No target is set by an issue; before 2026-12-24 every
figure was 0.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from painter.gesture import REJECT, default_model  # noqa: E402
from painter.glove import load_folder, load_stream  # noqa: E402
from painter.glovesource import Segmenter  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "dronelight-glove"


def rest_noise(streams: Path = DATA / "streams") -> np.ndarray:
    """The paper's glove at rest: the first second and the last 3 s of `imu_data.csv`, less their mean."""
    s = load_stream(streams / "imu_data.csv").accel
    n = np.vstack([s[:50], s[-160:]])
    return n - n.mean(axis=0)


def stream(letters, noise: np.ndarray, k: float, rest_s: tuple, rng) -> tuple[np.ndarray, list]:
    """The letters with a rest before each (the hand moving to the letter's start pose in the middle of it)
    and after the last, `k` times `noise` in the rests: the samples (g) and each letter's (start, end)."""
    rows, spans, prev = [], [], letters[0].accel[0]
    for rec in letters:
        n = int(rng.uniform(*rest_s) * 50)
        w = np.clip((np.linspace(0, 1, n)[:, None] - 0.3) / 0.4, 0, 1)
        w = w * w * (3 - 2 * w)
        rows.append(prev * (1 - w) + rec.accel[0] * w + k * noise[rng.integers(0, len(noise), n)])
        start = sum(map(len, rows))
        rows.append(rec.accel)
        spans.append((start, start + len(rec)))
        prev = rec.accel[-1]
    rows.append(prev + k * noise[rng.integers(0, len(noise), 60)])
    return np.vstack(rows), spans


def cut(samples: np.ndarray, rate: float = 50.0) -> tuple[list, list]:
    """The segmenter's pieces and where each lies in `samples` (start, end)."""
    seg, pieces, where = Segmenter(rate), [], []
    for i, a in enumerate(samples):
        got = seg.push(a, None, None)
        if got is None:
            got = seg.flush() if i == len(samples) - 1 else None
        if got is not None:
            n = len(got)
            b = [b for b in range(i - n + 2) if np.array_equal(samples[b:b + n], got.accel)][-1]
            pieces.append(got)
            where.append((b, b + n))
    return pieces, where


def piece_of(span: tuple, where: list) -> int | None:
    """The one piece the letter at `span` (start, end sample) lies in, covering 60 % of it and adding at most
    0.5 s (25 samples) to it; None when it lies in none or in several, or its piece is not that."""
    s0, s1 = span
    over = [k for k, (b, e) in enumerate(where) if min(s1, e) - max(s0, b) > 0]
    if len(over) != 1:
        return None
    b, e = where[over[0]]
    return over[0] if min(s1, e) - max(s0, b) >= 0.6 * (s1 - s0) and e - b <= s1 - s0 + 25 else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--streams", type=int, default=20)
    ap.add_argument("--letters", type=int, default=5, help="letters in a stream")
    ap.add_argument("--noise", default="0.2,0.5,1,2,3", help="rest noise, times the paper's glove's")
    ap.add_argument("--rest", default="1.0:2.0", help="seconds of rest before each letter, a range")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rest_s = tuple(float(v) for v in args.rest.split(":"))
    model, noise = default_model(), rest_noise()
    real = load_folder(DATA / "recordings")
    out = {"streams": args.streams, "letters": args.letters, "rest_s": list(rest_s), "seed": args.seed,
           "letters_read": {}, "in_one_piece": {}}
    for k in (float(v) for v in args.noise.split(",")):
        rng = np.random.default_rng(args.seed)
        right = whole = total = 0
        for _ in range(args.streams):
            letters = [real[i] for i in rng.choice(len(real), args.letters, replace=False)]
            samples, spans = stream(letters, noise, k, rest_s, rng)
            pieces, where = cut(samples)
            read = [lab for lab, _ in model.predict(pieces)] if pieces else []
            said = [lab for lab in read if lab != REJECT]
            if len(said) == len(letters):
                right += sum(p == r.label for p, r in zip(said, letters))
            whole += sum(piece_of(span, where) is not None for span in spans)
            total += len(letters)
        out["letters_read"][f"{k:g}"] = round(right / total, 3)
        out["in_one_piece"][f"{k:g}"] = round(whole / total, 3)
        if not args.json:
            print(f"rest noise x{k:g}: letters read {right / total:.2f}, in one piece {whole / total:.2f} "
                  f"({total} letters in {args.streams} streams)", flush=True)
    paper = load_stream(DATA / "streams" / "imu_data.csv")
    pieces, _ = cut(paper.accel, paper.rate_hz)
    read = model.predict(pieces) if pieces else []
    out["paper_stream"] = {"pieces": len(pieces), "seconds": [round(p.duration_s, 2) for p in pieces],
                           "read_as_letters": [lab for lab, _ in read if lab != REJECT]}
    if args.json:
        print(json.dumps(out))
    else:
        ps = out["paper_stream"]
        print(f"the paper's imu_data.csv (38 s of tilts): {ps['pieces']} pieces of "
              f"{min(ps['seconds'], default=0):g}-{max(ps['seconds'], default=0):g} s, read as letters: "
              f"{ps['read_as_letters'] or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
