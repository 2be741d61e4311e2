"""Train the reader CNN on the fast trail renderer; write safetensors weights and a JSON card."""
from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

from .cnn import CLASSES, Reader, ReaderNet
from .trainset import make_dataset


def train_reader(out, samples_per_class: int = 600, epochs: int = 8, seed: int = 0, progress: bool = True,
                 command: str = "") -> dict:
    """Render a training and a validation set, train `ReaderNet`, save it to `out`; return the card."""
    from tqdm import tqdm

    t_start = time.time()
    torch.manual_seed(seed)
    X, y = make_dataset(samples_per_class, seed=seed, progress=progress)
    Xv, yv = make_dataset(max(20, samples_per_class // 10), seed=seed + 10_000, progress=progress)
    net = ReaderNet(len(CLASSES))
    opt = torch.optim.AdamW(net.parameters(), lr=3e-3, weight_decay=1e-4)
    steps = epochs * int(np.ceil(len(X) / 128))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=steps)
    loss_fn = nn.CrossEntropyLoss(label_smoothing=0.05)
    Xt, yt = torch.from_numpy(X).unsqueeze(1), torch.from_numpy(y)
    g = torch.Generator().manual_seed(seed)
    bar = tqdm(total=steps, desc="train reader", disable=not progress, mininterval=1)
    for _ in range(epochs):
        net.train()
        perm = torch.randperm(len(Xt), generator=g)
        for i in range(0, len(perm), 128):
            idx = perm[i:i + 128]
            xb = Xt[idx]
            # cheap augmentation: random shifts of a few pixels
            dx, dy = (int(v) for v in torch.randint(-3, 4, (2,), generator=g))
            xb = torch.roll(xb, shifts=(dy, dx), dims=(2, 3))
            loss = loss_fn(net(xb), yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            bar.update(1)
    bar.close()
    reader = Reader(net, CLASSES)
    pv = reader.classify(Xv)
    val_acc = float((pv.argmax(1) == yv).mean())
    card = {
        "model": "ReaderNet", "input": "64x64 crop from reader.locate.crop", "classes": list(CLASSES),
        "data": {"generator": "reader.trainset.make_dataset", "samples_per_class": samples_per_class,
                 "seed": seed, "validation_seed": seed + 10_000, "fonts": list(__import__("reader.trainset").trainset.FONTS)},
        "seed": seed, "epochs": epochs, "command": command,
        "scores": {"synthetic_val_accuracy": round(val_acc, 4), "n_val": int(len(yv))},
        "train_seconds": round(time.time() - t_start, 1),
    }
    reader.save(out, card)
    return card
