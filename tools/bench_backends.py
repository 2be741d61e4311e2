#!/usr/bin/env python3
"""Benchmark: fly letters on the sim backend and, through the real cflib and pymavlink, on the loopback
Crazyflie and the loopback ArduPilot vehicle (real time, real UDP sockets on 127.0.0.1). Prints, per flight,
the tracking error while painting, the LED switch timing error against the plan, the trajectory pieces
(Crazyflie) and the wall time.

    .venv/bin/python tools/bench_backends.py [--letters SO] [--wind 0.0] [--height 0.5] [--base 0.5]
"""
from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from painter.drones import flight_metrics  # noqa: E402
from painter.drones.crazyflie import CrazyflieDrone, fit_pieces  # noqa: E402
from painter.drones.loopback_crazyflie import LoopbackCrazyflie  # noqa: E402
from painter.drones.loopback_mavlink import LoopbackMavlink  # noqa: E402
from painter.drones.mavlink import MavlinkDrone  # noqa: E402
from painter.drones.sim import SimDrone  # noqa: E402
from painter.plan import plan_text  # noqa: E402


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _led_timing_error(plan, log) -> float:
    def switches(t, on):
        return t[1:][np.diff(on.astype(int)) != 0]
    a, b = switches(plan.t, plan.led_on), switches(log.t - log.plan_start_s, log.led_on)
    return float(np.max(np.abs(a - b))) if len(a) == len(b) and len(a) else float("nan")


def fly(backend: str, plan, wind: float):
    x, y, _ = plan.xyz[0]
    port = _free_port()
    if backend == "sim":
        return SimDrone(wind_mps=wind).fly(plan)
    if backend == "crazyflie":
        vehicle = LoopbackCrazyflie(port=port, start=(x, y, 0), wind_mps=wind).start()
        drone = CrazyflieDrone(f"udp://127.0.0.1:{port}", cache_dir="/tmp/dronelight-bench-cflib")
    else:
        vehicle = LoopbackMavlink(port=port, autopilot="ardupilot", start=(x, y, 0), wind_mps=wind).start()
        drone = MavlinkDrone(f"udp:127.0.0.1:{port}")
    try:
        with drone:
            return drone.fly(plan)
    finally:
        vehicle.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--letters", default="SO")
    ap.add_argument("--wind", type=float, default=0.0)
    ap.add_argument("--height", type=float, default=0.5)
    ap.add_argument("--base", type=float, default=0.5)
    args = ap.parse_args()
    print(f"{'backend':10} {'letter':6} {'plan_s':>6} {'rms_cm':>7} {'max_cm':>7} {'led_ms':>7} {'pieces':>6} "
          f"{'wall_s':>7}")
    for letter in args.letters:
        plan = plan_text(letter, height=args.height, base=args.base)
        for backend in ("sim", "crazyflie", "mavlink"):
            t0 = time.monotonic()
            log = fly(backend, plan, args.wind)
            wall = time.monotonic() - t0
            m = flight_metrics(plan, log)
            pieces = len(fit_pieces(plan)) if backend == "crazyflie" else "-"
            print(f"{backend:10} {letter:6} {plan.duration_s:6.2f} {m['rms_error_m'] * 100:7.2f} "
                  f"{m['max_error_m'] * 100:7.2f} {_led_timing_error(plan, log) * 1000:7.0f} {pieces!s:>6} "
                  f"{wall:7.1f}", flush=True)


if __name__ == "__main__":
    main()
