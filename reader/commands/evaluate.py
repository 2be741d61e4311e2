"""`dronelight evaluate`: the round trip from glove gesture to alarm, every stage measured."""
from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

from painter.commands import emit_json, info
from painter.errors import InputError
from painter.executor import SPEC_HELP, parse_spec


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="run seeded round trips (gesture -> paint -> film -> read -> alarm)")
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--letters", default="ALL", help="symbols to gesture: e.g. SKOLJ, or ALL")
    p.add_argument("--gestures", default="synthetic", help="'synthetic' (unseen simulated users) or a folder of recordings")
    p.add_argument("--conditions", type=Path, help="conditions JSON (see datasets/conditions/)")
    p.add_argument("--negatives", type=int, default=0, help="trials with distractors and no painting")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes (local) or CPUs of the local Ray cluster (ray)")
    p.add_argument("--executor", default="local", help=SPEC_HELP)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--report", type=Path, help="write a Markdown report with pictures here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_evaluate)


def cmd_evaluate(args) -> int:
    from ..conditions import Conditions
    from ..report import write_report
    from ..roundtrip import PICTURES, evaluate

    if args.workers < 1:
        raise InputError("--workers must be >= 1")
    parse_spec(args.executor)  # refuse a bad --executor before loading anything
    cond = Conditions.load(args.conditions) if args.conditions else Conditions()
    res = evaluate(args.trials, args.letters, args.gestures, cond, args.negatives, args.workers, args.seed,
                   keep_images=args.report is not None, executor=args.executor)
    s = res["summary"]
    if args.report:
        cmd = "dronelight " + shlex.join(sys.argv[1:])
        write_report(args.report, s, res["results"], cmd)
        (args.report / "results.json").write_text(json.dumps(
            {"summary": s, "results": [{k: v for k, v in r.items() if k not in PICTURES} for r in res["results"]]},
            indent=1))
    if args.json:
        emit_json(s)
    else:
        info(f"{s['trials']} trials: gesture {s['gesture_accuracy']}, read {s['read_accuracy']}, "
             f"round trip {s['roundtrip_accuracy']}; {s['false_alarms']} false alarms in {s['negative_trials']}; "
             f"{s['tasks_run']} tasks ran, {s['tasks_failed']} failed")
    if s["tasks_failed"] and s["tasks_failed"] >= s["tasks_run"]:
        print(f"dronelight evaluate: every one of the {s['tasks_failed']} tasks failed (see the lines above)",
              file=sys.stderr)
        return 1
    return 0
