"""Train the reader CNN on the fast trail renderer; write safetensors weights and a JSON card."""
from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .cnn import CLASSES, Reader, ReaderNet
from . import trainset as TS


def _augment(xb: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """Per-sample small affine jitter (scale, rotation, shift) and exposure gamma: cheap extra variety."""
    b = xb.shape[0]
    scale = 1 + (torch.rand(b, generator=g) - 0.5) * 0.2
    rot = (torch.rand(b, generator=g) - 0.5) * np.radians(10)
    shift = (torch.rand(b, 2, generator=g) - 0.5) * 0.15
    cos, sin = torch.cos(rot) / scale, torch.sin(rot) / scale
    theta = torch.stack([torch.stack([cos, -sin, shift[:, 0]], 1), torch.stack([sin, cos, shift[:, 1]], 1)], 1)
    grid = F.affine_grid(theta, list(xb.shape), align_corners=False)
    out = F.grid_sample(xb, grid, align_corners=False, padding_mode="zeros")
    gamma = torch.exp((torch.rand(b, 1, 1, 1, generator=g) - 0.5) * 0.8)
    return out.clamp(0, 1) ** gamma


def accuracy(reader: Reader, X: np.ndarray, y: np.ndarray) -> float:
    """Fraction of crops read as their label."""
    return float((reader.classify(X).argmax(1) == y).mean())


def train_reader(out, samples_per_class: int = 1000, epochs: int = 10, seed: int = 0, progress: bool = True,
                 command: str = "", threads: int = 2) -> dict:
    """Render a training and a validation set, train `ReaderNet`, save it to `out`; return the card."""
    from tqdm import tqdm

    t_start = time.time()
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    X, y = TS.make_dataset(samples_per_class, seed=seed, progress=progress)
    n_val = max(10, samples_per_class // 25)
    Xv, yv = TS.make_dataset(n_val, seed=seed + 10_000, progress=progress)
    Xh, yh = TS.make_dataset(n_val, seed=seed + 20_000, progress=progress, cond=TS.HELD_OUT)
    t_data = time.time() - t_start
    net = ReaderNet(len(CLASSES))
    batch = 128
    steps = epochs * int(np.ceil(len(X) / batch))
    opt = torch.optim.AdamW(net.parameters(), lr=4e-3, weight_decay=2e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=4e-3, total_steps=steps, pct_start=0.2)
    loss_fn = nn.CrossEntropyLoss(label_smoothing=0.05)
    Xt, yt = torch.from_numpy(X).unsqueeze(1), torch.from_numpy(y)
    g = torch.Generator().manual_seed(seed)
    bar = tqdm(total=steps, desc="train reader", disable=not progress, mininterval=1)
    for _ in range(epochs):
        net.train()
        perm = torch.randperm(len(Xt), generator=g)
        for i in range(0, len(perm), batch):
            idx = perm[i:i + batch]
            loss = loss_fn(net(_augment(Xt[idx], g)), yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            bar.update(1)
    bar.close()
    reader = Reader(net, CLASSES)
    card = {
        "model": "ReaderNet", "input": "64x64 crop from reader.locate.crop", "classes": list(CLASSES),
        "data": {"generator": "reader.trainset.make_dataset (fast trail renderer: random camera yaw, pitch, "
                              "distance, field of view and lens distortion; Hershey fonts; hand-drawn slant, "
                              "aspect, wobble; tracking wobble; missing pieces and dashes; glow, haze noise, "
                              "blur; stars, hot pixels, beacon dashes, headlight streaks, street lights)",
                 "samples_per_class": samples_per_class, "train_conditions": _jsonable(TS.TRAIN),
                 "held_out_conditions": _jsonable(TS.HELD_OUT), "seed": seed,
                 "validation_seed": seed + 10_000, "held_out_seed": seed + 20_000,
                 "augmentation": "per-sample affine jitter (scale 0.9-1.1, rotation 5 deg, shift), gamma"},
        "seed": seed, "epochs": epochs, "command": command,
        "scores": {"synthetic_val_accuracy": round(accuracy(reader, Xv, yv), 4), "n_val": int(len(yv)),
                   "held_out_conditions_accuracy": round(accuracy(reader, Xh, yh), 4), "n_held_out": int(len(yh))},
        "data_seconds": round(t_data, 1), "train_seconds": round(time.time() - t_start, 1),
    }
    reader.save(out, card)
    return card


def _jsonable(cond: dict) -> dict:
    return {k: list(v) for k, v in cond.items()}
