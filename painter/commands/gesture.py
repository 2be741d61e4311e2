"""`dronelight gesture ...`: train, evaluate and apply gesture models."""
from __future__ import annotations

import shlex
import sys
from pathlib import Path

from .. import glyphs as G
from ..errors import InputError
from . import emit_json, info


def _letters(text: str) -> list[str]:
    if text.upper() == "ALL":
        return list(G.SYMBOLS)
    out = list(text.upper())
    for ch in out:
        if ch not in G.LETTERS and ch not in G.DIGITS:
            raise InputError(f"--letters: {ch!r} is not a letter or digit (or use ALL)")
    return out


def register(sub) -> None:
    g = sub.add_parser("gesture", help="glove gesture recognition: train, eval, classify")
    gs = g.add_subparsers(dest="gesture_command", required=True)

    p = gs.add_parser("train", help="train a gesture model on real folders and/or simulated users")
    p.add_argument("--out", required=True, type=Path, help="model path (.skops); a JSON card is written beside it")
    p.add_argument("--data", action="append", type=Path, default=[], help="folder of recordings (repeatable)")
    p.add_argument("--synthetic-users", type=int, default=0, help="simulated users to add")
    p.add_argument("--per-user", type=int, default=3, help="recordings per symbol per simulated user")
    p.add_argument("--letters", default="SKOLJ", help="symbols: letters/digits, or ALL")
    p.add_argument("--model", default="rf", choices=["rf"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_train)

    p = gs.add_parser("classify", help="print one label per recording file ('-' when rejected)")
    p.add_argument("--model", type=Path, default=None, help="model (default: the shipped one)")
    p.add_argument("files", nargs="+", type=Path)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_classify)


def cmd_train(args) -> int:
    from ..glove import load_folder
    from ..glovesim import synthetic_dataset
    from ..gesture import train_rf

    if args.synthetic_users < 0 or args.per_user < 1:
        raise InputError("--synthetic-users must be >= 0 and --per-user >= 1")
    letters = _letters(args.letters)
    recs = []
    for d in args.data:
        recs += [r for r in load_folder(d) if r.label in letters]
    recs += synthetic_dataset(letters, args.synthetic_users, args.per_user, seed=args.seed)
    if len({r.label for r in recs}) < 2:
        raise InputError("need recordings of at least two symbols: give --data and/or --synthetic-users")
    card = {"data": {"folders": [str(d) for d in args.data], "synthetic_users": args.synthetic_users,
                     "per_user": args.per_user, "letters": "".join(letters) if len(letters) < 36 else "ALL"},
            "seed": args.seed, "command": "dronelight " + shlex.join(sys.argv[1:])}
    model = train_rf(recs, seed=args.seed, card=card)
    model.save(args.out)
    summary = {"out": str(args.out), "n_train": len(recs), "classes": model.classes,
               "threshold": round(model.threshold, 4)}
    emit_json(summary) if args.json else info(f"trained on {len(recs)} gestures -> {args.out}")
    return 0


def cmd_classify(args) -> int:
    from ..glove import load_recording
    from ..gesture import GestureModel, default_model

    model = GestureModel.load(args.model) if args.model else default_model()
    recs = [load_recording(f) for f in args.files]
    preds = model.predict(recs)
    if args.json:
        emit_json([{"file": str(f), "label": lab, "confidence": round(c, 4)} for f, (lab, c) in zip(args.files, preds)])
    else:
        for lab, _ in preds:
            print(lab)
    return 0
