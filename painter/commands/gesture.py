"""`dronelight gesture ...`: the paper's protocol, the glove simulator, and training/evaluating/applying models."""
from __future__ import annotations

import shlex
import sys
from pathlib import Path

from .. import glyphs as G
from ..errors import InputError
from ..executor import add_arguments
from . import add_glove_args, emit_json, info


def _letters(text: str) -> list[str]:
    if text.upper() == "ALL":
        return list(G.SYMBOLS)
    out = list(text.upper())
    if not out:
        raise InputError("--letters names no symbol (give letters and digits, or ALL)")
    for ch in out:
        if ch not in G.LETTERS and ch not in G.DIGITS:
            raise InputError(f"--letters: {ch!r} is not a letter or digit (or use ALL)")
    return out


#: the file each model kind is written as
MODEL_SUFFIX = {"rf": ".skops", "strong": ".safetensors"}


def _letters_name(letters) -> str:
    """How a card names a list of symbols: the letters, or ALL for the whole glyph library."""
    return "".join(letters) if len(letters) < len(G.SYMBOLS) else "ALL"


def _positive(name, value, minimum=1):
    if value < minimum:
        raise InputError(f"{name} must be >= {minimum}, got {value}")


def register(sub) -> None:
    g = sub.add_parser("gesture", help="glove gesture recognition: paper protocol, simulator, train, eval, classify")
    gs = g.add_subparsers(dest="gesture_command", required=True)

    p = gs.add_parser("paper", help="the paper's protocol on a folder of recordings (60/40 split, RF grid search)")
    p.add_argument("--data", required=True, type=Path, help="folder of <letter>_<n>.csv recordings")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=1, help="run with this many seeds (seed, seed+1, ...)")
    p.add_argument("--plot", type=Path, default=None, help="write the confusion matrix as a PNG")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_paper)

    p = gs.add_parser("synth", help="simulate glove users drawing symbols; write recordings in the paper's format")
    p.add_argument("--letters", default="SKOLJ", help="symbols: letters/digits, or ALL")
    p.add_argument("--users", type=int, default=5)
    p.add_argument("--per-user", type=int, default=5)
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    add_arguments(p)
    p.set_defaults(func=cmd_synth)

    p = gs.add_parser("train", help="train a gesture model on real folders and/or simulated users")
    p.add_argument("--out", required=True, type=Path, help="model path (.skops for rf, .safetensors for strong); "
                                                          "a JSON card is written beside it")
    p.add_argument("--data", action="append", type=Path, default=[], help="folder of recordings (repeatable)")
    p.add_argument("--synthetic-users", type=int, default=0, help="simulated users to add")
    p.add_argument("--per-user", type=int, default=2, help="recordings per symbol per simulated user")
    p.add_argument("--negatives", type=int, default=None,
                   help="simulated non-gestures (default: a quarter of the simulated gestures, at least 100)")
    p.add_argument("--letters", default="SKOLJ", help="symbols: letters/digits, or ALL")
    p.add_argument("--model", default=None, choices=["rf", "strong"],
                   help="rf (the paper's random forest) or strong (the CNN); default from --out: .safetensors "
                        "means strong, anything else rf")
    p.add_argument("--epochs", type=int, default=20, help="strong model: training epochs")
    p.add_argument("--real-share", type=float, default=None,
                   help="strong model: the share of training draws that are the --data recordings, among the "
                        "simulated ones (default 0.05)")
    p.add_argument("--context", type=int, default=None,
                   help="strong model: dilated blocks that let the network see the whole gesture (default 2; 0: "
                        "the four plain blocks of the models before 2026-12-20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    add_arguments(p)  # --workers simulate users in parallel: the same users, so the same model
    p.set_defaults(func=cmd_train)

    p = gs.add_parser("combine", help="one model of several strong ones trained apart (probabilities averaged), "
                                      "its rejection threshold calibrated again on simulated users")
    p.add_argument("models", nargs="+", type=Path, help="strong models (.safetensors) knowing the same symbols; an "
                                                               "ensemble adds its members")
    p.add_argument("--out", required=True, type=Path, help="the combined model; a JSON card is written beside it")
    p.add_argument("--calibration-users", type=int, default=300,
                   help="simulated users (and a quarter as many non-gestures per symbol) for the threshold")
    p.add_argument("--seed", type=int, default=0, help="the calibration users are those `train --seed` calibrates on")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_combine)

    p = gs.add_parser("eval", help="accuracy of a model on a folder of recordings (a rejection counts as wrong)")
    p.add_argument("--model", type=Path, default=None, help="model (default: the shipped one)")
    p.add_argument("--data", required=True, type=Path)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_eval)

    p = gs.add_parser("mount", help="fit a model to a glove whose board sits otherwise on the hand (turned, "
                                    "upside down): from a few of your labelled recordings, no training")
    p.add_argument("--model", type=Path, default=None,
                   help="a model trained on the simulated glove (default: the shipped one)")
    p.add_argument("--data", required=True, type=Path,
                   help="your recordings (<letter>_<n>.csv, e.g. from `gesture record`): one each of a few symbols")
    p.add_argument("--out", required=True, type=Path,
                   help="the model with the glove's mount in its card; use it with --model")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_mount)

    p = gs.add_parser("record", help="record your own gestures from a live glove, in the paper's file format")
    p.add_argument("--glove", required=True, metavar="SOURCE",
                   help="serial:/dev/ttyUSB0[?baud=115200], udp:127.0.0.1:5005 or replay:PATH (a replayed "
                        "folder comes in name order, whatever is prompted)")
    p.add_argument("--letters", required=True, help="the symbols to draw, in this order (e.g. SKOLJ, or ALL)")
    p.add_argument("--times", type=int, default=1, help="recordings of every symbol (default 1)")
    p.add_argument("--out", required=True, type=Path, help="folder for <letter>_<n>.csv (numbers never reused)")
    add_glove_args(p)
    p.add_argument("--idle-timeout", type=float, default=60.0,
                   help="give up when the glove is silent this many seconds (default 60)")
    p.add_argument("--model", type=Path, default=None,
                   help="the model that reads back what was recorded (default: the shipped one)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_record)

    p = gs.add_parser("classify", help="print one label per recording file ('-' when rejected)")
    p.add_argument("--model", type=Path, default=None, help="model (default: the shipped one)")
    p.add_argument("files", nargs="+", type=Path)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_classify)


def cmd_paper(args) -> int:
    import numpy as np

    from ..gesture import paper_protocol
    from ..glove import load_folder

    _positive("--repeats", args.repeats)
    recs = load_folder(args.data)
    runs = []
    for k in range(args.repeats):
        runs.append(paper_protocol(recs, seed=args.seed + k))
        if not args.json:
            info(f"seed {args.seed + k}: accuracy {runs[-1]['accuracy']:.3f} best {runs[-1]['best_params']}")
    res = dict(runs[0])
    if args.repeats > 1:
        acc = [r["accuracy"] for r in runs]
        res.update(accuracy_mean=float(np.mean(acc)), accuracy_min=float(np.min(acc)),
                   precision_mean=float(np.mean([r["precision"] for r in runs])),
                   recall_mean=float(np.mean([r["recall"] for r in runs])), accuracies=acc)
    if args.plot:
        _plot_confusion(args.plot, res["classes"], res["confusion"], f"paper protocol, seed {args.seed}: "
                        f"accuracy {res['accuracy']:.2f}")
        res["plot"] = str(args.plot)
    emit_json(res) if args.json else info(f"accuracy {res['accuracy']:.3f}, precision {res['precision']:.3f}, "
                                          f"recall {res['recall']:.3f} on {res['n_test']} test gestures")
    return 0


def _plot_confusion(path: Path, classes, matrix, title: str) -> None:
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..fileio import atomic_write_bytes

    fig, ax = plt.subplots(figsize=(1 + 0.6 * len(classes), 1 + 0.6 * len(classes)))
    ax.imshow(matrix, cmap="Blues")
    for i, row in enumerate(matrix):
        for j, v in enumerate(row):
            ax.text(j, i, str(v), ha="center", va="center")
    ax.set_xticks(range(len(classes)), classes)
    ax.set_yticks(range(len(classes)), classes)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=9)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


#: How `gesture train` draws its simulated users, in its model's card: each from its own random stream.
SIMULATION = "painter.glovesim.simulate_user: user i of seed s from default_rng([s, i])"


def cmd_synth(args) -> int:
    import json

    from ..executor import from_args, parse_spec
    from ..fileio import atomic_write_text
    from ..glove import write_recording
    from ..glovesim import synthetic_dataset

    _positive("--users", args.users)
    _positive("--per-user", args.per_user)
    _positive("--workers", args.workers)
    letters = _letters(args.letters)
    if args.out.is_dir() and (any(args.out.glob("*.csv")) or (args.out / "manifest.json").exists()):
        raise InputError(f"--out {args.out} already holds recordings or a manifest; give a new or empty folder "
                         "(writing into it would replace some files and leave others the manifest does not describe)")
    parse_spec(args.executor)  # a bad --executor is refused before the folder is made
    args.out.mkdir(parents=True, exist_ok=True)
    with from_args(args, progress=not args.json and args.users >= 5) as ex:
        recs, people, who = synthetic_dataset(letters, args.users, args.per_user, seed=args.seed,
                                              return_users=True, executor=ex)
    counter = {s: 0 for s in letters}
    users = [{"user": i, **user.to_json(), "files": []} for i, user in enumerate(people)]
    for rec, i in zip(recs, who):  # in user order, so names are the same on any executor
        counter[rec.label] += 1
        name = f"{rec.label}_{counter[rec.label]}.csv"
        write_recording(args.out / name, rec)
        users[i]["files"].append(name)
    manifest = {"generator": "painter.glovesim", "seed": args.seed, "letters": letters, "users": users,
                "command": "dronelight " + shlex.join(sys.argv[1:])}
    atomic_write_text(args.out / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    res = {"out": str(args.out), "files": sum(counter.values()), "users": args.users, "letters": letters}
    emit_json(res) if args.json else info(f"wrote {res['files']} recordings of {args.users} users to {args.out}")
    return 0


def cmd_train(args) -> int:
    from ..executor import from_args
    from ..gesture import train
    from ..glove import load_folder
    from ..glovesim import synthetic_dataset, synthetic_non_gestures

    if args.synthetic_users < 0 or (args.negatives is not None and args.negatives < 0):
        raise InputError("--synthetic-users and --negatives must be >= 0")
    if args.real_share is not None and not 0 <= args.real_share < 1:
        raise InputError(f"--real-share must be in [0, 1), got {args.real_share:g}")
    suffix = args.out.suffix.lower()
    if args.model is None:
        args.model = "strong" if suffix == ".safetensors" else "rf"
    for kind, its in MODEL_SUFFIX.items():
        if kind != args.model and suffix == its:
            raise InputError(f"--out {args.out}: a {args.model} model is not written as {its} "
                             f"(use {MODEL_SUFFIX[args.model]})")
    _positive("--per-user", args.per_user)
    _positive("--epochs", args.epochs)
    if args.context is not None and not 0 <= args.context <= 4:
        raise InputError(f"--context must be 0 to 4, got {args.context}")
    letters = _letters(args.letters)
    recs = []
    for d in args.data:
        recs += [r for r in load_folder(d) if r.label in letters]
    _positive("--workers", args.workers)
    with from_args(args, progress=not args.json and args.synthetic_users >= 100) as ex:
        recs += synthetic_dataset(letters, args.synthetic_users, args.per_user, seed=args.seed, executor=ex)
        if len({r.label for r in recs}) < 2:
            raise InputError("need recordings of at least two symbols: give --data and/or --synthetic-users")
        n_neg = (args.negatives if args.negatives is not None
                 else max(100, args.per_user * len(letters) * args.synthetic_users // 4))
        negatives = synthetic_non_gestures(n_neg, seed=args.seed + 7919, symbols=letters, executor=ex)
        # the rejection threshold is calibrated on simulated users who are not in the training set
        n_cal = max(4, args.synthetic_users // 10) if args.synthetic_users and args.model == "strong" else 0
        calibration = _calibration_users(letters, n_cal, args.seed, ex) if n_cal else None
    card = {"data": {"folders": [str(d) for d in args.data], "synthetic_users": args.synthetic_users,
                     "per_user": args.per_user, "negatives": n_neg,
                     "letters": _letters_name(letters), "simulation": SIMULATION},
            "seed": args.seed, "command": "dronelight " + shlex.join(sys.argv[1:])}
    kw = {"card": card}
    if args.model == "strong":
        card["data"]["calibration_users"] = n_cal
        kw.update(epochs=args.epochs, calibration=calibration, context=args.context)
        if args.real_share is not None:
            kw["real_share"] = args.real_share
        if not args.json:
            kw["progress"] = lambda ep, loss: info(f"epoch {ep}/{args.epochs} loss {loss:.3f}")
    model = train(recs, model=args.model, seed=args.seed, negatives=negatives, **kw)
    model.save(args.out)
    summary = {"out": str(args.out), "model": args.model, "n_train": len(recs), "n_negatives": n_neg,
               "classes": model.classes, "threshold": round(model.threshold, 4)}
    emit_json(summary) if args.json else info(f"trained {args.model} on {len(recs)} gestures -> {args.out}")
    return 0


def _calibration_users(letters, n: int, seed: int, executor=None) -> list:
    """Simulated users a model is calibrated on (one gesture of every symbol each) and a quarter as many
    non-gestures per symbol: never the users `train` simulates for training with any small seed."""
    from ..glovesim import synthetic_dataset, synthetic_non_gestures

    return (synthetic_dataset(letters, n, 1, seed=seed + 104729, executor=executor)
            + synthetic_non_gestures(max(40, n * len(letters) // 4), seed=seed + 104723, symbols=letters,
                                     executor=executor))


def cmd_combine(args) -> int:
    from ..gesture import GestureModel, ensemble

    _positive("--calibration-users", args.calibration_users)
    models = [GestureModel.load(p) for p in args.models]
    letters = models[0].symbols
    card = {"data": {"calibration_users": args.calibration_users, "letters": _letters_name(letters),
                     "members": [str(p) for p in args.models]},
            "seed": args.seed, "command": "dronelight " + shlex.join(sys.argv[1:])}
    model = ensemble(models, _calibration_users(letters, args.calibration_users, args.seed), card=card)
    model.save(args.out)
    summary = {"out": str(args.out), "members": len(model.card["ensemble"]), "classes": model.classes,
               "threshold": round(model.threshold, 4), "val_accuracy": model.card.get("val_accuracy"),
               "calibration_false_rejection": model.card.get("calibration_false_rejection"),
               "calibration_non_gestures_rejected": model.card.get("calibration_non_gestures_rejected")}
    emit_json(summary) if args.json else info(f"combined {len(model.card['ensemble'])} networks -> {args.out} "
                                              f"(threshold {model.threshold:.3f})")
    return 0


def _model(path):
    from ..gesture import GestureModel, default_model

    return GestureModel.load(path) if path else default_model()


def cmd_eval(args) -> int:
    from ..gesture import evaluate
    from ..glove import load_folder

    model = _model(args.model)
    res = evaluate(model, load_folder(args.data))
    emit_json(res) if args.json else info(f"accuracy {res['accuracy']:.3f} on {res['n']} gestures, "
                                          f"{res['rejected']} rejected")
    return 0


def cmd_mount(args) -> int:
    from ..gesture import fit_mount
    from ..glove import load_folder

    fitted, res = fit_mount(_model(args.model), load_folder(args.data))
    fitted.save(args.out)
    res["out"] = str(args.out)
    if args.json:
        emit_json(res)
    else:
        how = "as the model's" if res["angle_deg"] == 0 else f"turned {res['angle_deg']:g} deg"
        info(f"glove board sits {how}; your {res['n']} recordings read {res['accuracy_before']:.2f} -> "
             f"{res['accuracy_after']:.2f}; model -> {args.out}")
    return 0


def _next_number(folder: Path, symbol: str) -> int:
    """The first recording number of `symbol` after every one already in `folder` (`s_3.csv` is an S)."""
    from ..glove import label_from_name, recording_number

    return max((recording_number(f) for f in folder.glob("*.csv") if label_from_name(f) == symbol), default=0) + 1


def cmd_record(args) -> int:
    """Prompt for each symbol in turn and save the glove's next gesture as <letter>_<n>.csv."""
    from ..glove import implausible, write_recording
    from ..glovesource import open_glove

    _positive("--times", args.times)
    if not args.idle_timeout > 0:
        raise InputError(f"--idle-timeout must be > 0 s, got {args.idle_timeout:g}")
    symbols = _letters(args.letters)
    model = _model(args.model)  # before the glove: a bad model file changes nothing
    todo = [s for s in symbols for _ in range(args.times)]
    saved, kept = [], []
    with open_glove(args.glove, units=args.units, flex_threshold=args.flex_threshold,
                    idle_timeout_s=args.idle_timeout, warn=info) as glove:
        created = not args.out.exists()
        args.out.mkdir(parents=True, exist_ok=True)  # only once the glove is open: a bad source changes nothing
        gestures = iter(glove.gestures())
        for k, sym in enumerate(todo):
            info(f"draw {sym} ({k + 1} of {len(todo)}): clasp, draw, release")
            rec = next(gestures, None)
            while rec is not None and (why := implausible(rec)):  # no model would read it: ask again
                info(f"  not a gesture ({why}), not saved: draw {sym} again")
                rec = next(gestures, None)
            if rec is None:
                break
            path = args.out / f"{sym}_{_next_number(args.out, sym)}.csv"
            write_recording(path, rec)
            saved.append(str(path))
            kept.append(rec)
            info(f"  saved {path} ({len(rec)} samples, {len(rec) / rec.rate_hz:.2f} s)")
        stats = dict(glove.stats)
    missing = todo[len(saved):]
    read_as = _read_back(model, kept, todo[:len(kept)], args.out) if kept else []
    if args.json:
        emit_json({"recorded": saved, "missing": missing, "garbled_lines": stats.get("garbled", 0),
                   "read_as": read_as})
    if missing:
        garbled = stats.get("garbled", 0)
        why = f" after {garbled} garbled line{'s' * (garbled != 1)}" if garbled else ""
        if created and not saved and not any(args.out.iterdir()):
            args.out.rmdir()  # made for this recording, and nothing came: leave no empty folder behind
        print(f"dronelight gesture record: the glove went silent{why}; {len(missing)} of {len(todo)} not recorded "
              f"({''.join(missing)})", file=sys.stderr)
        return 1
    return 0


def _read_back(model, recs, drawn: list[str], folder: Path) -> list[str]:
    """How the model reads what was just recorded (`-` rejected), said on stderr; when it reads fewer than
    half of them as drawn, the glove may be built otherwise than the paper's: `gesture mount` is named."""
    read = [lab for lab, _ in model.predict(recs)]
    right = sum(r == d for r, d in zip(read, drawn))
    info(f"read back by the model: {' '.join(read)} ({right} of {len(read)} as drawn)")
    if len(read) >= 2 and right < len(read) / 2:
        info(f"  if your glove's board sits otherwise than the paper's (turned, upside down): "
             f"dronelight gesture mount --data {folder} --out my-glove.safetensors, then use --model my-glove.safetensors")
    return read


def cmd_classify(args) -> int:
    from ..glove import load_recording

    model = _model(args.model)
    recs = [load_recording(f) for f in args.files]
    preds = model.predict(recs)
    if args.json:
        emit_json([{"file": str(f), "label": lab, "confidence": round(c, 4)} for f, (lab, c) in zip(args.files, preds)])
    else:
        for lab, _ in preds:
            print(lab)
    return 0
