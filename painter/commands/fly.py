"""`dronelight fly`: fly a plan on a backend and log what was flown."""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from . import emit_json, info


def register(sub) -> None:
    p = sub.add_parser("fly", help="fly a plan on a drone backend and log what was flown")
    p.add_argument("--plan", required=True, type=Path, help="plan JSON (from `dronelight plan`)")
    p.add_argument("--backend", default="sim", choices=["sim"], help="which drone flies it")
    p.add_argument("--log", required=True, type=Path, help="output flight log JSON")
    p.add_argument("--wind", type=float, default=0.0, help="gust strength m/s (sim)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_fly)

def cmd_fly(args) -> int:
    from ..drones import flight_metrics
    from ..drones.sim import SimDrone
    from ..plan import FlightPlan

    if args.wind < 0:
        raise InputError("--wind must be >= 0")
    plan = FlightPlan.load(args.plan)
    log = SimDrone(wind_mps=args.wind, seed=args.seed).fly(plan)
    log.save(args.log)
    m = flight_metrics(plan, log)
    if args.json:
        emit_json(m)
    else:
        info(f"flew {plan.text!r} on {log.backend}: {m['duration_s']} s, RMS error {m['rms_error_m'] * 100:.1f} cm")
    return 0
