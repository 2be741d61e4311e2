"""`dronelight sitl crazyflie|mavlink`: serve a loopback vehicle on 127.0.0.1 for the real client libraries.

`crazyflie` listens for cflib on udp://127.0.0.1:PORT (default 19850); `mavlink` sends to the ground
station at udp:127.0.0.1:PORT (default 14550, where `dronelight fly --backend mavlink` listens), the way
ArduPilot and PX4 SITL do. Runs until Ctrl-C or `--duration` seconds.
"""
from __future__ import annotations

import time

from ..errors import InputError
from . import emit_json, info, parse_floats

DEFAULT_PORTS = {"crazyflie": 19850, "mavlink": 14550}


def register(sub) -> None:
    p = sub.add_parser("sitl", help="serve a loopback Crazyflie (CRTP/UDP) or MAVLink vehicle on 127.0.0.1")
    p.add_argument("vehicle", choices=sorted(DEFAULT_PORTS), help="which vehicle to serve")
    p.add_argument("--port", type=int, default=None, help="UDP port (crazyflie 19850, mavlink 14550)")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], default="ardupilot", help="mavlink flavour")
    p.add_argument("--start", default="0,0,0", help="where it stands, world x,y,z in metres")
    p.add_argument("--wind", type=float, default=0.0, help="gust strength m/s")
    p.add_argument("--battery-drain", type=float, default=0.0, metavar="V_PER_S",
                   help="battery volts lost per second while the motors run (0: a battery that lasts), "
                        "to try the low-battery landing")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    p.add_argument("--json", action="store_true", help="on exit, print what the vehicle did as one JSON line")
    p.set_defaults(func=cmd_sitl)


def cmd_sitl(args) -> int:
    port = DEFAULT_PORTS[args.vehicle] if args.port is None else args.port
    if not (0 if args.vehicle == "crazyflie" else 1) <= port <= 65535:
        raise InputError(f"--port {port} is not a UDP port (1..65535; 0 picks a free one for crazyflie)")
    if args.wind < 0:
        raise InputError("--wind must be >= 0")
    if not args.battery_drain >= 0:
        raise InputError("--battery-drain must be >= 0 volts per second")
    if args.duration is not None and args.duration <= 0:
        raise InputError("--duration must be > 0")
    start = parse_floats(args.start, 3, "--start")
    if start[2] < 0:
        raise InputError(f"--start: the vehicle stands on or above the ground (z >= 0), got z = {start[2]:g}")
    if args.vehicle == "crazyflie":
        from ..drones.loopback_crazyflie import LoopbackCrazyflie
        try:
            vehicle = LoopbackCrazyflie(port=port, start=start, wind_mps=args.wind, seed=args.seed,
                                        drain_v_per_s=args.battery_drain)
        except OSError as e:
            raise InputError(f"--port {port}: cannot listen on 127.0.0.1: {e.strerror or e}") from None
        where = f"cflib URI udp://127.0.0.1:{vehicle.port}"
    else:
        from ..drones.loopback_mavlink import LoopbackMavlink
        vehicle = LoopbackMavlink(port=port, autopilot=args.autopilot, start=start, wind_mps=args.wind,
                                  seed=args.seed, drain_v_per_s=args.battery_drain)
        where = f"{args.autopilot} vehicle sending to udp:127.0.0.1:{port}"
    vehicle.start()
    info(f"loopback {args.vehicle}: {where} (Ctrl-C stops)")
    end = None if args.duration is None else time.monotonic() + args.duration
    try:
        while end is None or time.monotonic() < end:
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        vehicle.stop()
    if args.json:
        emit_json({"vehicle": args.vehicle, "port": port, "seconds": round(vehicle.now, 3),
                   "events": [e for _, e in vehicle.events], "position": [round(float(v), 4) for v in vehicle.position]})
    return 0
