"""The evaluation report: a Markdown page with the figures, per-stage confusion matrices, example
composites, the tracking-error distribution and the worst failures (the gesture as drawn, the composite), naming the command that reproduces it."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from painter.fileio import atomic_write_text


def _confusion_png(path: Path, truth, pred, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = sorted(set(truth) | set(pred), key=lambda s: (len(s) > 1, s))
    idx = {s: i for i, s in enumerate(labels)}
    m = np.zeros((len(labels), len(labels)), int)
    for t, p in zip(truth, pred):
        m[idx[t], idx[p]] += 1
    size = max(4, 0.22 * len(labels) + 2)
    fig, ax = plt.subplots(figsize=(size, size))
    ax.imshow(m, cmap="Blues")
    ax.set_xticks(range(len(labels)), labels, rotation=90, fontsize=7)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title)
    for i in range(len(labels)):
        for j in range(len(labels)):
            if m[i, j]:
                ax.text(j, i, m[i, j], ha="center", va="center", fontsize=6,
                        color="white" if m[i, j] > m.max() / 2 else "black")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _errors_png(path: Path, rms) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.hist(np.asarray(rms) * 100, bins=30, color="#3b6")
    ax.set_xlabel("RMS tracking error while painting (cm)")
    ax.set_ylabel("trials")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def gesture_png(rec, title: str, top) -> bytes:
    """A picture of a gesture the gesture stage got wrong (PNG bytes): the hand's path as drawn, in the
    drawing plane from its start (o) to its end (x), where the recording keeps it (simulated users); the
    glove's accelerometer over time; and the model's three likeliest classes."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = rec.extra.get("hand_xyz")
    fig, axes = plt.subplots(1, 2 if path is not None else 1, figsize=(7.5 if path is not None else 4.5, 3),
                             gridspec_kw={"width_ratios": [1, 1.6]} if path is not None else None, squeeze=False)
    axes = axes[0]
    if path is not None:
        ax = axes[0]
        x, z = (path[:, 0] - path[:, 0].mean()) * 100, (path[:, 2] - path[:, 2].mean()) * 100
        ax.scatter(x, z, c=np.linspace(0, 1, len(x)), cmap="viridis", s=2)
        ax.plot(x[0], z[0], "o", color="#2a2", ms=7, mfc="none")
        ax.plot(x[-1], z[-1], "x", color="#d33", ms=7)
        ax.set_aspect("equal", "datalim")
        ax.set_xlabel("right (cm)", fontsize=8)
        ax.set_ylabel("up (cm)", fontsize=8)
        ax.set_title("hand path as drawn", fontsize=9)
        ax.tick_params(labelsize=7)
    ax = axes[-1]
    t = np.arange(len(rec.accel)) / rec.rate_hz
    for k, (name, colour) in enumerate(zip("xyz", ("#c33", "#3a3", "#36c"))):
        ax.plot(t, rec.accel[:, k], color=colour, lw=1, label=f"a{name}")
    ax.set_xlabel("s", fontsize=8)
    ax.set_ylabel("g", fontsize=8)
    ax.legend(fontsize=7, loc="upper right")
    ax.tick_params(labelsize=7)
    ax.set_title("glove accelerometer; model: " + ", ".join(f"{c} {p:.2f}" for c, p in top), fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def _grid(results, path: Path, n: int = 24) -> int:
    tiles = []
    for r in results:
        if not r.get("images"):
            continue
        img = cv2.imdecode(np.frombuffer(r["images"][0], np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            continue
        tile = np.zeros((190, 160, 3), np.uint8)
        tile[:img.shape[0], :img.shape[1]] = img[:160, :160]
        ok = r["read"] == r["symbol"]
        cv2.putText(tile, f"{r['symbol']}->{r['read']}", (4, 184), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (80, 220, 80) if ok else (60, 60, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
        if len(tiles) >= n:
            break
    if not tiles:
        return 0
    cols = 8
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i:i + cols]) for i in range(0, len(tiles), cols)]
    cv2.imwrite(str(path), np.vstack(rows))
    return len(tiles)


def write_report(outdir, summary: dict, results: list[dict], command: str) -> Path:
    """Write `outdir/report.md` and its pictures; returns the Markdown path."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    pos = [r for r in results if not r.get("negative")]
    painted = [r for r in pos if r["read"] is not None]
    _confusion_png(out / "confusion_gesture.png", [r["symbol"] for r in pos], [r["gesture"] for r in pos],
                   "gesture: drawn -> recognised")
    if painted:
        _confusion_png(out / "confusion_reader.png", [r["gesture"] for r in painted],
                       [r["read"] for r in painted], "reader: painted -> read")
    _confusion_png(out / "confusion_roundtrip.png", [r["symbol"] for r in pos],
                   [r["read"] or "-" for r in pos], "round trip: gestured -> read")
    if painted:
        _errors_png(out / "tracking_errors.png", [r["rms_error_m"] for r in painted])
    _grid(painted, out / "examples.png")
    failures = [r for r in pos if r["read"] != r["symbol"]]
    failures.sort(key=lambda r: (r["gesture"] == r["symbol"], -r["gesture_confidence"]))
    fail_lines = []
    for k, r in enumerate(failures[:12]):
        pic = ""
        for name, png in ((f"failure_{k}_gesture.png", r.get("gesture_image")),
                          (f"failure_{k}.png", (r.get("images") or [None])[0])):
            if png:  # what was drawn (a gesture the glove stage got wrong), and what the station saw
                (out / name).write_bytes(png)
                pic += f" ![]({name})"
        stage = "gesture" if r["gesture"] != r["symbol"] else "reader"
        roll = f", camera rolled {r['roll_deg']} deg" if r.get("roll_deg") else ""
        fail_lines.append(f"| {r['index']} | {r['symbol']} | {r['gesture']} ({r['gesture_confidence']:.2f}) | "
                          f"{r['read']} | {stage} | {r['scene']}, {r['distance_m']} m, wind {r['wind_mps']}{roll} |{pic} |")
    s = summary
    fmt = lambda v: "n/a" if v is None else (f"{v:.4f}" if isinstance(v, float) else str(v))  # noqa: E731
    per_symbol = " ".join(f"{k}: {v['roundtrip_accuracy']:.2f} ({v['n']})" for k, v in s["per_symbol"].items())
    md = f"""# DroneLight round-trip evaluation

Reproduce with:

```
{command}
```

(seed {s['seed']}; the trials are identical for any number of workers.)

## Figures

| figure | value |
|---|---|
| trials | {s['trials']} |
| gesture accuracy (simulated users never seen in training; a rejection counts as wrong) | {fmt(s['gesture_accuracy'])} |
| painting RMS tracking error (m) | {fmt(s['paint_rms_m'])} |
| reader accuracy (read = painted) | {fmt(s['read_accuracy'])} |
| **round-trip accuracy** (read = gestured) | **{fmt(s['roundtrip_accuracy'])}** |
| negative trials / false alarms | {s['negative_trials']} / {s['false_alarms']} |
| median time from last stroke to alarm (s) | {fmt(s['median_time_to_alarm_s'])} over {s['alarm_trials']} alarms ({s['expected_alarms']} trials painted an alarm sign) |
| painted trials that alarmed under the wrong rule | {s.get('wrong_alarms', 0)} |
| wall time (s), workers | {s['seconds']}, {s['workers']} |

Per symbol (round-trip accuracy, trials): {per_symbol}

Conditions: `{json.dumps(s['conditions'])}`

## Stages

| gesture | reader | round trip |
|---|---|---|
| ![](confusion_gesture.png) | {'![](confusion_reader.png)' if painted else 'nothing painted'} | ![](confusion_roundtrip.png) |

Tracking errors: {'![](tracking_errors.png)' if painted else 'n/a'}

## Examples (composite as the station cut it; gestured -> read)

![](examples.png)

## Worst failures

| trial | gestured | recognised | read | failed stage | conditions | gesture as drawn, composite |
|---|---|---|---|---|---|---|
""" + "\n".join(fail_lines or ["| - | none | | | | | |"]) + "\n"
    return atomic_write_text(out / "report.md", md)
