#!/usr/bin/env python3
"""Sim-to-real over many seeds: is a change to the glove simulator (or to the network's augmentation) better
for the paper's real recordings, or noise?

    .venv/bin/python tools/bench_sim_to_real.py [--seeds 20] [--users 100] [--epochs 15]
        [--members 1] [--set NAME=VALUE ...] [--json OUT] [--compare BASE.json]

Each seed simulates 100 users x 2 recordings of SKOLJ (plus non-gestures and calibration users), trains the
`strong` model on them alone (the recipe of `tools/bench_gesture.py`'s sim-to-real row, about 13 s a seed
on one core) and reads the 49 shared real recordings; `--members 2` trains a pair on other simulated users
each and averages them, as the shipped model does. One model's score on those 49 files moves by about 0.1
from seed to seed, so a change must be measured over many seeds (20: a standard error of 0.02-0.03). With
`--compare`, the same seeds are paired with an earlier run's `--json`; the paired difference's standard
error was 0.014-0.046 on 20 seeds, against about 0.037 for two unpaired means.

`--set` changes a constant of `painter.glovesim` for the run (e.g. `UNEVEN_PACE_P=0`, `CLASP_LEAD_S=-0.05:0.5`
for a range), of `painter.gestnet` with a `net.` prefix (`net.USE_DURATION=0`), or of the network's training
augmentation with an `aug.` prefix (`aug.rot=45`). The left-out
simulated users are drawn from the same, changed simulator.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from painter import gestnet  # noqa: E402
from painter import glovesim as GS  # noqa: E402
from painter.gesture import ensemble, evaluate, train_strong  # noqa: E402
from painter.glove import load_folder  # noqa: E402
from bench_gesture import REAL, calibration_users, left_out_users, training_users  # noqa: E402  (tools/)

LETTERS = "SKOLJ"
MEMBER_SEED_STEP = 7919  # seeds of an ensemble's later members: far from the seeds of the other runs


def apply_setting(text: str) -> None:
    """NAME=VALUE: a constant of painter.glovesim, `net.NAME=VALUE` of painter.gestnet, or `aug.KEY=VALUE` for
    gestnet.AUG; `a:b` is a range, a boolean is 0/1/true/false."""
    name, _, value = text.partition("=")
    if not value:
        raise SystemExit(f"--set {text}: expected NAME=VALUE")
    if name.startswith("aug."):
        key = name[4:]
        if key not in gestnet.AUG:
            raise SystemExit(f"--set {text}: gestnet.AUG has no {key!r} (it has {', '.join(gestnet.AUG)})")
        gestnet.AUG[key] = float(value)
        return
    module, where = GS, "painter.glovesim"
    if name.startswith("net."):
        module, where, name = gestnet, "painter.gestnet", name[4:]
    if not name.isupper() or not hasattr(module, name):
        raise SystemExit(f"--set {text}: {where} has no constant {name!r}")
    old = getattr(module, name)
    try:
        if isinstance(old, bool):
            if value.lower() not in ("0", "1", "true", "false"):
                raise ValueError
            new = value.lower() in ("1", "true")
        else:
            new = tuple(float(v) for v in value.split(":")) if isinstance(old, tuple) else type(old)(value)
    except ValueError:
        raise SystemExit(f"--set {text}: {value!r} is not a {type(old).__name__}") from None
    setattr(module, name, new)


def one_seed(real, seed: int, users: int, epochs: int, members: int = 1) -> dict:
    calib = calibration_users(LETTERS, seed)
    models = []
    for k in range(members):  # as the shipped pair: each member on its own simulated users and seed
        member_seed = seed + MEMBER_SEED_STEP * k
        sim, neg = training_users(LETTERS, users, member_seed)
        models.append(train_strong(sim, negatives=neg, epochs=epochs, seed=member_seed, calibration=calib))
    model = models[0] if members == 1 else ensemble(models, calib)
    res = evaluate(model, real)
    threshold, model.threshold = model.threshold, 0.0
    no_reject = evaluate(model, real)["accuracy"]
    model.threshold = threshold
    held = evaluate(model, left_out_users(LETTERS, seed))["accuracy"]
    return {"seed": seed, "real": res["accuracy"], "real_no_rejection": no_reject,
            "per_class": {k: round(v, 3) for k, v in res["per_class"].items()}, "left_out_sim_users": held}


def summary(runs: list[dict]) -> dict:
    real = np.array([r["real"] for r in runs])
    return {"seeds": len(runs), "real_mean": float(real.mean()),
            "real_standard_error": float(real.std(ddof=1) / np.sqrt(len(real))) if len(real) > 1 else None,
            "real_no_rejection_mean": float(np.mean([r["real_no_rejection"] for r in runs])),
            "left_out_sim_users_mean": float(np.mean([r["left_out_sim_users"] for r in runs])),
            "per_class_mean": {k: round(float(np.mean([r["per_class"][k] for r in runs])), 3)
                               for k in runs[0]["per_class"]}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--users", type=int, default=100)
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--members", type=int, default=1, help="an ensemble of this many models, as the shipped pair")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--json", type=Path, help="write every seed's scores and the summary here")
    ap.add_argument("--compare", type=Path, help="an earlier --json: the difference, seed by seed")
    args = ap.parse_args(argv)
    for setting in args.set:
        apply_setting(setting)
    base = None
    if args.compare:
        try:
            base = json.loads(args.compare.read_text())
            prev = {int(r["seed"]): float(r["real"]) for r in base["runs"]}
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise SystemExit(f"--compare {args.compare}: not a --json of this tool ({e.__class__.__name__})") from None
    import torch

    torch.set_num_threads(1)  # small models: one thread each, so two runs can go side by side
    real = load_folder(REAL)
    runs, t0 = [], time.time()
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        runs.append(one_seed(real, seed, args.users, args.epochs, args.members))
        r = runs[-1]
        print(f"seed {seed}: real {r['real']:.3f} (no rejection {r['real_no_rejection']:.3f}) {r['per_class']}; "
              f"left-out simulated users {r['left_out_sim_users']:.3f}  [{time.time() - t0:.0f} s]", flush=True)
    out = {"settings": args.set, "users": args.users, "epochs": args.epochs, "members": args.members,
           "summary": summary(runs), "runs": runs}
    sm = out["summary"]
    se = f" +- {sm['real_standard_error']:.3f}" if sm["real_standard_error"] is not None else ""
    print(f"sim-to-real SKOLJ over {sm['seeds']} seeds: {sm['real_mean']:.3f}{se} (standard error; target >= 0.90), "
          f"no rejection {sm['real_no_rejection_mean']:.3f}, per class {sm['per_class_mean']}, "
          f"left-out simulated users {sm['left_out_sim_users_mean']:.3f}")
    if base:
        d = np.array([r["real"] - prev[r["seed"]] for r in runs if r["seed"] in prev])
        if len(d) > 1:
            out["paired_difference"] = {"n": len(d), "mean": float(d.mean()),
                                        "standard_error": float(d.std(ddof=1) / np.sqrt(len(d)))}
            print(f"against {args.compare} ({base.get('settings') or 'no settings'}), same seeds: "
                  f"{d.mean():+.3f} +- {d.std(ddof=1) / np.sqrt(len(d)):.3f}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
