"""Compare the glove simulator with the paper's real recordings, by distributions only.

    .venv/bin/python datasets/glove-sim/compare.py [--users 60] [--seed 0]

Writes `comparison.png` and `comparison.json` beside this file: gesture lengths, per-axis means and
spreads, and the mean amplitude spectrum of the motion, real (all shared recordings) against simulated users
drawing the same letters. Nothing of a real file goes into the simulator.
"""
import argparse
import io
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from painter.fileio import atomic_write_bytes, write_json  # noqa: E402
from painter.glove import load_folder  # noqa: E402
from painter.glovesim import synthetic_dataset  # noqa: E402

REAL = HERE.parent.parent.parent / "shared" / "data" / "dronelight-glove" / "recordings"


def spectrum(recs, n_fft=64):
    """Mean amplitude spectrum (per axis) of the gesture with its mean removed, in g per bin, at 50 Hz."""
    out = []
    for r in recs:
        a = r.accel - r.accel.mean(axis=0)
        a = np.pad(a, ((0, max(0, n_fft - len(a))), (0, 0)))[:n_fft] if len(a) < n_fft else a[:n_fft]
        out.append(np.abs(np.fft.rfft(a * np.hanning(n_fft)[:, None], axis=0)))
    return np.fft.rfftfreq(n_fft, 1 / 50.0), np.mean(out, axis=0)


def _smooth(a):
    from scipy.signal import butter, filtfilt
    b, c = butter(3, 0.2)
    return filtfilt(b, c, a, axis=0, padlen=min(9, len(a) - 1))


def plane_and_vibration(recs):
    """Per gesture: the sensor axis most normal to the drawing plane (least-variance direction of the smoothed
    motion, absolute components) and the vibration (sd of what the paper's low-pass removes), per axis."""
    normal, vib = [], []
    for r in recs:
        sm = _smooth(r.accel)
        vib.append((r.accel - sm).std(axis=0))
        normal.append(np.abs(np.linalg.eigh(np.cov((sm - sm.mean(axis=0)).T))[1][:, 0]))
    return np.mean(normal, axis=0), np.mean(vib, axis=0)


def path_in_plane(rec):
    """The hand's path in the sensor's y-z plane by integrating the gravity-removed motion twice (velocity
    forced to zero at both ends): a rough picture of the letter as drawn, exact only without rotation."""
    acc = (_smooth(rec.accel) - rec.accel.mean(axis=0)) * 9.81
    v = np.cumsum(acc, axis=0) / rec.rate_hz
    v -= np.linspace(0, 1, len(v))[:, None] * v[-1]
    return np.cumsum(v, axis=0) / rec.rate_hz


def cycles_per_gesture(recs) -> np.ndarray:
    """Per gesture: the spectral centroid of the low-passed motion on the gesture's own time axis (the
    paper's filter, resampled to 32 points), in cycles per gesture: how many acceleration swings a letter
    takes whatever its duration. A jerky start or end, or a letter cut into many stop-and-go pieces, raises it."""
    from painter.gesture import exemplar_sequences
    x = exemplar_sequences(recs)
    x = x - x.mean(axis=1, keepdims=True)
    power = (np.abs(np.fft.rfft(x, n=128, axis=1)) ** 2).sum(axis=2)
    f = np.fft.rfftfreq(128, 1 / 32)
    return (power * f).sum(axis=1) / power.sum(axis=1)


def out_of_plane_share(recs) -> np.ndarray:
    """Per gesture: the share of the low-passed motion's variance off its best-fit plane (least eigenvalue
    over the sum): 0 for a letter drawn on a flat sheet, more when the hand also moves toward and away."""
    out = []
    for r in recs:
        m = _smooth(r.accel)
        w = np.linalg.eigvalsh(np.cov((m - m.mean(axis=0)).T))
        out.append(w[0] / max(w.sum(), 1e-12))
    return np.array(out)


def energy_half_time(recs) -> np.ndarray:
    """Per gesture: the fraction of its duration by which half the low-passed motion energy has gone by
    (0.5 for a letter drawn at an even pace between the clasp and its release)."""
    out = []
    for r in recs:
        m = _smooth(r.accel)
        e = np.cumsum(((m - m.mean(axis=0)) ** 2).sum(axis=1))
        out.append(np.searchsorted(e, 0.5 * e[-1]) / max(len(e) - 1, 1))
    return np.array(out)


def summary(recs):
    lens = np.array([len(r) for r in recs])
    means = np.array([r.accel.mean(axis=0) for r in recs])
    spreads = np.array([r.accel.std(axis=0) for r in recs])
    normal, vib = plane_and_vibration(recs)
    return {"n": len(recs), "length_mean": float(lens.mean()), "length_std": float(lens.std()),
            "length_p5_p95": [float(x) for x in np.percentile(lens, [5, 95])],
            "axis_mean": means.mean(axis=0).round(3).tolist(), "axis_mean_spread": means.std(axis=0).round(3).tolist(),
            "axis_std": spreads.mean(axis=0).round(3).tolist(),
            "clipped_fraction": float(np.mean([np.mean(np.abs(r.accel) >= 1.9999) for r in recs])),
            "plane_normal_axis_abs": normal.round(3).tolist(), "vibration_sd": vib.round(3).tolist(),
            "duration_s_mean": float(np.mean([len(r) / r.rate_hz for r in recs])),
            "cycles_per_gesture": {lab: round(float(cycles_per_gesture([r for r in recs if r.label == lab]).mean()), 2)
                                   for lab in sorted({r.label for r in recs})},
            "out_of_plane_share": round(float(out_of_plane_share(recs).mean()), 3),
            "energy_half_time": {lab: round(float(energy_half_time([r for r in recs if r.label == lab]).mean()), 2)
                                 for lab in sorted({r.label for r in recs})},
            "energy_half_time_sd": round(float(energy_half_time(recs).std()), 3)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--users", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    real = load_folder(REAL)
    sim = synthetic_dataset(sorted({r.label for r in real}), args.users, 1, seed=args.seed)
    fig, ax = plt.subplots(3, 4, figsize=(16, 10.5))
    ax = ax.ravel()
    bins = np.arange(0, 260, 8)
    ax[0].hist([len(r) for r in real], bins, density=True, alpha=0.6, label="real")
    ax[0].hist([len(r) for r in sim], bins, density=True, alpha=0.6, label="simulated")
    ax[0].set_title("gesture length (samples at ~50 Hz)")
    ax[0].legend()
    for k, name in enumerate("xyz"):
        ax[1 + k].hist([r.accel[:, k].mean() for r in real], np.linspace(-1.2, 1.2, 40), density=True, alpha=0.6)
        ax[1 + k].hist([r.accel[:, k].mean() for r in sim], np.linspace(-1.2, 1.2, 40), density=True, alpha=0.6)
        ax[1 + k].set_title(f"mean of axis {name} (g): where gravity sits")
        ax[4 + k].hist([r.accel[:, k].std() for r in real], np.linspace(0, 1.2, 40), density=True, alpha=0.6)
        ax[4 + k].hist([r.accel[:, k].std() for r in sim], np.linspace(0, 1.2, 40), density=True, alpha=0.6)
        ax[4 + k].set_title(f"spread of axis {name} (g): the motion")
    f, sr = spectrum(real)
    _, ss = spectrum(sim)
    ax[7].semilogy(f, sr.mean(axis=1), label="real")
    ax[7].semilogy(f, ss.mean(axis=1), label="simulated")
    ax[7].set_xlabel("Hz")
    ax[7].set_title("mean amplitude spectrum of the motion")
    ax[7].legend()
    for k, letter in enumerate(sorted({r.label for r in real})[:4]):
        for r in [r for r in real if r.label == letter][:3]:
            p = path_in_plane(r)
            ax[8 + k].plot(p[:, 1], p[:, 2], color="C0", alpha=0.8)
        for r in [r for r in sim if r.label == letter][:3]:
            p = path_in_plane(r)
            ax[8 + k].plot(p[:, 1], p[:, 2], color="C1", alpha=0.8)
        ax[8 + k].set_aspect("equal", "datalim")
        ax[8 + k].set_title(f"{letter}: motion integrated twice, y-z (m)")
    fig.suptitle(f"glove simulator ({args.users} users, seed {args.seed}) vs. the paper's {len(real)} real recordings")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    atomic_write_bytes(HERE / "comparison.png", buf.getvalue())
    band = lambda s, lo, hi: float(s[(f >= lo) & (f < hi)].mean())  # noqa: E731
    res = {"real": summary(real), "simulated": summary(sim), "users": args.users, "seed": args.seed,
           "spectrum_share_above_5hz": {"real": band(sr.mean(1), 5, 26) / band(sr.mean(1), 0, 26),
                                        "simulated": band(ss.mean(1), 5, 26) / band(ss.mean(1), 0, 26)}}
    write_json(HERE / "comparison.json", res)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
