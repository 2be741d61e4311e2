"""The `strong` gesture model: a small 1-D CNN in torch over the gesture resampled to a fixed length.

Input of one gesture: the accelerometer resampled to `RAW_LEN` points over its whole duration, plus its
duration. The network sees it cropped and resampled to `SEQ_LEN` points, as 8 channels: the motion
(per-axis mean removed, divided by its rms), the mean (where gravity sits: the hand's pose), log rms and
log duration. Training augments every batch: small sensor rotations (how the glove sits), crops (clasp
timing), and amplitude changes.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

RAW_LEN = 96
SEQ_LEN = 64
CHANNELS = 8
USE_DURATION = True  # feed log duration to the network
#: dilated blocks a new network gets (`GestureNet`'s `context`); models saved without it have none
CONTEXT = 2
#: Gaussian low-pass of the input along time, sigma in SEQ_LEN points (0: none). An experiment knob for
#: `tools/bench_sim_to_real.py --set net.SMOOTH=6` (2026-12-24: sim-to-real +0.067 +- 0.020 over 20 seeds;
#: docs/notes/gesture.md), but all 38 symbols read worse (0.963 -> 0.916); saved models do not record it,
#: so it must stay 0 for the shipped model
SMOOTH = 0.0
#: training augmentation: sensor rotation (deg), per-axis gain spread, noise (g), crop of either end (fraction),
#: time warp strength (0..1), log-duration jitter
AUG = {"rot": 20.0, "axis_scale": 0.0, "noise": 0.0, "crop": 0.08, "pad": 0.0, "warp": 0.0, "dur": 0.0}
#: the augmentation of the user's own recordings (the real ones among the simulated): one recording of a symbol
#: must stand for every way its writer draws it, so it is warped in time, paced, turned and scaled more than a
#: simulated gesture, whose simulator already varies all of that. The shipped recipe at 1000 users
#: (`tools/bench_gesture.py --writer-users 1000`) read the writer's other recordings of a letter recorded once
#: (as his J is) S 0.55 -> 0.73, K 0.27 -> 0.64, O 0.91 -> 0.64, L 1.00 -> 1.00 with it, and his recordings it
#: was not trained on beside 3 of each letter 0.917 -> 1.000 (docs/notes/gesture.md, 2026-12-25, "A letter
#: recorded once")
AUG_USER = dict(AUG, rot=30.0, axis_scale=0.15, crop=0.12, pad=0.04, warp=0.6, dur=0.15)


def raw_sequences(recs) -> tuple[np.ndarray, np.ndarray]:
    """(B,3,RAW_LEN) accelerometer resampled over each gesture's duration, and (B,) durations in s."""
    out = np.empty((len(recs), 3, RAW_LEN), dtype=np.float32)
    dur = np.empty(len(recs), dtype=np.float32)
    for i, r in enumerate(recs):
        a = r.accel
        pos = np.linspace(0, len(a) - 1, RAW_LEN)  # linear interpolation, all axes at once
        lo = np.minimum(pos.astype(int), len(a) - 2) if len(a) > 1 else np.zeros(RAW_LEN, int)
        w = (pos - lo)[:, None]
        hi = np.minimum(lo + 1, len(a) - 1)
        out[i] = (a[lo] * (1 - w) + a[hi] * w).T
        dur[i] = len(a) / r.rate_hz
    return out, dur


def gravity_frame(x: torch.Tensor) -> torch.Tensor:
    """Rotate each gesture (B,3,L) by the smallest rotation that takes its mean acceleration (where gravity
    sits: the hand's pose and the glove's fit) onto +z; turning about gravity is left alone."""
    m = x.mean(dim=2)
    u = m / m.norm(dim=1, keepdim=True).clamp_min(1e-6)
    v = torch.stack([u[:, 1], -u[:, 0], torch.zeros_like(u[:, 0])], dim=1)  # u x z
    c = u[:, 2]
    k = torch.zeros(x.shape[0], 3, 3)
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    k = k - k.transpose(1, 2)
    r = torch.eye(3) + k + k @ k * (1 / (1 + c).clamp_min(1e-3)).view(-1, 1, 1)
    return r @ x


def network_input(raw: torch.Tensor, dur: torch.Tensor, start=None, end=None, warp=None,
                  canonical: bool = False) -> torch.Tensor:
    """Crop [start, end] (fractions, per gesture) of the raw sequences, resample to SEQ_LEN, make channels.
    `warp` (B,2): amplitudes of a monotonic time warp u + a1 sin(pi u)/pi + a2 sin(2 pi u)/(2 pi), |a1|+|a2| < 1
    (a person drawing one part of the letter faster than another)."""
    b = raw.shape[0]
    if start is None:
        start, end = torch.zeros(b), torch.ones(b)
    u = torch.linspace(0, 1, SEQ_LEN)[None, :]
    if warp is not None:
        u = u + warp[:, :1] * torch.sin(torch.pi * u) / torch.pi + warp[:, 1:] * torch.sin(2 * torch.pi * u) / (2 * torch.pi)
    pos = start[:, None] + (end - start)[:, None] * u
    idx = pos.clamp(0, 1) * (RAW_LEN - 1)
    lo = idx.floor().long().clamp(max=RAW_LEN - 2)
    w = (idx - lo).unsqueeze(1)
    g_lo = torch.gather(raw, 2, lo.unsqueeze(1).expand(-1, 3, -1))
    g_hi = torch.gather(raw, 2, (lo + 1).unsqueeze(1).expand(-1, 3, -1))
    x = g_lo * (1 - w) + g_hi * w
    if SMOOTH > 0:
        r = int(3 * SMOOTH)
        k = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=x.dtype) / SMOOTH) ** 2)
        k = (k / k.sum()).view(1, 1, -1).expand(3, 1, -1)
        x = torch.nn.functional.conv1d(torch.nn.functional.pad(x, (r, r), mode="replicate"), k, groups=3)
    if canonical:
        x = gravity_frame(x)
    mean = x.mean(dim=2, keepdim=True)
    motion = x - mean
    rms = motion.pow(2).mean(dim=(1, 2), keepdim=True).sqrt().clamp_min(1e-3)
    d = (dur * (end - start)).clamp_min(0.05) if USE_DURATION else torch.ones(b)
    const = torch.cat([mean, rms.log().expand(-1, 1, 1), d.log().view(b, 1, 1)], dim=1).expand(-1, -1, SEQ_LEN)
    return torch.cat([motion / rms, const], dim=1)


class GestureNet(nn.Module):
    """Conv1d blocks -> global average and max pooling -> linear head over the classes.

    `context` more blocks at the end, dilated 2, 4, ...: each widens how much of the gesture one output
    sees (the four plain blocks see 28 of the 64 points; with two more, 76: from the middle, all of it), so
    the order of a letter's strokes is learnt, not only its pieces (300 simulated users: 0.909 / 0.897 ->
    0.928 / 0.914 left-out accuracy for seeds 0 / 1, 2026-12-20)."""

    def __init__(self, n_classes: int, width: int = 64, canonical: bool = False, context: int = 0):
        super().__init__()
        self.canonical = canonical  # input turned into the gravity frame (`gravity_frame`)
        self.context = int(context)

        def block(cin, cout, k, dilation=1):
            return [nn.Conv1d(cin, cout, k, padding=dilation * (k // 2), dilation=dilation, bias=False),
                    nn.BatchNorm1d(cout), nn.ReLU()]

        layers = [*block(CHANNELS, width, 5), *block(width, width, 5), nn.MaxPool1d(2),
                  *block(width, 2 * width, 5), nn.MaxPool1d(2), *block(2 * width, 2 * width, 3)]
        for i in range(self.context):
            layers += block(2 * width, 2 * width, 3, dilation=2 ** (i + 1))
        self.features = nn.Sequential(*layers)
        self.dropout = nn.Dropout(0.2)
        self.head = nn.Linear(4 * width, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.features(x)
        return self.head(self.dropout(torch.cat([h.mean(dim=2), h.amax(dim=2)], dim=1)))


class GestureEnsemble(nn.Module):
    """GestureNets trained apart (other seeds, other simulated users), their probabilities averaged: the
    members' mistakes are partly their own. `forward` returns the log of the mean probability, so a softmax
    of it is the ensemble's probability, as for one net."""

    def __init__(self, members):
        super().__init__()
        if len({m.canonical for m in members}) != 1:
            raise ValueError("ensemble members must see the same input (canonical)")
        self.members = nn.ModuleList(members)
        self.canonical = members[0].canonical

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        p = torch.stack([torch.softmax(m(x), dim=1) for m in self.members]).mean(dim=0)
        return p.clamp_min(1e-12).log()


def _random_rotations(b: int, max_deg: float | torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    axis = torch.randn(b, 3, generator=gen)
    axis = axis / axis.norm(dim=1, keepdim=True)
    ang = torch.deg2rad(torch.rand(b, generator=gen) * max_deg)
    kx = torch.zeros(b, 3, 3)
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    kx = kx - kx.transpose(1, 2)
    s, c = ang.sin().view(b, 1, 1), ang.cos().view(b, 1, 1)
    return torch.eye(3) + s * kx + (1 - c) * kx @ kx


def augment(raw: torch.Tensor, dur: torch.Tensor, gen: torch.Generator, canonical: bool = False,
            user: torch.Tensor | None = None):
    """A randomly changed copy of a batch: rotation, amplitude of the motion, crop of either end (`AUG`); the
    gestures where the boolean `user` is set (the user's own recordings) by `AUG_USER`. The random draws do not
    depend on `user`, so a batch without the user's recordings comes out as it always did."""
    b = raw.shape[0]
    user = torch.zeros(b, dtype=torch.bool) if user is None else user
    a = {k: torch.where(user, float(AUG_USER[k]), float(v)) for k, v in AUG.items()}
    x = _random_rotations(b, a["rot"], gen) @ raw
    mean = x.mean(dim=2, keepdim=True)
    x = mean + (x - mean) * (0.8 + 0.45 * torch.rand(b, 1, 1, generator=gen))
    # axes of the motion not equally strong
    x = x * (1 + a["axis_scale"].view(b, 1, 1) * torch.randn(b, 3, 1, generator=gen))
    x = x + a["noise"].view(b, 1, 1) * torch.rand(b, 1, 1, generator=gen) * torch.randn(x.shape, generator=gen)
    # crop either end (clasp late, released early) or pad it with the hand still (clasp early, released late)
    start = torch.rand(b, generator=gen) * (a["crop"] + a["pad"]) - a["pad"]
    end = 1 - torch.rand(b, generator=gen) * (a["crop"] + a["pad"]) + a["pad"]
    warp = (torch.rand(b, 2, generator=gen) * 2 - 1) * a["warp"].view(b, 1) * 0.5
    dur = dur * torch.exp(a["dur"] * torch.randn(b, generator=gen))
    return network_input(x, dur, start, end, warp, canonical)


def _one_cycle(step: int, total: int, peak: float) -> float:
    """Learning rate: linear warm-up over the first 30 % of steps, then cosine down to 1/100 of the peak."""
    warm = max(1, int(0.3 * total))
    if step < warm:
        return peak * (0.04 + 0.96 * step / warm)
    return peak * (0.01 + 0.99 * 0.5 * (1 + np.cos(np.pi * (step - warm) / max(1, total - warm))))


class _AdamW:
    """AdamW (Loshchilov & Hutter) in a few lines: `torch.optim` pulls in torch._dynamo, which costs tens of
    seconds to import on a busy machine, longer than training a small gesture model."""

    def __init__(self, params, betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-2):
        self.params, self.betas, self.eps, self.wd, self.t = params, betas, eps, weight_decay, 0
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]

    @torch.no_grad()
    def step(self, lr: float) -> None:
        self.t += 1
        b1, b2 = self.betas
        for p, m, v in zip(self.params, self.m, self.v):
            if p.grad is None:
                continue
            p.mul_(1 - lr * self.wd)
            m.mul_(b1).add_(p.grad, alpha=1 - b1)
            v.mul_(b2).addcmul_(p.grad, p.grad, value=1 - b2)
            denom = (v / (1 - b2 ** self.t)).sqrt_().add_(self.eps)
            p.addcdiv_(m, denom, value=-lr / (1 - b1 ** self.t))


def fit(raw: np.ndarray, dur: np.ndarray, y: np.ndarray, n_classes: int, weights: np.ndarray | None = None,
        epochs: int = 20, width: int = 64, seed: int = 0, batch: int = 128, progress=None,
        canonical: bool = False, context: int | None = None, user: np.ndarray | None = None) -> GestureNet:
    """Train a GestureNet (`context` dilated blocks, default `CONTEXT`) with AdamW and a one-cycle schedule on
    augmented batches; the rows where the boolean `user` is set (the user's own recordings) by `AUG_USER`."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    net = GestureNet(n_classes, width, canonical, CONTEXT if context is None else context)
    raw_t, dur_t, y_t = torch.from_numpy(raw), torch.from_numpy(dur), torch.from_numpy(y.astype(np.int64))
    user_t = torch.zeros(len(y), dtype=torch.bool) if user is None else torch.from_numpy(np.asarray(user, bool))
    w_t = torch.ones(len(y)) if weights is None else torch.from_numpy(weights.astype(np.float32))
    steps = max(1, int(np.ceil(len(y) / batch)))
    opt = _AdamW(list(net.parameters()), weight_decay=1e-3)
    total, step = epochs * steps, 0
    lossf = nn.CrossEntropyLoss(reduction="none", label_smoothing=0.05)
    net.train()
    for ep in range(epochs):
        order = torch.multinomial(w_t, len(y), replacement=True, generator=gen)  # weighted resampling
        for k in range(steps):
            idx = order[k * batch:(k + 1) * batch]
            loss = lossf(net(augment(raw_t[idx], dur_t[idx], gen, canonical, user_t[idx])), y_t[idx]).mean()
            net.zero_grad(set_to_none=True)
            loss.backward()
            opt.step(_one_cycle(step, total, 3e-3))
            step += 1
        if progress:
            progress(ep + 1, float(loss.detach()))
    net.eval()
    return net


@torch.inference_mode()
def predict_proba(net: GestureNet, recs) -> np.ndarray:
    """Class probabilities (B, n_classes) for recordings."""
    raw, dur = raw_sequences(recs)
    logits = net(network_input(torch.from_numpy(raw), torch.from_numpy(dur), canonical=getattr(net, "canonical", False)))
    return torch.softmax(logits, dim=1).numpy()
