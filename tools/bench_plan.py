#!/usr/bin/env python3
"""Benchmark the planner and the simulated quadrotor (issue 4).

Every glyph planned at 1 m letter height; the worst speed and acceleration over all of them against the
limits (the plan's 100 Hz samples, and the Crazyflie polynomial pieces evaluated at 1 kHz); simulated tracking
error without wind and with 0.5 m/s gusts; seconds per character. Targets: limits never exceeded by more than
1%; RMS tracking error <= 2 cm calm and <= 5 cm in gusts; <= 12 s per character at 1 m height.

    .venv/bin/python tools/bench_plan.py [--height 1.0] [--seeds 2] [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from painter import export as E  # noqa: E402
from painter import glyphs as G  # noqa: E402
from painter.drones import flight_metrics  # noqa: E402
from painter.drones.sim import SimDrone  # noqa: E402
from painter.plan import CHAR_GAP_S, kinematics, plan_text  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=float, default=1.0)
    ap.add_argument("--v-max", type=float, default=1.0)
    ap.add_argument("--a-max", type=float, default=2.0)
    ap.add_argument("--seeds", type=int, default=2, help="simulated flights per glyph and wind")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    rows, t_plan = [], 0.0
    worst = {"v": 0.0, "a": 0.0, "v_poly": 0.0, "a_poly": 0.0}
    names = list(G.SYMBOLS)
    for name in names:
        tok = name if len(name) == 1 else f"<{name}>"
        t0 = time.perf_counter()
        plan = plan_text(tok, height=args.height, v_max=args.v_max, a_max=args.a_max)
        t_plan += time.perf_counter() - t0
        speed, acc = kinematics(plan.t, plan.xyz)
        pieces = E.crazyflie_pieces(plan)
        _, vp = E.sample_pieces(pieces, 1000, 1)
        _, ap_ = E.sample_pieces(pieces, 1000, 2)
        c = plan.chars[0]
        row = {"glyph": name, "paint_s": round(c["t1"] - c["t0"], 2), "v": float(speed.max()), "a": float(acc.max()),
               "v_poly": float(np.linalg.norm(vp, axis=1).max()), "a_poly": float(np.linalg.norm(ap_, axis=1).max()),
               "pieces": len(pieces)}
        for w in (0.0, 0.5):
            errs = [flight_metrics(plan, SimDrone(wind_mps=w, seed=s).fly(plan))["rms_error_m"] for s in range(args.seeds)]
            row[f"rms_wind{w}"] = float(np.sqrt(np.mean(np.square(errs))))
        for k in worst:
            worst[k] = max(worst[k], row[k])
        rows.append(row)
        print(f"{name:6} paint {row['paint_s']:5.2f} s  v {row['v']:.3f}  a {row['a']:.3f}  "
              f"poly v {row['v_poly']:.3f} a {row['a_poly']:.3f} ({row['pieces']} pieces)  "
              f"rms calm {row['rms_wind0.0'] * 100:.2f} cm  gusts {row['rms_wind0.5'] * 100:.2f} cm", file=sys.stderr)

    msg = plan_text("SOS HELP 123", height=args.height, v_max=args.v_max, a_max=args.a_max)
    n_chars = len(msg.chars)
    paint = np.array([r["paint_s"] for r in rows])
    per_char = paint + CHAR_GAP_S  # each character of an inplace message: painting plus the dark gap
    rms0 = float(np.sqrt(np.mean([r["rms_wind0.0"] ** 2 for r in rows])))
    rms5 = float(np.sqrt(np.mean([r["rms_wind0.5"] ** 2 for r in rows])))
    summary = {
        "height_m": args.height, "v_max": args.v_max, "a_max": args.a_max, "glyphs": len(rows),
        "worst_speed_ratio": round(worst["v"] / args.v_max, 4), "worst_accel_ratio": round(worst["a"] / args.a_max, 4),
        "worst_poly_speed_ratio": round(worst["v_poly"] / args.v_max, 4),
        "worst_poly_accel_ratio": round(worst["a_poly"] / args.a_max, 4),
        "rms_error_calm_m": round(rms0, 4), "rms_error_gusts_m": round(rms5, 4),
        "worst_rms_calm_m": round(max(r["rms_wind0.0"] for r in rows), 4),
        "worst_rms_gusts_m": round(max(r["rms_wind0.5"] for r in rows), 4),
        "paint_s_mean": round(float(paint.mean()), 2), "paint_s_max": round(float(paint.max()), 2),
        "s_per_char_mean": round(float(per_char.mean()), 2), "s_per_char_max": round(float(per_char.max()), 2),
        "message_s_per_char": round(msg.duration_s / n_chars, 2),
        "crazyflie_pieces_max": max(r["pieces"] for r in rows),
        "plan_ms_per_glyph": round(1000 * t_plan / len(rows), 1),
    }
    targets = {"limits": max(summary[k] for k in summary if k.endswith("_ratio")) <= 1.01,
               "rms_calm": summary["worst_rms_calm_m"] <= 0.02, "rms_gusts": summary["worst_rms_gusts_m"] <= 0.05,
               "s_per_char": summary["s_per_char_max"] <= 12.0}
    summary["targets_met"] = targets
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:24} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
