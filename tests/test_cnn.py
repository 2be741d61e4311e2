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
