"""Train the reader CNN on the fast trail renderer; write safetensors weights and a JSON card."""
from __future__ import annotations

import ctypes
import os
import time
from collections.abc import Iterable

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .cnn import CLASSES, Reader, ReaderNet
from . import locate as L
from . import trainset as TS

POOL_BATCHES = 3  # the first epoch draws its batches from this many batches of arrived samples


# per-sample augmentation of the crops: label-preserving affine jitter (what a different camera or hand
# does to a drawn letter) and exposure gamma
AUG = {"scale": 0.15, "rot_deg": 20.0, "shift": 0.075, "squash": (0.5, 1.15), "shear": 0.35, "keystone": 0.0, "warp": 0.0, "gamma": 0.4}


def _augment(xb: torch.Tensor, g: torch.Generator, aug: dict | None = None) -> torch.Tensor:
    """Per-sample affine jitter (scale, anisotropic squash of either axis, shear, rotation, shift), optional
    keystone and smooth bend (`warp`), and exposure gamma: cheap extra variety of camera angles, lenses, hands
    and exposures."""
    a = AUG if aug is None else aug
    b = xb.shape[0]
    u = lambda *shape: torch.rand(*shape, generator=g) - 0.5  # noqa: E731
    scale = 1 + u(b) * 2 * a["scale"]
    rot = u(b) * 2 * np.radians(a["rot_deg"])
    shift = u(b, 2) * 2 * a["shift"]
    lo, hi = np.log(a["squash"][0]), np.log(a["squash"][1])
    squash = torch.exp(lo + (u(b) + 0.5) * (hi - lo))
    horizontal = torch.rand(b, generator=g) < 0.75  # oblique cameras narrow letters more often than they flatten them
    sx = torch.where(horizontal, squash, torch.ones(b)) * scale
    sy = torch.where(horizontal, torch.ones(b), squash) * scale
    shear = u(b) * 2 * a["shear"]
    cos, sin = torch.cos(rot), torch.sin(rot)
    # inverse map (output -> input) of rotate(scale(shear(x)))
    m00, m01, m10, m11 = cos * sx, -sin * sy + cos * sx * shear, sin * sx, cos * sy + sin * sx * shear
    det = m00 * m11 - m01 * m10
    theta = torch.stack([torch.stack([m11 / det, -m01 / det, shift[:, 0]], 1),
                         torch.stack([-m10 / det, m00 / det, shift[:, 1]], 1)], 1)
    grid = F.affine_grid(theta, list(xb.shape), align_corners=False)
    if a.get("keystone", 0) > 0:  # a camera above, below or beside the letter: its near side drawn larger
        k = u(b, 2) * 2 * a["keystone"]
        w = 1 + k[:, 0, None, None] * grid[..., 0] + k[:, 1, None, None] * grid[..., 1]
        grid = grid / w.unsqueeze(-1)
    if a.get("warp", 0) > 0:  # a smooth bend (lens, a wide view's perspective, a hand): 3x3 random offsets
        ctrl = u(b, 2, 3, 3) * 2 * a["warp"]
        bend = F.interpolate(ctrl, size=tuple(xb.shape[2:]), mode="bicubic", align_corners=True)
        grid = grid + bend.permute(0, 2, 3, 1)
    out = F.grid_sample(xb, grid, align_corners=False, padding_mode="zeros")
    gamma = torch.exp(u(b, 1, 1, 1) * 2 * a["gamma"])
    return out.clamp(0, 1) ** gamma


def keep_freed_memory() -> bool:
    """Have glibc's malloc keep the memory a training step frees for the next step, instead of giving it back
    to the kernel. A step's large buffers (a batch of 16 x 64 x 64 feature maps is 33 MB, over glibc's 32 MB
    mmap ceiling) are otherwise mapped afresh and faulted in page by page every step: 8,000-21,000 page faults
    a step of 128, then none. `fit` on the same data, two threads: 0.198 -> 0.168 s a step (2026-12-21, five
    pairs), the same weights bit for bit. Process-wide, for the rest of the process; returns False where the C
    library is not glibc."""
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_max = -1, -4  # malloc.h
    # large blocks from the heap, not from mmap; a freed heap top kept up to 1 GiB
    return bool(mallopt(m_mmap_max, 0)) and bool(mallopt(m_trim_threshold, 1 << 30))


def accuracy(reader: Reader, X: np.ndarray, y: np.ndarray) -> float:
    """Fraction of crops read as their label."""
    return float((reader.classify(X).argmax(1) == y).mean())


def _step(net, opt, sched, loss_fn, xb, yb, g) -> float:
    loss = loss_fn(net(_augment(xb, g).contiguous(memory_format=torch.channels_last)), yb)
    opt.zero_grad()
    loss.backward()
    opt.step()
    sched.step()
    return loss.item()


def fit(parts: Iterable[dict], total: int, epochs: int, seed: int = 0, progress: bool = True,
        batch: int = 128, threads_after: int | None = None) -> tuple[ReaderNet, list[float]]:
    """Train a `ReaderNet` on `total` samples that arrive as rendered chunks (`trainset.render_chunk`
    results, in task order, e.g. an executor's stream): the first epoch trains on each chunk as it comes,
    from a small shuffle pool, while later chunks are still being rendered; later epochs reshuffle all.

    Once every chunk has arrived, training goes on with `threads_after` torch threads (if given): the
    renderers no longer need the cores. Returns the net and the mean loss of every epoch."""
    from tqdm import tqdm

    keep_freed_memory()
    torch.manual_seed(seed)
    # channels-last: the CPU convolutions' own layout, about 30 % faster a step than NCHW (2026-12-19)
    net = ReaderNet(len(CLASSES)).to(memory_format=torch.channels_last)
    per_epoch = int(np.ceil(total / batch))
    steps = epochs * per_epoch
    opt = torch.optim.AdamW(net.parameters(), lr=4e-3, weight_decay=2e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=4e-3, total_steps=steps, pct_start=0.2)
    loss_fn = nn.CrossEntropyLoss(label_smoothing=0.05)
    Xt = torch.empty((total, 1, L.INPUT_SIZE, L.INPUT_SIZE))
    yt = torch.empty(total, dtype=torch.int64)
    g = torch.Generator().manual_seed(seed)
    bar = tqdm(total=steps, desc="train reader", disable=not progress, mininterval=1)
    losses, run = [], []
    net.train()
    pool = torch.empty(0, dtype=torch.int64)
    filled = 0
    for part in parts:  # epoch 1, while the rest is rendered
        n = len(part["y"])
        Xt[filled:filled + n, 0] = torch.from_numpy(part["X"])
        yt[filled:filled + n] = torch.from_numpy(part["y"])
        pool = torch.cat([pool, torch.arange(filled, filled + n)])
        filled += n
        while len(pool) >= POOL_BATCHES * batch or (filled == total and len(pool)):
            perm = pool[torch.randperm(len(pool), generator=g)]
            idx, pool = perm[:batch], perm[batch:]
            run.append(_step(net, opt, sched, loss_fn, Xt[idx], yt[idx], g))
            bar.update(1)
    if filled != total:
        raise RuntimeError(f"expected {total} training samples, got {filled}")
    losses.append(float(np.mean(run)))
    if threads_after:
        torch.set_num_threads(threads_after)
    for _ in range(epochs - 1):
        run = []
        perm = torch.randperm(total, generator=g)
        for i in range(0, total, batch):
            idx = perm[i:i + batch]
            run.append(_step(net, opt, sched, loss_fn, Xt[idx], yt[idx], g))
            bar.update(1)
        losses.append(float(np.mean(run)))
    bar.close()
    return net.eval(), losses


def train_reader(out, samples_per_class: int = 1000, epochs: int = 10, seed: int = 0, progress: bool = True,
                 command: str = "", threads: int = 2, executor=None) -> dict:
    """Render a training set as seeded tasks on `executor` (default: here) and train `ReaderNet` on the
    stream as it arrives; then render a validation and a held-out set, score, save to `out`; return the card."""
    from painter.executor import Executor

    t_start = time.time()
    torch.set_num_threads(threads)
    ex = executor if executor is not None else Executor("local", 1, progress=progress)
    try:
        specs = TS.chunk_specs(samples_per_class, seed=seed, cond=dict(TS.TRAIN, edge=TS.EDGE), true_box=True,
                               partial_none=TS.PARTIAL_NONE)
        total = samples_per_class * len(CLASSES)
        net, losses = fit(ex.imap(TS.render_chunk, specs, desc="render trails", failures="raise"), total, epochs,
                          seed, progress, threads_after=max(threads, os.cpu_count() or 1))
        t_train = time.time() - t_start
        n_val = max(2, samples_per_class // 25)
        Xv, yv = TS.make_dataset(n_val, seed=seed + 10_000, executor=ex)
        Xh, yh = TS.make_dataset(n_val, seed=seed + 20_000, cond=TS.HELD_OUT, executor=ex)
        workers = ex.workers
    finally:
        if executor is None:
            ex.close()
    reader = Reader(net, CLASSES, aspect_gamma=TS.CROP_ASPECT_GAMMA)
    card = {
        "model": "ReaderNet", "input": "64x64 crop from reader.locate.crop (averaged to 32x32 inside the network)",
        "classes": list(CLASSES),
        "data": {"generator": "reader.trainset.render_chunk tasks (fast trail renderer: random camera yaw, pitch, "
                              "distance, field of view and lens distortion; Hershey fonts; hand-drawn slant, "
                              "aspect, wobble; tracking wobble; missing pieces and dashes; trails 0.8-15 % of the "
                              "letter's height wide (core_frac); glow, haze noise, blur; stars, hot pixels, beacon "
                              "dashes, headlight streaks, street lights, a car's two lamps)",
                 "samples_per_class": samples_per_class, "chunk_per_class": TS.CHUNK_PER_CLASS,
                 "train_conditions": _jsonable(dict(TS.TRAIN, edge=TS.EDGE)),
                 "held_out_conditions": _jsonable(TS.HELD_OUT), "seed": seed,
                 "validation_seed": seed + 10_000, "held_out_seed": seed + 20_000,
                 "label_preserving": {"glow_sigma_max_of_letter_height": TS.GLOW_MAX_FRAC,
                                      "true_box_when_locate_misses": "a training letter that locate missed "
                                      "or mixed with clutter (box overlap < 0.5) is cropped at its true box"},
                 "partial_none": {"fraction_of_none": TS.PARTIAL_NONE, "alike_below": TS.PARTIAL_ALIKE,
                                  "what": "the first strokes of a symbol in a single-stroke font that are "
                                          "neither a whole symbol nor one straight line "
                                          "(reader.trainset.partial_symbols), labelled none"},
                 "crop_aspect_gamma": TS.CROP_ASPECT_GAMMA,
                 "augmentation": {"what": "per-sample crop jitter: scale, anisotropic squash of one axis (x 3 "
                                          "times in 4), shear, rotation, shift, keystone (perspective), warp "
                                          "(a smooth bend from 3x3 random offsets), gamma",
                                  **{k: list(v) if isinstance(v, tuple) else v for k, v in AUG.items()}}},
        "seed": seed, "epochs": epochs, "command": command,
        "executor": {"spec": ex.spec, "workers": workers},
        "epoch_loss": [round(v, 4) for v in losses],
        "scores": {"synthetic_val_accuracy": round(accuracy(reader, Xv, yv), 4), "n_val": int(len(yv)),
                   "held_out_conditions_accuracy": round(accuracy(reader, Xh, yh), 4), "n_held_out": int(len(yh))},
        "render_and_train_seconds": round(t_train, 1), "train_seconds": round(time.time() - t_start, 1),
    }
    reader.save(out, card)
    return card


def _jsonable(cond: dict) -> dict:
    return {k: list(v) for k, v in cond.items()}
