"""The reader's training recipe does what it says: squash narrows one axis, keystone widens one side, no
jitter leaves the crop as it was; training cameras meet at the edges of the ranges; training steps reuse
their memory."""
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from reader import train as T

STILL = {"scale": 0.0, "rot_deg": 0.0, "shift": 0.0, "squash": (1.0, 1.0), "shear": 0.0, "keystone": 0.0,
         "gamma": 0.0}


def _square():
    x = torch.zeros(8, 1, 64, 64)
    x[:, :, 16:48, 16:48] = 1.0
    return x


def _width(img, rows=slice(None)):
    cols = np.nonzero(img[rows].max(axis=0) > 0.5)[0]
    return cols[-1] - cols[0] + 1


def test_no_jitter_leaves_the_crop_as_it_was():
    x = _square()
    out = T._augment(x, torch.Generator().manual_seed(0), STILL)
    assert torch.allclose(out, x, atol=1e-4)


def test_squash_narrows_one_axis_by_its_factor():
    out = T._augment(_square(), torch.Generator().manual_seed(1), dict(STILL, squash=(0.5, 0.5)))[:, 0].numpy()
    for img in out:
        w, h = _width(img), _width(img.T)
        assert sorted((w, h)) == [16, 32] or abs(min(w, h) - 16) <= 1 and abs(max(w, h) - 32) <= 1


def test_keystone_draws_one_side_larger():
    out = T._augment(_square(), torch.Generator().manual_seed(2), dict(STILL, keystone=0.3))[:, 0].numpy()
    changed = 0
    for img in out:
        top, bottom = _width(img, slice(17, 20)), _width(img, slice(44, 47))
        left, right = _width(img.T, slice(17, 20)), _width(img.T, slice(44, 47))
        changed += abs(top - bottom) >= 2 or abs(left - right) >= 2
    assert changed >= 6  # a random tilt each; nearly all visibly so


def test_warp_bends_a_straight_stroke_and_is_off_by_default():
    x = torch.zeros(8, 1, 64, 64)
    x[:, :, 8:56, 31:33] = 1.0  # a vertical bar
    still = T._augment(x, torch.Generator().manual_seed(3), STILL)[:, 0].numpy()
    bent = T._augment(x, torch.Generator().manual_seed(3), dict(STILL, warp=0.1))[:, 0].numpy()

    def centre_spread(img):  # how far the bar's centre wanders from row to row, in pixels
        rows = [r for r in img[12:52] if r.max() > 0.5]
        centres = [np.average(np.arange(64), weights=r) for r in rows]
        return max(centres) - min(centres)

    assert max(centre_spread(img) for img in still) < 0.5
    assert sum(centre_spread(img) > 1.5 for img in bent) >= 6  # a random bend each; nearly all visibly so


def test_training_cameras_meet_at_the_edges_of_the_ranges_and_validation_stays_uniform():
    from reader import trainset as TS

    def fovs(cond, seed):
        rng = np.random.default_rng(seed)
        return np.array([TS.random_camera(rng, cond)[0].hfov_deg for _ in range(400)])

    lo, hi = TS.TRAIN["hfov_deg"]

    def outer(f, frac=0.2):  # in the outer `frac` of the range, at either end
        return (f <= lo + frac * (hi - lo)) | (f >= hi - frac * (hi - lo))

    edge = fovs(dict(TS.TRAIN, edge=(1.0, 0.2)), 0)
    assert outer(edge).all() and 0.3 < np.mean(edge < (lo + hi) / 2) < 0.7  # both ends
    uniform = fovs(TS.TRAIN, 0)
    assert 0.3 < np.mean(~outer(uniform)) < 0.9
    shipped = fovs(dict(TS.TRAIN, edge=TS.EDGE), 1)  # the training draw: the edges far more often than uniform
    assert np.mean(outer(shipped)) > 0.6 > np.mean(outer(uniform))
    # and from the outermost tenth (since 2026-12-21: held-out 0.851 -> 0.863); the outer fifth gave ~0.38 here
    assert np.mean(outer(shipped, 0.1)) > 0.55


def test_an_edge_camera_looks_from_far_to_one_side_never_from_the_front():
    """yaw's range is symmetric: its extremes are large angles to the left and the right, not 0."""
    from reader import trainset as TS

    rng = np.random.default_rng(3)
    cams = [TS.random_camera(rng, dict(TS.TRAIN, edge=(1.0, 0.2)))[0] for _ in range(300)]
    yaw = np.degrees([np.arctan2(c.position[0], -c.position[1]) for c in cams])
    y_max = max(abs(v) for v in TS.TRAIN["yaw_deg"])
    assert (np.abs(yaw) >= 0.8 * y_max - 1e-6).all() and (np.abs(yaw) <= y_max + 1e-6).all()
    assert 0.3 < np.mean(yaw > 0) < 0.7  # both sides
    uniform = np.degrees([np.arctan2(c.position[0], -c.position[1])
                          for c in (TS.random_camera(rng, TS.TRAIN)[0] for _ in range(300))])
    assert np.mean(np.abs(uniform) < 0.5 * y_max) > 0.3  # the uniform draw still looks from the front often


_STEP_FAULTS = r"""
import resource, sys, numpy as np, torch
from torch import nn
from reader import train as T
from reader.cnn import ReaderNet, CLASSES
torch.set_num_threads(1)
if sys.argv[1] == "fit":  # fit() on a few crops first, as train-reader does
    rng = np.random.default_rng(0)
    part = {"X": rng.random((64, 64, 64), dtype=np.float32), "y": np.arange(64) % len(CLASSES)}
    T.fit([part], 64, 1, progress=False, batch=32)
net = ReaderNet(len(CLASSES)).to(memory_format=torch.channels_last)
opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0)
g = torch.Generator().manual_seed(0)
xb, yb = torch.rand(128, 1, 64, 64), torch.randint(0, len(CLASSES), (128,))
for _ in range(8):  # the heap settles
    T._step(net, opt, sched, nn.CrossEntropyLoss(), xb, yb, g)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(8):
    T._step(net, opt, sched, nn.CrossEntropyLoss(), xb, yb, g)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 8)
"""


def test_training_keeps_its_freed_memory_instead_of_faulting_it_in_every_step():
    if platform.libc_ver()[0] != "glibc":
        pytest.skip("malloc's tuning is glibc's")
    root = Path(__file__).resolve().parent.parent

    def faults(mode):
        out = subprocess.run([sys.executable, "-c", _STEP_FAULTS, mode], cwd=root, capture_output=True,
                             text=True, timeout=120, check=True)
        return float(out.stdout.split()[-1])

    # a step of 128 crops maps and faults in its largest buffers afresh (4,800-21,000 pages a step measured)
    # unless malloc keeps them (0 measured, now and then one 16 MB block: 4,096 pages over the 8 steps).
    # Untuned glibc moves its own mmap threshold as blocks are freed, so the plain run is not always that
    # bad (2,164 once, and 444 in a CI run beside a training job): the tuned run is judged on its own
    plain, kept = faults("plain"), faults("fit")
    assert kept < 1500, (plain, kept)
    if plain > 1500:  # where the plain run faults, the tuned one does so far less
        assert kept < plain / 3, (plain, kept)


def test_half_a_letter_is_none_only_where_it_is_no_whole_symbol():
    """The first strokes a drone paints of a letter (single-stroke fonts) are `none` training samples, unless
    they already are a symbol or are one straight line: K's upper arm and stem are half a letter; R's first
    stroke (stem and bowl: a P), Q's loop (an O) and a slashed zero less its slash (an O) are whole symbols
    and never drawn as `none`."""
    from painter import glyphs as G
    from reader import trainset as TS

    parts = TS.partial_symbols(tuple(TS.TRAIN["fonts"]))
    assert ("K", "futural", 2) in parts and ("K", "rowmans", 2) in parts
    assert {f for _, f, _ in parts} == set(TS.PARTIAL_FONTS)  # serif and double-line fonts give none
    # one straight line (X's first diagonal, T's bar) is an I or a 1 as the crop augmentation turns them
    assert ("X", "futural", 1) not in parts and ("T", "futural", 1) not in parts
    for sym, font, k in (("R", "futural", 1), ("Q", "futural", 1), ("0", "futural", 1)):
        assert k < len(G.glyph(sym, font).strokes) and (sym, font, k) not in parts
    assert all(k < len(G.glyph(s, f).strokes) for s, f, k in parts)  # never the whole symbol


def test_a_partial_symbol_paints_only_its_first_strokes():
    """K's first stroke in futural (its upper arm) is one straight line of light; the whole K is not."""
    from reader import trainset as TS

    cond = dict(TS.TRAIN, fonts=("futural",))

    def flatness(img, box):  # the lesser spread of the light in the box (above its haze) over the greater one
        x, y, w, h = box
        sub = img[y:y + h, x:x + w]
        ys, xs = np.mgrid[:h, :w]
        wt = (np.clip(sub - np.median(sub), 0, None) ** 2).ravel()
        ev = np.linalg.eigvalsh(np.cov(np.vstack([xs.ravel(), ys.ravel()]).astype(float), aweights=wt))
        return ev[0] / ev[1]

    for i in range(8):
        first = TS.render_composite("K", np.random.default_rng(i), cond, with_box=True, first=1, font="futural")
        whole = TS.render_composite("K", np.random.default_rng(i), cond, with_box=True)
        assert first[1] is not None and flatness(*first) < 0.1 < 0.2 < flatness(*whole)


def test_a_render_without_distractors_holds_no_lights_but_the_symbol():
    """`"distractors": False` in the conditions leaves out the beacons, headlights and street lights (stars and
    noise stay): what the station's composite of one character holds, for `tools/bench_reader.py`'s pen-up
    peeks. Clutter-only composites of the same seeds: `locate` finds light in far fewer of them."""
    from reader import locate as L
    from reader import trainset as TS

    def found(distractors):
        rng = np.random.default_rng(0)
        return sum(L.locate((TS.render_composite(None, rng, dict(TS.TRAIN, distractors=distractors)) * 255)
                            .astype(np.uint8)) is not None for _ in range(100))

    with_lights, without = found(True), found(False)
    assert with_lights >= 15 and without <= 5


def test_train_reader_with_no_options_is_the_shipped_recipe():
    """`dronelight train-reader --out PATH` trains as the shipped model's card says it was trained."""
    import json
    import shlex

    from reader.cli import build_parser

    card = json.loads((Path(__file__).resolve().parent.parent / "models" / "reader.json").read_text())
    shipped = build_parser().parse_args(shlex.split(card["command"])[1:])
    bare = build_parser().parse_args(["train-reader", "--out", str(shipped.out)])
    keys = ("samples", "epochs", "seed", "threads")
    assert {k: getattr(bare, k) for k in keys} == {k: getattr(shipped, k) for k in keys}
    assert card["data"]["samples_per_class"] == bare.samples and card["epochs"] == bare.epochs
