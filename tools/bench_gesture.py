#!/usr/bin/env python3
"""Benchmark the glove gesture recognition: prints the table issue 3 asks for (and `--json`).

    .venv/bin/python tools/bench_gesture.py [--users 100] [--epochs 15] [--repeats 3] [--seed 0] [--json]

Rows: the paper's protocol on the shared recordings; a strong model trained on simulated users only and
tested on the shared real recordings (sim-to-real); one-shot and three-shot adaptation (recordings 1, or
1-3, of each letter plus simulated users, drawn 5 % of the time as `gesture train` draws them; tested on the
other shared recordings; the user's recordings act as DTW exemplars) beside the 1-nearest-neighbour baseline
on the 30 paper features; a letter recorded once among letters recorded eight times
(S, K, O, L in turn: what the shipped model knows of J); accuracy on simulated users left out of training (SKOLJ, and
all symbols with the shipped model, and for all symbols split by how fluently the user joins movements,
160 other users); rejection of simulated non-gestures and false rejections of real
letters; gloves whose board sits at a random orientation, before and after `gesture mount`; milliseconds per
gesture; with `--writer-users N`, the shipped recipe at N simulated users trained on some of the writer's
recordings and tested on his others (recordings 1-3 or 4-6 of each letter; or one letter recorded once, as
his J is). Timings on a shared machine are inflated. The sim-to-real row moves by
about 0.1 from seed to seed; to tell whether a change helps it, use `tools/bench_sim_to_real.py` (20 seeds).
"""
import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from painter import glyphs as G  # noqa: E402
from painter.gesture import (REJECT, GestureModel, default_model, evaluate, feature_matrix, fit_mount,  # noqa: E402
                             paper_protocol, train_strong)
from painter.glove import load_folder, recording_number  # noqa: E402
from painter.glovesim import (NON_GESTURES, random_user, simulate_gesture, synthetic_dataset,  # noqa: E402
                              synthetic_non_gestures)

REAL = ROOT.parent / "shared" / "data" / "dronelight-glove" / "recordings"
TARGETS = {"paper protocol": 0.98, "sim-to-real SKOLJ": 0.90, "one-shot + sim": 0.95,
           "left-out sim users ALL": 0.97, "ms per gesture": 1.0}


def _number(rec) -> int:
    return recording_number(rec.source) or 0


def one_nn(train, test) -> float:
    """The simplest baseline: 1-nearest-neighbour on the paper's 30 features."""
    from sklearn.neighbors import KNeighborsClassifier

    knn = KNeighborsClassifier(1).fit(feature_matrix(train), [r.label for r in train])
    return float(np.mean(knn.predict(feature_matrix(test)) == np.array([r.label for r in test])))


def training_users(letters, users: int, seed: int) -> tuple[list, list]:
    """The simulated training data of the sim-only recipe: `users` x 2 recordings of `letters`, and a quarter
    as many non-gestures (`tools/bench_sim_to_real.py` trains on the same)."""
    sim = synthetic_dataset(letters, users, 2, seed=seed + 1)
    return sim, synthetic_non_gestures(len(sim) // 4, seed=seed + 2, symbols=letters)


def calibration_users(letters, seed: int) -> list:
    """What the rejection threshold is calibrated on: users left out of training (and out of the test users),
    and non-gestures."""
    return synthetic_dataset(letters, 10, 2, seed=seed + 3) + synthetic_non_gestures(100, seed=seed + 4,
                                                                                    symbols=letters)


def left_out_users(letters, seed: int) -> list:
    """20 simulated users left out of training and calibration, 2 recordings of each letter."""
    return synthetic_dataset(letters, 20, 2, seed=seed + 1000)


def simulated_rows(real, skolj, users: int, epochs: int, seed: int, log) -> dict:
    """The rows that train on simulated users (sim-to-real, adaptation, left-out users), for one seed: the
    simulated users, the training seed and the calibration users all change with it."""
    rows = {}
    log(f"simulating users (seed {seed}) ...")
    sim, neg = training_users(skolj, users, seed)
    held_sim = left_out_users(skolj, seed)
    held_neg = synthetic_non_gestures(200, seed=seed + 1001, symbols=skolj)
    calib = calibration_users(skolj, seed)

    log("sim-to-real ...")
    m_sim = train_strong(sim, negatives=neg, epochs=epochs, seed=seed, calibration=calib)
    rows["sim-to-real SKOLJ"] = {"value": evaluate(m_sim, real)["accuracy"], "n": len(real)}
    rows["left-out sim users SKOLJ"] = {"value": evaluate(m_sim, held_sim)["accuracy"], "n": len(held_sim)}

    def adapted(user):
        """A strong model of the simulated users plus the user's recordings, as `gesture train` weighs them."""
        return train_strong(sim + user, negatives=neg, epochs=epochs, seed=seed, calibration=calib)

    for shots, name in ((1, "one-shot"), (3, "three-shot")):
        log(f"{name} ...")
        train = [r for r in real if _number(r) <= shots]
        test = [r for r in real if _number(r) > shots]
        m = adapted(train)
        res = evaluate(m, test)
        rows[f"{name} + sim"] = {"value": res["accuracy"], "n": len(test), "rejected": res["rejected"]}
        threshold, m.threshold = m.threshold, 0.0
        rows[f"{name} + sim, no threshold"] = {"value": evaluate(m, test)["accuracy"], "n": len(test)}
        m.threshold = threshold
        rows[f"{name} 1-NN baseline"] = {"value": one_nn(train, test), "n": len(test)}
        if shots == 1:
            m_one = m

    # the shipped model's J: one real recording of a letter among many of the others (each letter in turn)
    log("a letter recorded once among letters recorded eight times ...")
    once, once_nn, n_once = [], [], 0
    for letter in [s for s in skolj if sum(r.label == s for r in real) >= 9]:
        train = [r for r in real if _number(r) <= (1 if r.label == letter else 8)]
        test = [r for r in real if r.label == letter and _number(r) > 1]
        once.append(evaluate(adapted(train), test)["accuracy"] * len(test))
        once_nn.append(one_nn(train, test) * len(test))
        n_once += len(test)
    rows["letter recorded once, others 8 times + sim"] = {"value": sum(once) / n_once, "n": n_once}
    rows["letter recorded once, others 8 times 1-NN baseline"] = {"value": sum(once_nn) / n_once, "n": n_once}

    for label, model in (("sim-only", m_sim), ("one-shot", m_one)):
        rej = np.mean([lab == REJECT for lab, _ in model.predict(held_neg)])
        false_rej = np.mean([lab == REJECT for lab, _ in model.predict(real)])
        rows[f"non-gestures rejected ({label})"] = {"value": float(rej), "n": len(held_neg)}
        rows[f"real letters falsely rejected ({label})"] = {"value": float(false_rej), "n": len(real)}
    rows["unseen sim users' letters falsely rejected (sim-only)"] = {
        "value": float(np.mean([lab == REJECT for lab, _ in m_sim.predict(held_sim)])), "n": len(held_sim)}
    return rows


def _mean_rows(runs: list[dict]) -> dict:
    """One row per measure: the mean over seeds, with the smallest and every seed's value."""
    out = {}
    for name in runs[0]:
        vals = [r[name]["value"] for r in runs]
        keep = {k: v for k, v in runs[0][name].items() if k in ("n", "note")}
        out[name] = dict(keep, value=float(np.mean(vals)), min=float(np.min(vals)),
                         per_seed=[round(float(v), 4) for v in vals])
    return out


FLUENCY_USERS, FLUENT_BLEND = 160, 0.45


def mount_rows(shipped, seed: int, users: int = 20, fit_symbols: str = "SOHELP") -> dict:
    """Gloves whose board sits at a random orientation on the hand (uniform over all rotations): every
    symbol of each user read by the shipped model as it is, and after `gesture mount` on one recording each
    of `fit_symbols` by the same user."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed + 2003)
    before, after = [], []
    for _ in range(users):
        user = random_user(rng)
        board = Rotation.random(random_state=rng) * Rotation.from_euler("xyz", user.mount_rpy_deg, degrees=True)
        user = dataclasses.replace(user, mount_rpy_deg=tuple(board.as_euler("xyz", degrees=True)))
        fitted, _ = fit_mount(shipped, [simulate_gesture(s, user, rng) for s in fit_symbols])
        test = [simulate_gesture(s, user, rng) for s in G.SYMBOLS]
        before.append(evaluate(shipped, test)["accuracy"])
        after.append(evaluate(fitted, test)["accuracy"])
    n = users * len(G.SYMBOLS)
    return {"board at a random orientation, as it is": {"value": float(np.mean(before)), "n": n},
            f"board at a random orientation, mount fitted on {fit_symbols}": {"value": float(np.mean(after)), "n": n,
                                                                           "note": f"{users} users"}}


def shipped_rows(shipped, real, seed: int) -> dict:
    """The shipped model (all symbols) on 40 simulated users left out of training (1520 gestures) and 400
    non-gestures, on the shared real recordings (which it was trained on), and its speed."""
    rows = {}
    held_all = synthetic_dataset(G.SYMBOLS, 40, 1, seed=seed + 2000)
    res_all = evaluate(shipped, held_all)
    rows["left-out sim users ALL"] = {"value": res_all["accuracy"], "n": len(held_all)}
    rows["left-out sim users ALL, falsely rejected"] = {"value": res_all["rejected"] / res_all["n"], "n": len(held_all)}
    rows["shipped model on shared real"] = {"value": evaluate(shipped, real)["accuracy"], "n": len(real),
                                            "note": "trained on these recordings too"}
    # by how fluently the user joins one movement to the next (`GloveUser.blend`, 0..0.6): the most fluent
    # quarter overlaps movements so much that some letters lose their shape (a t's crossbar merges with its stem)
    fluent, people, who = synthetic_dataset(G.SYMBOLS, FLUENCY_USERS, 1, seed=seed + 2002, return_users=True)
    right = np.array([lab == r.label for (lab, _), r in zip(shipped.predict(fluent), fluent)])
    high = np.array([people[i].blend >= FLUENT_BLEND for i in who])
    for name, m in ((f"left-out sim users ALL, blend >= {FLUENT_BLEND}", high),
                    (f"left-out sim users ALL, blend < {FLUENT_BLEND}", ~high)):
        rows[name] = {"value": float(right[m].mean()), "n": int(m.sum()), "note": f"{FLUENCY_USERS} users"}
    held_all_neg = synthetic_non_gestures(400, seed=seed + 2001)
    rejected = np.array([lab == REJECT for lab, _ in shipped.predict(held_all_neg)])
    rows["non-gestures rejected (shipped)"] = {"value": float(rejected.mean()), "n": len(held_all_neg)}
    kinds = np.array([str(r.source).rsplit(":", 1)[-1] for r in held_all_neg])
    for kind in NON_GESTURES:  # a shake is easy, half a letter is sometimes a letter (half an E is an F)
        rows[f"non-gestures rejected (shipped), {kind}"] = {"value": float(rejected[kinds == kind].mean()),
                                                            "n": int((kinds == kind).sum())}
    rows.update(mount_rows(shipped, seed))
    batch = held_all[:100]
    shipped.predict(batch[:4])
    t = time.perf_counter()
    for _ in range(3):
        shipped.predict(batch)
    rows["ms per gesture"] = {"value": (time.perf_counter() - t) / (3 * len(batch)) * 1000, "n": len(batch),
                              "note": "shipped strong model, batches of 100"}
    t = time.perf_counter()
    for r in batch[:20]:
        shipped.predict([r])
    rows["ms per gesture (one at a time)"] = {"value": (time.perf_counter() - t) / 20 * 1000, "n": 20}
    return rows


def writer_splits(real) -> dict:
    """Which of the writer's recordings each writer row trains on (a boolean a recording): recordings 1-3 (then
    4-6) of each letter, and whole a letter recorded 3 times or fewer (J); then each letter recorded often
    (S, K, O, L) recorded once, its recording 1, beside all the others: what the shipped model knows of his J."""
    from collections import Counter

    counts = Counter(r.label for r in real)
    splits = {f"trained on {first}-{first + 2}": [counts[r.label] <= 3 or first <= _number(r) <= first + 2
                                                  for r in real] for first in (1, 4)}
    for letter in sorted(c for c, n in counts.items() if n > 3):
        splits[f"{letter} recorded once, the others all"] = [r.label != letter or _number(r) == 1 for r in real]
    return splits


def writer_rows(real: list, users: int, log) -> dict:
    """How the shipped model may read recordings of the writer that it was not trained on (it was trained on all
    the shared ones `real`): the command in its card, with `users` simulated users instead of its own number,
    trained on each of `writer_splits` and tested on the other shared recordings, all 38 symbols to choose from."""
    import contextlib
    import io
    import shlex
    import shutil
    import tempfile

    from reader.cli import main as cli

    argv = shlex.split(json.loads((ROOT / "models" / "gesture.json").read_text())["command"])[1:]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k, (name, in_train) in enumerate(writer_splits(real).items()):
            train = [r for r, keep in zip(real, in_train) if keep]
            test = [r for r, keep in zip(real, in_train) if not keep]
            train_dir, out = Path(tmp) / f"train{k}", Path(tmp) / f"m{k}.safetensors"
            train_dir.mkdir()
            for r in train:
                shutil.copy(r.source, train_dir)
            args = list(argv)
            for flag, value in (("--out", out), ("--data", train_dir), ("--synthetic-users", users)):
                args[args.index(flag) + 1] = str(value)
            log(f"the shipped recipe at {users} users, {name} ...")
            with contextlib.redirect_stdout(io.StringIO()):  # its --json summary is not this bench's output
                rc = cli(args)
            if rc != 0:
                raise SystemExit(f"gesture train failed: {shlex.join(args)}")
            res = evaluate(GestureModel.load(out), test)
            rows[f"writer's unseen recordings, shipped recipe at {users} users, {name}"] = {
                "value": res["accuracy"], "n": res["n"], "rejected": res["rejected"],
                "note": json.dumps(res["confusion"])}
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--users", type=int, default=100, help="simulated users for training")
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--repeats", type=int, default=3, help="seeds of the paper protocol")
    ap.add_argument("--data", type=Path, default=REAL)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", type=int, default=3, help="seeds of every row that trains on simulated users "
                    "(the figure is their mean)")
    ap.add_argument("--model", type=Path, default=None, help="the shipped model's rows for this model instead")
    ap.add_argument("--shipped-only", action="store_true", help="only the shipped model's rows")
    ap.add_argument("--writer-users", type=int, default=0, help="also train the shipped recipe at this many "
                    "simulated users on some of the writer's recordings and read the others (6 splits, about "
                    "10 min each on one core at 1000; 0: skip)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    log = (lambda *a: None) if args.json else (lambda *a: print(*a, file=sys.stderr, flush=True))
    real = load_folder(args.data)
    skolj = sorted({r.label for r in real})
    rows = {}

    if not args.shipped_only:
        log("paper protocol ...")
        runs = [paper_protocol(real, seed=args.seed + k) for k in range(args.repeats)]
        rows["paper protocol"] = {"value": float(np.mean([r["accuracy"] for r in runs])),
                                  "min": float(np.min([r["accuracy"] for r in runs])),
                                  "n_test": runs[0]["n_test"], "excluded": runs[0]["excluded"]}
        rows.update(_mean_rows([simulated_rows(real, skolj, args.users, args.epochs, args.seed + k, log)
                                for k in range(args.seeds)]))

    log("all symbols, shipped model ...")
    rows.update(shipped_rows(default_model() if args.model is None else GestureModel.load(args.model), real, args.seed))
    if args.writer_users:
        rows.update(writer_rows(real, args.writer_users, log))

    result = {"rows": rows, "targets": TARGETS, "users": args.users, "epochs": args.epochs, "seed": args.seed}
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{'measure':54s} {'value':>8s} {'min':>6s} {'target':>8s}  n   (value: mean over {args.seeds} seeds "
          "where a row trains on simulated users, min: the worst seed)")
    for name, row in rows.items():
        tgt = TARGETS.get(name)
        low = f"{row['min']:6.3f}" if "min" in row else ""
        print(f"{name:54s} {row['value']:8.3f} {low:>6s} "
              f"{'' if tgt is None else ('<= ' if 'ms' in name else '>= ') + str(tgt):>8s}"
              f"  {row.get('n', row.get('n_test', ''))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
