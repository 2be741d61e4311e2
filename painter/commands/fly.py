"""`dronelight fly`: fly a plan on a backend (sim, a Crazyflie through cflib, a MAVLink autopilot through
pymavlink) and log what was flown."""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from . import emit_json, info, parse_floats

BACKENDS = ("sim", "crazyflie", "mavlink")


def add_backend_args(p) -> None:
    """The options that choose and reach a drone; shared by `fly` and `paint`."""
    p.add_argument("--backend", default="sim", choices=BACKENDS, help="which drone flies it")
    p.add_argument("--uri", default=None,
                   help="Crazyflie URI (default radio://0/80/2M/E7E7E7E7E7; offline udp://127.0.0.1:19850)")
    p.add_argument("--connect", default=None, help="MAVLink connection string (default udp:127.0.0.1:14550)")
    p.add_argument("--led", default="relay:0",
                   help="MAVLink LED output: relay:N (DO_SET_RELAY) or servo:N[:OFF_PWM:ON_PWM] (DO_SET_SERVO)")
    p.add_argument("--wind", type=float, default=0.0, help="gust strength m/s (sim)")
    p.add_argument("--seed", type=int, default=0)


MAX_WIND_MPS = 15.0


def site_volume(spec: str | None) -> dict:
    """The geofence `--volume` names, or the planner's default flight volume."""
    from ..plan import DEFAULT_VOLUME, check_volume

    if spec is None:
        return DEFAULT_VOLUME
    v = parse_floats(spec, 6, "--volume")
    return check_volume({"min": list(v[:3]), "max": list(v[3:])}, "--volume", "the volume")


def make_drone(args):
    """The drone the options name: a `SimDrone`, or a real backend (a context manager keeping the contract)."""
    if not 0 <= args.wind <= MAX_WIND_MPS:
        raise InputError(f"--wind must be in 0..{MAX_WIND_MPS:g} m/s (a Crazyflie cannot hold a letter in more), "
                         f"got {args.wind:g}")
    if args.backend == "sim":
        if args.uri or args.connect:
            raise InputError("--uri and --connect are for --backend crazyflie / mavlink")
        from ..drones.sim import SimDrone
        return SimDrone(wind_mps=args.wind, seed=args.seed)
    if args.backend == "crazyflie":
        if args.connect:
            raise InputError("--connect is for --backend mavlink; a Crazyflie takes --uri")
        from ..drones.crazyflie import DEFAULT_URI, CrazyflieDrone
        uri = args.uri or DEFAULT_URI
        if not uri.startswith(("radio://", "udp://", "usb://", "serial://", "tcp://")):
            raise InputError(f"--uri {uri!r} is not a cflib URI (radio://..., udp://host:port, usb://0)")
        return CrazyflieDrone(uri)
    if args.uri:
        raise InputError("--uri is for --backend crazyflie; a MAVLink autopilot takes --connect")
    from ..drones.mavlink import DEFAULT_CONNECT, MavlinkDrone, parse_led
    return MavlinkDrone(args.connect or DEFAULT_CONNECT, led=parse_led(args.led))


def fly_with(drone, plan):
    """Fly one plan on a drone from `make_drone`; real backends are connected, flown and closed."""
    if hasattr(drone, "connect"):
        if drone.on_phase is None:
            drone.on_phase = lambda what: info(f"{drone.name}: {what}")
        with drone:
            log = drone.fly(plan)
        return log, bool(drone.link_lost)
    return drone.fly(plan), False


def register(sub) -> None:
    p = sub.add_parser("fly", help="fly a plan on a drone backend and log what was flown")
    p.add_argument("--plan", required=True, type=Path, help="plan JSON (from `dronelight plan`)")
    p.add_argument("--log", required=True, type=Path, help="output flight log JSON")
    p.add_argument("--volume", default=None,
                   help="this site's flight volume (geofence) XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX in metres: a plan "
                        "with any point outside is refused, whatever volume it declares (default the planner's 5 m box)")
    add_backend_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_fly)


def cmd_fly(args) -> int:
    from ..drones import flight_metrics
    from ..plan import FlightPlan, check_geofence

    plan = FlightPlan.load(args.plan)
    # the plan's own limits say where it was planned to stay; the geofence of the site is the flyer's
    check_geofence(plan, site_volume(args.volume), str(args.plan), "this site's")
    drone = make_drone(args)
    log, lost = fly_with(drone, plan)
    log.save(args.log)
    m = flight_metrics(plan, log)
    if args.json:
        emit_json({**m, "aborted": log.aborted} if log.aborted else m)
    else:
        info(f"flew {plan.text!r} on {log.backend}: {m['duration_s']} s, RMS error {m['rms_error_m'] * 100:.1f} cm, "
             f"LED switched {m['led_switches']} times")
    if lost:
        info(f"the link to the {log.backend} was lost mid-flight; the log keeps what was received")
        return 1
    if log.aborted:  # e.g. low battery: landed before the plan's end
        info(f"{log.backend}: {log.aborted}; the log keeps what was flown")
        return 1
    return 0
