"""A Crazyflie 2.x with an LED ring deck, flown through cflib.

The plan goes up as a polynomial trajectory (7th-order pieces, `Poly4D`) into the trajectory memory and
is flown by the onboard high-level commander (define, then start the trajectory); the LED ring's
solid-colour effect is switched through its parameters at the stroke boundaries; the estimated position
comes back through a log block, and the battery (pm.vbat, pm.state) through another: in flight, a
voltage below the firmware's own pm.lowVoltage (3.2 V by default) for `low_battery_s`, or pm.state
lowPower, stops the plan and lands (see `painter.drones.base`). Offline, `udp://127.0.0.1:19850` reaches
`dronelight sitl crazyflie`.
"""
from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import numpy as np

from ..plan import FlightPlan
from . import FlightLog
from .base import Drone, DroneError, Preflight, led_events, log_from_telemetry

DEFAULT_URI = "radio://0/80/2M/E7E7E7E7E7"
OFFLINE_URI = "udp://127.0.0.1:19850"
TRAJECTORY_ID = 1
EFFECT_OFF, EFFECT_SOLID = 0, 7
PM_LOW_POWER = 3  # pm.state: 0 battery, 1 charging, 2 charged, 3 lowPower, 4 shutDown
FIT_TOLERANCE_M = 0.002
logging.getLogger("cflib").addHandler(logging.NullHandler())  # cflib's warnings are not our stderr lines
TRAJ_MEM_BYTES, PIECE_BYTES = 4096, 132  # the firmware's trajectory memory; one Poly4D piece


def _hermite7(t0: float, t1: float, end0: np.ndarray, end1: np.ndarray) -> np.ndarray:
    """Ascending coefficients (8,) of the degree-7 polynomial on [0, t1 - t0] matching position, velocity,
    acceleration and jerk (end0, end1: (4,)) at both ends."""
    T = t1 - t0
    rows = []
    for tau in (0.0, T):
        for d in range(4):
            row = np.zeros(8)
            for k in range(d, 8):
                row[k] = np.prod(np.arange(k - d + 1, k + 1)) * tau ** (k - d)
            rows.append(row)
    return np.linalg.solve(np.array(rows), np.concatenate([end0, end1]))


def fit_pieces(plan: FlightPlan, max_pieces: int = TRAJ_MEM_BYTES // PIECE_BYTES) -> list[tuple]:
    """The plan as (duration, cx[8], cy[8], cz[8], cyaw[8]) polynomial pieces that fit `max_pieces`: the
    planner's export where it fits, else our own fit with the tolerance relaxed (2, 4, 8 mm) until it fits."""
    try:
        from ..export import crazyflie_pieces
        pieces = [(float(d), *(np.asarray(c, float) for c in cs)) for d, *cs in crazyflie_pieces(plan)]
        if len(pieces) <= max_pieces:
            return pieces
    except ImportError:
        pass
    for tol in (FIT_TOLERANCE_M, 2 * FIT_TOLERANCE_M, 4 * FIT_TOLERANCE_M):
        pieces = _fit(plan, tol)
        if len(pieces) <= max_pieces:
            break
    return pieces


def _fit(plan: FlightPlan, tolerance_m: float) -> list[tuple]:
    """Degree-7 Hermite pieces between LED switches, halved until every plan sample is within
    `tolerance_m` of its piece."""
    t, p = plan.t, plan.xyz
    derivs = [p]
    for _ in range(3):
        derivs.append(np.gradient(derivs[-1], t, axis=0))
    ends = np.stack(derivs, axis=1)  # (M, 4, 3)
    ends[[0, -1], 1:] = 0.0  # the plan starts and ends at rest
    breaks = sorted({0, len(t) - 1, *(np.flatnonzero(np.any(np.diff(plan.rgb, axis=0) != 0, axis=1)) + 1)})

    def fit(i, j):
        coeffs = np.stack([_hermite7(t[i], t[j], ends[i, :, k], ends[j, :, k]) for k in range(3)])
        tau = t[i:j + 1] - t[i]
        got = np.stack([np.polyval(c[::-1], tau) for c in coeffs], axis=1)
        err = float(np.max(np.linalg.norm(got - p[i:j + 1], axis=1)))
        if err > tolerance_m and j - i >= 8:
            m = (i + j) // 2
            return fit(i, m) + fit(m, j)
        return [(float(t[j] - t[i]), coeffs[0], coeffs[1], coeffs[2], np.zeros(8))]

    pieces = []
    for i, j in zip(breaks[:-1], breaks[1:]):
        if j > i:
            pieces += fit(i, j)
    return pieces


class CrazyflieDrone(Drone):
    """The Crazyflie backend of the drone contract (see `painter.drones.base.Drone`)."""

    name = "crazyflie"

    def __init__(self, uri: str = DEFAULT_URI, cache_dir=None, connect_timeout_s: float = 10.0,
                 link_timeout_s: float = 0.5, log_period_ms: int = 10, min_battery_v: float = 3.5,
                 land_battery_v: float | None = None, low_battery_s: float = 1.0):
        super().__init__()
        self.uri = uri
        self.cache_dir = Path(cache_dir) if cache_dir else Path.home() / ".cache" / "dronelight" / "cflib"
        self.connect_timeout_s = float(connect_timeout_s)
        self.link_timeout_s = float(link_timeout_s)
        self.log_period_ms = int(log_period_ms)
        self.min_battery_v = float(min_battery_v)
        self._land_battery_v = land_battery_v  # None: the firmware's pm.lowVoltage, read on connect
        self.low_battery_s = float(low_battery_s)
        self.cf = None
        self._lock = threading.Lock()
        self._pose: list[tuple[float, float, float, float]] = []
        self._health: dict = {}
        self._led: list[tuple[float, tuple]] = [(0.0, (0.0, 0.0, 0.0))]
        self._ring = {"effect": None, "solidRed": 0, "solidGreen": 0, "solidBlue": 0}
        self._effect_writes = self._effect_acks = 0  # ring.effect writes sent, and confirmations seen
        self._last_rx = (None, 0.0)  # (vehicle time s, wall time) of the newest log sample
        self._log_from = -np.inf
        self._ms_wrap = 0
        self._last_ms = -1

    # --- link ----------------------------------------------------------------------------------
    def connect(self) -> None:
        import cflib.crtp
        from cflib.crazyflie import Crazyflie

        cflib.crtp.init_drivers()
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        self.cf = Crazyflie(rw_cache=str(self.cache_dir))
        connected, params, failed = threading.Event(), threading.Event(), []
        self.cf.connected.add_callback(lambda uri: connected.set())
        self.cf.fully_connected.add_callback(lambda uri: params.set())
        self.cf.connection_failed.add_callback(lambda uri, msg: (failed.append(msg), connected.set()))
        self.cf.connection_lost.add_callback(self._on_lost)
        self.cf.open_link(self.uri)
        if not connected.wait(self.connect_timeout_s) or failed:
            why = failed[0].splitlines()[0] if failed else f"no answer in {self.connect_timeout_s:.0f} s"
            self.close()
            raise DroneError(f"crazyflie at {self.uri}: cannot connect: {why}")
        if not params.wait(self.connect_timeout_s):
            self.close()
            raise DroneError(f"crazyflie at {self.uri}: parameter values did not arrive")
        self.land_battery_v = float(self._land_battery_v) if self._land_battery_v is not None else self._low_voltage()
        self._start_logs()
        self.cf.param.add_update_callback(group="ring", cb=self._on_ring)
        self._set("commander.enHighLevel", 1)
        self._ring_off(timeout_s=2.0)
        with self._lock:  # the LED timeline starts dark, once the ring is confirmed off
            self._led = [(0.0, (0.0, 0.0, 0.0))]

    def _low_voltage(self) -> float:
        """The firmware's low-battery threshold (pm.lowVoltage), or 3.2 V where the firmware has none."""
        try:
            return float(self.cf.param.get_value("pm.lowVoltage"))
        except (KeyError, ValueError, TypeError, AttributeError):
            return 3.2

    def _on_lost(self, uri, msg) -> None:
        self.link_lost = True

    def _set(self, name: str, value) -> None:
        try:
            self.cf.param.set_value(name, str(value))
        except KeyError:
            raise DroneError(f"crazyflie at {self.uri}: firmware has no parameter {name} (is the deck fitted?)")
        if name == "ring.effect":
            with self._lock:
                self._effect_writes += 1

    def _ring_off(self, timeout_s: float) -> bool:
        """Switch the ring off and wait until the firmware has confirmed every ring.effect write so far.

        cflib queues parameter writes behind each other while commander packets go out at once, so
        without this wait a land command can overtake the LED-off (or a late LED-on) and paint the descent."""
        self._set("ring.effect", EFFECT_OFF)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                done = self._effect_acks >= self._effect_writes and self._ring["effect"] == EFFECT_OFF
            if done:
                return True
            time.sleep(0.005)
        return False

    def _vehicle_time(self, ms: int) -> float:
        if ms < self._last_ms:
            self._ms_wrap += 1 << 24
        self._last_ms = ms
        return (ms + self._ms_wrap) / 1000.0

    def _start_logs(self) -> None:
        from cflib.crazyflie.log import LogConfig

        pose = LogConfig("pose", period_in_ms=self.log_period_ms)
        for axis in "xyz":
            pose.add_variable(f"stateEstimate.{axis}", "float")
        health = LogConfig("health", period_in_ms=100)
        for var in ("pm.vbat", "kalman.varPX", "kalman.varPY", "kalman.varPZ"):
            health.add_variable(var, "float")
        health.add_variable("pm.state", "int8_t")

        def on_pose(ts, data, conf):
            t = self._vehicle_time(ts)
            with self._lock:
                if not self._pose or t > self._pose[-1][0]:
                    self._pose.append((t, data["stateEstimate.x"], data["stateEstimate.y"], data["stateEstimate.z"]))
                self._last_rx = (t, time.monotonic())

        def on_health(ts, data, conf):
            with self._lock:
                self._health = dict(data)
            low_power = data.get("pm.state") == PM_LOW_POWER
            self._watch_battery(float(data["pm.vbat"]), "the firmware reports lowPower" if low_power else "")

        for conf, cb in ((pose, on_pose), (health, on_health)):
            try:
                self.cf.log.add_config(conf)
            except (KeyError, AttributeError) as e:
                raise DroneError(f"crazyflie at {self.uri}: cannot log {conf.name}: {e}") from None
            conf.data_received_cb.add_callback(cb)
            conf.start()

    def _now_vehicle(self) -> float:
        """The vehicle clock now, from the newest log sample and the wall time since it arrived."""
        with self._lock:
            t, wall = self._last_rx
        return (t if t is not None else 0.0) + (time.monotonic() - wall if t is not None else 0.0)

    def _on_ring(self, name: str, value: str) -> None:
        self._ring[name.split(".")[1]] = int(float(value))
        if name == "ring.effect":
            with self._lock:
                self._effect_acks += 1
        r = self._ring
        rgb = (0.0, 0.0, 0.0)
        if r["effect"] == EFFECT_SOLID:
            rgb = (r["solidRed"] / 255, r["solidGreen"] / 255, r["solidBlue"] / 255)
        elif r["effect"] not in (EFFECT_OFF, None):
            rgb = (0.5, 0.5, 0.5)
        now = self._now_vehicle()
        with self._lock:
            if rgb != self._led[-1][1]:
                self._led.append((now, rgb))

    def _wait(self, seconds: float) -> bool:
        """Sleep while watching the telemetry; False (and `link_lost`) if it stops for `link_timeout_s`."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if self._silent():
                self.link_lost = True
            if self._stop_for():
                return False
            time.sleep(0.01)
        return True

    def _silent(self) -> bool:
        with self._lock:
            t, wall = self._last_rx
        return t is not None and time.monotonic() - wall > self.link_timeout_s

    # --- the contract --------------------------------------------------------------------------
    def preflight(self) -> Preflight:
        end, h, var = time.monotonic() + 3.0, {}, np.inf
        while time.monotonic() < end:  # give the estimator a moment to converge
            with self._lock:
                h = dict(self._health)
            var = max(h["kalman.varPX"], h["kalman.varPY"], h["kalman.varPZ"]) if h else np.inf
            if var < 1e-3:
                break
            time.sleep(0.02)
        if not h:
            raise DroneError(f"crazyflie at {self.uri}: no battery or estimator telemetry")
        sup = self.cf.supervisor
        bits = sup.read_bitfield()
        return Preflight(battery_v=float(h["pm.vbat"]), estimator_ok=var < 1e-3,
                         armed=bool(bits & 2), armable=bool(bits & 1))

    def _arm(self) -> None:
        sup = self.cf.supervisor
        if sup.read_bitfield() & 2:
            return
        sup.send_arming_request(True)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            time.sleep(0.05)
            if sup.read_bitfield() & 2:
                return
        raise DroneError(f"crazyflie at {self.uri}: the supervisor would not arm")

    def takeoff(self, position, duration_s: float) -> None:
        self._log_from = self._now_vehicle() - 0.1  # the log starts with the take-off
        self._arm()
        x, y, z = (float(v) for v in position)
        hl = self.cf.high_level_commander
        self.flying = True
        hl.takeoff(z, duration_s)
        if not self._wait(duration_s + 0.3):
            return
        with self._lock:
            here = np.array(self._pose[-1][1:]) if self._pose else np.zeros(3)
        dist = float(np.linalg.norm(here[:2] - [x, y]))
        if dist > 0.01:
            move = max(1.0, dist / self.takeoff_speed_mps)
            hl.go_to(x, y, z, 0.0, move)
            self._wait(move + 0.3)

    def upload(self, plan: FlightPlan) -> int:
        """Write the plan into the trajectory memory and define it; returns the number of pieces."""
        from cflib.crazyflie.mem import MemoryElement, Poly4D

        mems = self.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not mems:
            raise DroneError(f"crazyflie at {self.uri}: firmware has no trajectory memory")
        mem = mems[0]
        pieces = fit_pieces(plan, mem.size // PIECE_BYTES)
        need = PIECE_BYTES * len(pieces)
        if need > mem.size:
            raise DroneError(f"crazyflie at {self.uri}: the plan needs {len(pieces)} trajectory pieces "
                             f"({need} bytes), the trajectory memory holds {mem.size} bytes")
        mem.trajectory = [Poly4D(d, Poly4D.Poly(list(cx)), Poly4D.Poly(list(cy)), Poly4D.Poly(list(cz)),
                                 Poly4D.Poly(list(cyaw))) for d, cx, cy, cz, cyaw in pieces]
        done, result = threading.Event(), []
        mem.write_data(lambda m, a: (result.append(True), done.set()),
                       write_failed_cb=lambda m, a: (result.append(False), done.set()))
        if not done.wait(10.0) or not result[0]:
            raise DroneError(f"crazyflie at {self.uri}: trajectory upload failed")
        self.cf.high_level_commander.define_trajectory(TRAJECTORY_ID, 0, len(pieces))
        return len(pieces)

    def fly_plan(self, plan: FlightPlan) -> float:
        if self._stop_for():  # the take-off was cut short
            return self._now_vehicle()
        self.upload(plan)
        events = led_events(plan)
        on = [rgb for _, rgb in events if max(rgb) > 0]
        colour = on[0] if on else (1.0, 1.0, 1.0)
        for c, v in zip(("Red", "Green", "Blue"), colour):
            self._set(f"ring.solid{c}", int(round(v * 255)))
        hl = self.cf.high_level_commander
        hl.start_trajectory(TRAJECTORY_ID, 1.0, relative_position=False)
        t_wall, plan_start = time.monotonic(), self._now_vehicle()
        for te, rgb in events:
            if not self._wait(t_wall + (te - plan.t[0]) - time.monotonic()):
                break
            if max(rgb) > 0:
                if rgb != colour:
                    for c, v in zip(("Red", "Green", "Blue"), rgb):
                        self._set(f"ring.solid{c}", int(round(v * 255)))
                    colour = rgb
                self._set("ring.effect", EFFECT_SOLID)
            else:
                self._set("ring.effect", EFFECT_OFF)
        if not self._stop_for():
            self._wait(t_wall + plan.duration_s + 0.2 - time.monotonic())
        if self.link_lost:
            hl.land(0.0, 2.0)  # as far as the link still carries it; the vehicle lands by itself otherwise
            self.flying = False
        return plan_start

    def land(self) -> None:
        """LED off, then the high-level commander lands from wherever the vehicle is (a trajectory included)."""
        self._landing = True
        hl = self.cf.high_level_commander
        self._ring_off(timeout_s=1.0)  # land anyway if the link drops the confirmation: down beats dark
        with self._lock:
            z = self._pose[-1][3] if self._pose else 1.0
        duration = max(1.0, z / self.takeoff_speed_mps)
        hl.land(0.0, duration)
        self._wait(duration + 0.5)
        hl.stop()
        self.flying = False

    def emergency_stop(self) -> None:
        if self.cf is not None and self.cf.link is not None:
            self.cf.supervisor.send_emergency_stop()
        self.flying = False

    def close(self) -> None:
        if self.cf is not None:
            try:
                # end cflib's latency pings first: one sent after close_link shut the socket fails, and its
                # error callback then tries to join the ping thread from that very thread
                stats = getattr(self.cf, "link_statistics", None)
                if stats is not None:
                    stats.stop()
                self.cf.close_link()
            finally:
                self.cf = None

    def flight_log(self, plan_start_s: float = 0.0, text: str = "") -> FlightLog:
        with self._lock:
            pose, led = list(self._pose), list(self._led)
        return log_from_telemetry(pose, led, self._log_from, self.name, f"crazyflie at {self.uri}",
                                  plan_start_s, text)
