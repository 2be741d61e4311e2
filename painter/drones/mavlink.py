"""Any MAVLink autopilot (ArduPilot or PX4) flown through pymavlink.

Wait for the vehicle's heartbeat; its autopilot type picks the flight mode (GUIDED for ArduPilot,
OFFBOARD for PX4); arm; take off; stream SET_POSITION_TARGET_LOCAL_NED along the plan (position,
velocity and acceleration, `rate_hz` >= 10) in the NED frame (the world is ENU: x east, y north, z up);
switch the LED with DO_SET_RELAY or DO_SET_SERVO at the stroke boundaries; log LOCAL_POSITION_NED into
the `FlightLog`. A ground-station heartbeat goes out twice a second, so the autopilot's own failsafe
lands the vehicle when the link goes; this side calls the link lost when telemetry stops for
`link_timeout_s`, asks for a landing (as far as the link still carries it) and keeps what it received.
SYS_STATUS comes at 5 Hz: its voltage_battery below `land_battery_v` (ArduCopter's BATT_LOW_VOLT default,
10.5 V for a 3S pack) for `low_battery_s` in flight stops the plan, switches the LED off and lands.
"""
from __future__ import annotations

import os
import time

import numpy as np

from ..errors import InputError
from ..plan import FlightPlan
from . import FlightLog
from .base import Drone, DroneError, Preflight, led_events, log_from_telemetry
from .loopback_mavlink import ARDU_GUIDED, PX4_OFFBOARD, enu_to_ned, ned_to_enu

os.environ.setdefault("MAVLINK20", "1")

DEFAULT_CONNECT = "udp:127.0.0.1:14550"
FORCE_DISARM = 21196
PREARM_OK = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK


def parse_led(spec: str) -> tuple:
    """`relay:N` -> ("relay", N); `servo:N[:OFF:ON]` -> ("servo", N, off_pwm, on_pwm)."""
    parts = str(spec).split(":")
    try:
        if parts[0] == "relay" and len(parts) == 2:
            return ("relay", int(parts[1]))
        if parts[0] == "servo" and len(parts) in (2, 4):
            off, on = (int(parts[2]), int(parts[3])) if len(parts) == 4 else (1100, 1900)
            if not (800 <= off <= 2200 and 800 <= on <= 2200):
                raise ValueError
            return ("servo", int(parts[1]), off, on)
    except ValueError:
        pass
    raise InputError(f"--led {spec!r}: expected relay:N or servo:N[:OFF_PWM:ON_PWM] (PWM 800..2200)")


class MavlinkDrone(Drone):
    """The MAVLink backend of the drone contract (see `painter.drones.base.Drone`)."""

    name = "mavlink"

    def __init__(self, connect: str = DEFAULT_CONNECT, led=("relay", 0), rate_hz: float = 20.0,
                 heartbeat_timeout_s: float = 10.0, link_timeout_s: float = 1.0, min_battery_v: float = 10.5,
                 land_battery_v: float = 10.5, low_battery_s: float = 1.0):
        super().__init__()
        if rate_hz < 10:
            raise InputError(f"setpoint rate {rate_hz} Hz is below 10 Hz, too slow for GUIDED/OFFBOARD")
        self.connect_string = connect
        self.led = led
        self.rate_hz = float(rate_hz)
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.link_timeout_s = float(link_timeout_s)
        self.min_battery_v = float(min_battery_v)
        self.land_battery_v, self.low_battery_s = float(land_battery_v), float(low_battery_s)
        self.conn = None
        self.autopilot = None
        self._pose: list[tuple[float, float, float, float]] = []
        self._led: list[tuple[float, tuple]] = [(0.0, (0.0, 0.0, 0.0))]
        self._led_pending: dict[int, tuple] = {}
        self._acks: dict[int, int] = {}
        self._armed = False
        self._sys_status = None
        self._landed_state = None
        self._last_rx = time.monotonic()
        self._last_pose = (None, 0.0)
        self._next_hb = 0.0
        self._log_from = -np.inf

    # --- link ----------------------------------------------------------------------------------
    def connect(self) -> None:
        from pymavlink import mavutil

        self.m = mavutil.mavlink
        try:
            self.conn = mavutil.mavlink_connection(self.connect_string, source_system=255, source_component=190,
                                                   dialect="ardupilotmega")
        except (OSError, ValueError) as e:
            raise DroneError(f"mavlink {self.connect_string}: cannot open: {e}") from None
        end = time.monotonic() + self.heartbeat_timeout_s
        hb = None
        while time.monotonic() < end and hb is None:
            self._heartbeat()
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None and msg.type != self.m.MAV_TYPE_GCS:
                hb = msg
        if hb is None:
            self.close()
            raise DroneError(f"mavlink {self.connect_string}: no vehicle heartbeat in {self.heartbeat_timeout_s:.0f} s")
        self.target = (hb.get_srcSystem(), hb.get_srcComponent())
        if hb.autopilot == self.m.MAV_AUTOPILOT_ARDUPILOTMEGA:
            self.autopilot = "ardupilot"
        elif hb.autopilot == self.m.MAV_AUTOPILOT_PX4:
            self.autopilot = "px4"
        else:
            self.close()
            raise DroneError(f"mavlink {self.connect_string}: autopilot type {hb.autopilot} is neither ArduPilot "
                             "nor PX4")
        self._armed = bool(hb.base_mode & self.m.MAV_MODE_FLAG_SAFETY_ARMED)
        self._last_rx = time.monotonic()
        for name, hz in (("LOCAL_POSITION_NED", 50), ("GLOBAL_POSITION_INT", 5), ("EXTENDED_SYS_STATE", 5),
                         ("SYS_STATUS", 5)):
            msg_id = getattr(self.m, f"MAVLINK_MSG_ID_{name}")
            self.command(self.m.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz, check=False)

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now >= self._next_hb:
            self.conn.mav.heartbeat_send(self.m.MAV_TYPE_GCS, self.m.MAV_AUTOPILOT_INVALID, 0, 0,
                                         self.m.MAV_STATE_ACTIVE)
            self._next_hb = now + 0.5

    def _vehicle_time(self) -> float:
        t, wall = self._last_pose
        return (t if t is not None else 0.0) + (time.monotonic() - wall if t is not None else 0.0)

    def pump(self) -> None:
        """Read everything that arrived, send the ground-station heartbeat, notice a silent link."""
        m = self.m
        self._heartbeat()
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                break
            if msg.get_srcSystem() != self.target[0]:
                continue
            self._last_rx = time.monotonic()
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED":
                t = msg.time_boot_ms / 1000.0
                if not self._pose or t > self._pose[-1][0]:
                    self._pose.append((t, *ned_to_enu([msg.x, msg.y, msg.z])))
                    self._last_pose = (t, time.monotonic())
            elif kind == "HEARTBEAT":
                self._armed = bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "SYS_STATUS":
                self._sys_status = msg
                if msg.voltage_battery != 0xFFFF:  # UINT16_MAX: the autopilot does not know
                    self._watch_battery(msg.voltage_battery / 1000.0)
            elif kind == "EXTENDED_SYS_STATE":
                self._landed_state = msg.landed_state
            elif kind == "COMMAND_ACK":
                self._acks[msg.command] = msg.result
                if msg.command in (m.MAV_CMD_DO_SET_RELAY, m.MAV_CMD_DO_SET_SERVO) and msg.command in self._led_pending:
                    rgb = self._led_pending.pop(msg.command)
                    if msg.result == m.MAV_RESULT_ACCEPTED and rgb != self._led[-1][1]:
                        self._led.append((self._vehicle_time(), rgb))
        if time.monotonic() - self._last_rx > self.link_timeout_s:
            self.link_lost = True

    def _spin(self, seconds: float, until=None) -> bool:
        """Pump for `seconds` or until `until()` is true; False if the link was lost (or, before landing, the
        battery went low)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.pump()
            if self._stop_for():
                return False
            if until is not None and until():
                return True
            time.sleep(0.005)
        return until is None

    def command(self, cmd: int, *params, check: bool = True, timeout_s: float = 1.5) -> int:
        """COMMAND_LONG, resent until acknowledged; raises `DroneError` when refused and `check` is set."""
        p = list(params) + [0.0] * (7 - len(params))
        result = None
        for attempt in range(3):
            self._acks.pop(cmd, None)
            self.conn.mav.command_long_send(*self.target, cmd, attempt, *p)
            if self._spin(timeout_s / 3, lambda: cmd in self._acks):
                result = self._acks[cmd]
                break
            if self.link_lost:
                break
        if check and result != self.m.MAV_RESULT_ACCEPTED:
            why = "no acknowledgement" if result is None else f"result {result}"
            raise DroneError(f"mavlink {self.connect_string}: command {cmd} refused ({why})")
        return -1 if result is None else result

    def set_mode(self, flight: bool) -> None:
        """GUIDED / OFFBOARD (flight=True) or the autopilot's LAND mode."""
        m = self.m
        flag = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.autopilot == "ardupilot":
            self.command(m.MAV_CMD_DO_SET_MODE, flag, ARDU_GUIDED if flight else 9)
        else:
            main, sub = ((PX4_OFFBOARD >> 16), 0) if flight else (4, 6)
            self.command(m.MAV_CMD_DO_SET_MODE, flag, main, sub)

    def _target(self, p, v=(0, 0, 0), a=(0, 0, 0)) -> None:
        ned, vn, an = enu_to_ned(p), enu_to_ned(v), enu_to_ned(a)
        mask = self.m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        self.conn.mav.set_position_target_local_ned_send(int(self._vehicle_time() * 1000) & 0xFFFFFFFF, *self.target,
                                                         self.m.MAV_FRAME_LOCAL_NED, mask, *ned, *vn, *an, 0.0, 0.0)

    def _stream(self, duration: float, ref, on_tick=None) -> bool:
        """Send `ref(t)` -> (p, v, a) targets at `rate_hz` for `duration` seconds; False on link loss."""
        t0 = time.monotonic()
        period = 1.0 / self.rate_hz
        k = 0
        while True:
            t = time.monotonic() - t0
            if t > duration:
                return True
            self._target(*ref(min(t, duration)))
            if on_tick is not None:
                on_tick(t)
            k += 1
            if not self._spin(max(0.0, t0 + k * period - time.monotonic())) and self._stop_for():
                return False

    def _here(self) -> np.ndarray:
        return np.array(self._pose[-1][1:]) if self._pose else np.zeros(3)

    # --- the contract --------------------------------------------------------------------------
    def preflight(self) -> Preflight:
        self._spin(3.0, lambda: self._sys_status is not None and len(self._pose) > 0)
        s = self._sys_status
        if s is None:
            raise DroneError(f"mavlink {self.connect_string}: no SYS_STATUS from the vehicle")
        return Preflight(battery_v=s.voltage_battery / 1000.0, estimator_ok=len(self._pose) > 0,
                         armed=self._armed, armable=bool(s.onboard_control_sensors_health & PREARM_OK))

    def _arm(self) -> None:
        if not self._armed:
            self.command(self.m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if not self._spin(2.0, lambda: self._armed):
                raise DroneError(f"mavlink {self.connect_string}: the vehicle did not report armed")

    def takeoff(self, position, duration_s: float) -> None:
        from .sim import _mj_line

        self._log_from = self._vehicle_time() - 0.1  # the log starts with the take-off
        target = np.asarray(position, float)
        ground = self._here()
        if self.autopilot == "ardupilot":
            self.set_mode(True)
            self._arm()
            self.flying = True
            self.command(self.m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, float(target[2]))
            if not self._spin(duration_s * 2 + 5, lambda: self._here()[2] >= 0.97 * target[2]):
                if self._stop_for():
                    return
                raise DroneError(f"mavlink {self.connect_string}: take-off did not reach {target[2]:.2f} m")
            start = self._here()
            if np.linalg.norm(target - start) > 0.02:  # then over to the first point of the plan
                move = max(1.0, float(np.linalg.norm(target - start)) / self.takeoff_speed_mps)
                self._stream(move + 0.5, lambda t: _mj_line(start, target, t / move, move))
        else:  # PX4: OFFBOARD needs setpoints before the switch; the climb is a setpoint ramp
            hold = ground.copy()
            self._stream(0.5, lambda t: (hold, np.zeros(3), np.zeros(3)))
            self.set_mode(True)
            self._arm()
            self.flying = True
            self._stream(duration_s + 0.5, lambda t: _mj_line(ground, target, t / duration_s, duration_s))

    def _switch_led(self, rgb) -> None:
        m, on = self.m, max(rgb) > 0
        if self.led[0] == "relay":
            cmd, params = m.MAV_CMD_DO_SET_RELAY, (self.led[1], 1 if on else 0)
        else:
            cmd, params = m.MAV_CMD_DO_SET_SERVO, (self.led[1], self.led[3] if on else self.led[2])
        self._led_pending[cmd] = tuple(rgb) if on else (0.0, 0.0, 0.0)
        self.conn.mav.command_long_send(*self.target, cmd, 0, *params, 0, 0, 0, 0, 0)

    def fly_plan(self, plan: FlightPlan) -> float:
        t, xyz = plan.t - plan.t[0], plan.xyz
        v = np.gradient(xyz, t, axis=0)
        a = np.gradient(v, t, axis=0)
        events = list(led_events(plan))
        events = [(te - plan.t[0], rgb) for te, rgb in events]
        state = {"next": 0}

        def ref(tt):
            return tuple(np.array([np.interp(tt, t, arr[:, k]) for k in range(3)]) for arr in (xyz, v, a))

        def leds(tt):
            while state["next"] < len(events) and events[state["next"]][0] <= tt + 0.5 / self.rate_hz:
                self._switch_led(events[state["next"]][1])
                state["next"] += 1

        plan_start = self._vehicle_time()
        if self._stop_for():  # the take-off was cut short
            return plan_start
        ok = self._stream(plan.duration_s + 0.3, ref, leds)
        if not ok and self.link_lost:
            self.conn.mav.command_long_send(*self.target, self.m.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
            self.flying = False
        return plan_start

    def land(self) -> None:
        """LED off (also when a switch on is still unacknowledged), then the autopilot's LAND where it is."""
        self._landing = True
        if max(self._led[-1][1]) > 0 or any(max(rgb) > 0 for rgb in self._led_pending.values()):
            self._switch_led((0.0, 0.0, 0.0))
        self.command(self.m.MAV_CMD_NAV_LAND, check=False)
        z = self._here()[2]
        self._spin(z / 0.5 + 5.0, lambda: not self._armed)
        self.flying = False

    def emergency_stop(self) -> None:
        if self.conn is not None:
            self.conn.mav.command_long_send(*self.target, self.m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, FORCE_DISARM,
                                            0, 0, 0, 0, 0)
        self.flying = False

    def close(self) -> None:
        if self.conn is not None:
            try:
                self.conn.close()
            finally:
                self.conn = None

    def flight_log(self, plan_start_s: float = 0.0, text: str = "") -> FlightLog:
        return log_from_telemetry(self._pose, self._led, self._log_from, self.name,
                                  f"mavlink {self.connect_string}", plan_start_s, text)
