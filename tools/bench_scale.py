"""Benchmark the executor switch: the same round-trip evaluation on 1 and 2 workers, local and on Ray.

    .venv/bin/python tools/bench_scale.py [--trials 200] [--conditions datasets/conditions/default.json]
                                          [--executors local,ray] [--repeats 1] [--json]

For each executor and worker count: the start-up (processes or cluster, models loaded in every worker by
a warm-up of 2 trials per worker), then the timed evaluation of `--trials` trials (seed 0, every symbol in
turn). It prints the speed-up of 2 workers over 1 on each executor          target >= 1.7x on both
and Ray's overhead per task: the time per no-op task on the 2-CPU cluster, and the extra seconds per
trial of Ray over the local pool with one worker. It checks that every run gave identical results.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from painter.executor import Executor  # noqa: E402
from reader.conditions import Conditions  # noqa: E402
from reader.roundtrip import evaluate  # noqa: E402

TARGET = 1.7


def noop(spec: dict) -> int:
    """A task that does nothing: what is left of its time is the executor's overhead."""
    return spec["index"]


def _run(spec: str, workers: int, trials: int, cond: Conditions, noops: int, repeats: int) -> dict:
    t0 = time.perf_counter()
    with Executor(spec, workers=workers) as ex:
        evaluate(trials=2 * workers, conditions=cond, seed=1, executor=ex)  # start workers, load models
        startup = time.perf_counter() - t0
        run_s = noop_s = float("inf")
        for _ in range(repeats):  # the fastest repeat: the least disturbed by other load on the machine
            t1 = time.perf_counter()
            res = evaluate(trials=trials, conditions=cond, seed=0, executor=ex)
            t2 = time.perf_counter()
            ex.map(noop, [{"index": i} for i in range(noops)], desc="no-op tasks")
            run_s, noop_s = min(run_s, t2 - t1), min(noop_s, time.perf_counter() - t2)
        workers = ex.workers
    return {"executor": spec, "workers": workers, "startup_s": round(startup, 2), "run_s": round(run_s, 2),
            "trials_per_s": round(trials / run_s, 3), "noop_ms": round(1000 * noop_s / max(1, noops), 3),
            "tasks_failed": res["summary"]["tasks_failed"], "_results": res["results"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--conditions", type=Path, default=ROOT / "datasets" / "conditions" / "default.json")
    ap.add_argument("--executors", default="local,ray", help="comma-separated: local, ray, ray://HOST:PORT")
    ap.add_argument("--noops", type=int, default=200, help="no-op tasks for the per-task overhead")
    ap.add_argument("--repeats", type=int, default=1, help="timed runs per configuration; the fastest counts")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    cond = Conditions.load(args.conditions)
    runs = [_run(spec, w, args.trials, cond, args.noops, max(1, args.repeats)) for spec in args.executors.split(",") for w in (1, 2)]
    identical = all(r["_results"] == runs[0]["_results"] for r in runs)
    by = {(r["executor"], w): r for r, w in zip(runs, [1, 2] * len(runs))}
    out = {"trials": args.trials, "conditions": str(args.conditions), "identical_results": identical,
           "runs": [{k: v for k, v in r.items() if k != "_results"} for r in runs], "speedup": {}}
    for spec in args.executors.split(","):
        out["speedup"][spec] = round(by[spec, 1]["run_s"] / by[spec, 2]["run_s"], 3)
    if "local" in out["speedup"] and "ray" in out["speedup"]:
        out["ray_overhead_s_per_trial"] = round((by["ray", 1]["run_s"] - by["local", 1]["run_s"]) / args.trials, 4)
        out["ray_noop_ms_per_task"] = by["ray", 2]["noop_ms"]
        out["local_noop_ms_per_task"] = by["local", 2]["noop_ms"]
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{args.trials} trials, conditions {args.conditions}")
    print(f"{'executor':>24} {'workers':>7} {'startup s':>9} {'run s':>8} {'trials/s':>8} {'no-op ms':>8}")
    for r in out["runs"]:
        print(f"{r['executor']:>24} {r['workers']:>7} {r['startup_s']:>9} {r['run_s']:>8} {r['trials_per_s']:>8} "
              f"{r['noop_ms']:>8}")
    for spec, s in out["speedup"].items():
        print(f"speed-up of 2 workers over 1 on {spec}: {s:.2f}x  (target >= {TARGET}x: "
              f"{'met' if s >= TARGET else 'NOT met'})")
    if "ray_overhead_s_per_trial" in out:
        print(f"Ray overhead per task: {out['ray_noop_ms_per_task']} ms per no-op task on 2 CPUs (local pool "
              f"{out['local_noop_ms_per_task']} ms); {out['ray_overhead_s_per_trial']:+.4f} s per trial vs the "
              "local executor, 1 worker")
    print(f"identical results on every executor and worker count: {'yes' if identical else 'NO'}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
