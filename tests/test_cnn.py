"""The reader CNN: size, safetensors round trip, the shipped model on unseen render conditions, `read --json`."""
from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from painter.errors import InputError
from reader import trainset as TS
from reader.cnn import CLASSES, NONE, Reader, ReaderNet, default_reader


@pytest.fixture(scope="module")
def reader():
    return default_reader()


def test_network_is_small_and_covers_the_glyph_library():
    from painter.glyphs import SYMBOLS

    assert sum(p.numel() for p in ReaderNet().parameters()) <= 300_000
    assert set(CLASSES) == set(SYMBOLS) | {NONE}


def test_classify_gives_the_network_s_probabilities_with_the_none_prior(reader):
    """`classify` runs a channels-last inference copy; it must give the trained network's own probabilities
    (what `save` writes), with the `none` class weighed by `NONE_PRIOR`."""
    X, _ = TS.make_dataset(1, seed=4, classes=("K", "8", NONE))
    with torch.no_grad():
        p = torch.softmax(reader.net(torch.from_numpy(X).unsqueeze(1)), dim=1).numpy()
    p[:, CLASSES.index(NONE)] *= Reader.NONE_PRIOR
    p /= p.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(reader.classify(X), p, atol=1e-5)
    assert not reader.net.training  # a loaded reader never updates its batch norms


def test_safetensors_round_trip_keeps_the_predictions(tmp_path, reader):
    X, _ = TS.make_dataset(1, seed=3, classes=("S", "O", NONE))
    path = reader.save(tmp_path / "r.safetensors", {"note": "copy"})
    again = Reader.load(path)
    assert np.allclose(reader.classify(X), again.classify(X), atol=1e-6)
    assert json.loads(path.with_suffix(".json").read_text())["note"] == "copy"
    assert again.aspect_gamma == reader.aspect_gamma  # the crop normalisation travels with the weights
    other = Reader(again.net, again.classes, aspect_gamma=0.5 if reader.aspect_gamma == 0 else 0.0)
    Reader.load(other.save(tmp_path / "g.safetensors"))
    assert Reader.load(tmp_path / "g.safetensors").aspect_gamma == other.aspect_gamma != reader.aspect_gamma


def test_a_pickled_model_is_refused(tmp_path):
    p = tmp_path / "evil.safetensors"
    torch.save(ReaderNet().state_dict(), p)
    with pytest.raises(InputError, match="evil.safetensors"):
        Reader.load(p)


def test_shipped_model_reads_trails_it_never_saw(reader):
    # fresh random cameras, fonts, wobble and clutter (seeds never used in training)
    X, y = TS.make_dataset(2, seed=4242, aspect_gamma=reader.aspect_gamma)
    pred = reader.classify(X).argmax(1)
    assert (pred == y).mean() >= 0.85


def _bold_photo(name, height, width_frac, W, H, rng):
    """`name` in the glyph library's font, painted as a bold trail (`width_frac` of its height) into a W x H
    night photo with a sky glow towards the horizon: drawn here, not by the training renderer."""
    from painter import glyphs as G

    strokes = G.glyph(name).strokes
    pts = np.vstack(strokes)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    s = height / (hi[1] - lo[1])
    x0, y0 = rng.uniform(0.1, 0.5) * W, rng.uniform(height + 10, H - 10)
    trail = np.zeros((H, W), np.uint8)
    for st in strokes:
        q = np.column_stack([x0 + (st[:, 0] - lo[0]) * s, y0 - (st[:, 1] - lo[1]) * s])
        cv2.polylines(trail, [np.round(q * 4).astype(np.int32).reshape(-1, 1, 2)], False, 255,
                      int(width_frac * height), cv2.LINE_AA, shift=2)
    img = np.linspace(10, 40, H, dtype=np.float32)[:, None, None] + cv2.GaussianBlur(
        trail.astype(np.float32), (0, 0), 1.0)[..., None] + rng.normal(0, 3, (H, W, 3))
    return np.clip(img, 0, 255).astype(np.uint8)


def test_a_bold_trail_in_a_large_photo_is_read_as_the_letter_not_its_outline(reader):
    """A near camera, a large LED or a phone's full-resolution photo gives trails 6-14 % of the letter's height
    wide. Read through a background that took them in, the reader saw outlines: 0.32 of 1080p letters 420 px
    tall with 6 % strokes, 0.66 of 160 px letters with 14 % strokes (docs/notes/reader.md, "Bold trails")."""
    rng = np.random.default_rng(5)
    for W, H, height, frac in ((1920, 1080, 420, 0.06), (960, 540, 160, 0.14)):
        names = "ABEHKNSTVWXY0347"
        read = [reader.read(_bold_photo(n, height, frac, W, H, rng)).symbol for n in names]
        assert np.mean([r == n for r, n in zip(read, names)]) >= 0.9, (W, frac, read)


def test_a_car_s_two_lamps_are_not_a_letter(reader):
    """A car's lamps seen head-on or barely moving are two blobs side by side, each smeared a little as it
    drives. Readers before 2026-12-24 read such a pair as M or N (an ICAO sign) at 0.5 or more, and the station,
    which had taken a pair for the painting, raised an N alarm in an extreme-conditions round trip."""
    rng = np.random.default_rng(3)
    sure = 0
    for _ in range(150):
        img = np.abs(rng.normal(0, 1, (180, 240))).astype(np.float32) * rng.uniform(0.01, 0.05)
        r = rng.uniform(2, 7)
        gap, tilt = rng.uniform(2.5, 6) * r, rng.normal(0, 0.15)
        c = np.array([120, 90]) + rng.uniform(-30, 30, 2)
        smear = rng.normal(0, 1, 2) * rng.uniform(0, 4) * r  # a slow car: each lamp a short smear
        v = rng.uniform(0.4, 1.0)
        for side in (-0.5, 0.5):
            p = c + side * gap * np.array([np.cos(tilt), np.sin(tilt)])
            cv2.line(img, tuple(int(x) for x in p), tuple(int(x) for x in p + smear), v, int(max(1, 2 * r)),
                     cv2.LINE_AA)
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.6, 2.0)) * rng.uniform(1, 2)
        got = reader.read((np.clip(img, 0, 1) * 255).astype(np.uint8))
        sure += got.symbol != NONE and got.confidence >= 0.5
    assert sure <= 3


def test_blank_sky_reads_none(reader):
    r = reader.read(np.full((360, 640, 3), 15, np.uint8))
    assert r.symbol == NONE and r.bbox is None


def test_read_cli_lists_one_object_per_image(tmp_path):
    rng = np.random.default_rng(11)
    paths = []
    for name in ("X", None):
        img = TS.render_composite(name, rng)
        big = np.zeros((360, 640), np.uint8)
        h, w = img.shape
        big[40:40 + h, 100:100 + w] = (img * 255).astype(np.uint8)
        p = tmp_path / f"{name}.png"
        cv2.imwrite(str(p), cv2.cvtColor(big, cv2.COLOR_GRAY2BGR))
        paths.append(str(p))
    out = subprocess.run([sys.executable, "-m", "reader.cli", "read", *paths, "--json"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert isinstance(res, list) and len(res) == 2
    for r in res:
        assert {"symbol", "confidence", "topk", "bbox"} <= set(r)
        assert 0 <= r["confidence"] <= 1 and len(r["topk"]) >= 1
    assert res[0]["symbol"] == "X" and len(res[0]["bbox"]) == 4
    bad = subprocess.run([sys.executable, "-m", "reader.cli", "read", str(tmp_path / "missing.png")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "missing.png" in bad.stderr


def test_a_crop_must_look_ten_times_more_like_a_symbol_than_like_clutter():
    """`Reader.classify` weighs `none` by NONE_PRIOR before the decision: a symbol at 0.6 against clutter at 0.1
    is clutter, a symbol at 0.95 against 0.05 stays a symbol; the probabilities still sum to 1."""
    class Fixed(torch.nn.Module):
        def __init__(self, rows):
            super().__init__()
            self.logits = torch.log(torch.tensor(rows, dtype=torch.float32))

        def forward(self, x):
            return self.logits[: x.shape[0]]

    i, n = CLASSES.index("I"), CLASSES.index(NONE)
    rows = np.full((2, len(CLASSES)), 1e-6)
    rows[0, i], rows[0, n] = 0.6, 0.1
    rows[1, i], rows[1, n] = 0.95, 0.05
    rows /= rows.sum(axis=1, keepdims=True)
    p = Reader(Fixed(rows)).classify(np.zeros((2, 64, 64), np.float32))
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-5)
    assert p[0].argmax() == n and p[1].argmax() == i
    assert Reader.NONE_PRIOR == 10.0
