"""A loopback MAVLink 2 multicopter over UDP, for the pymavlink backend to fly offline.

It behaves like ArduPilot Copter (GUIDED, LAND) or PX4 (OFFBOARD, AUTO.TAKEOFF, AUTO.LAND), as
configured, and sends to the ground station the way SITL does (to 127.0.0.1:`port`, where the ground
station listens): HEARTBEAT (autopilot type, armed flag, custom mode), SYS_STATUS (battery, pre-arm
health), LOCAL_POSITION_NED, GLOBAL_POSITION_INT, EXTENDED_SYS_STATE and SERVO_OUTPUT_RAW at their
message intervals (SET_MESSAGE_INTERVAL changes them). It answers SET_MODE and COMMAND_LONG (set mode,
arm/disarm, take-off, land, DO_SET_RELAY, DO_SET_SERVO, SET_MESSAGE_INTERVAL) with COMMAND_ACK and flies
SET_POSITION_TARGET_LOCAL_NED targets (position, velocity and acceleration, extrapolated between them)
with the `Quadrotor` dynamics. Failsafes: no ground-station heartbeat for `gcs_timeout_s`, or (PX4) no
offboard setpoint for `offboard_timeout_s`, while flying: it lands and disarms. The battery (see
`LoopbackVehicle`) goes out in SYS_STATUS (voltage and a remaining percentage); like ArduCopter's default
BATT_FS_LOW_ACT (none) and PX4's COM_LOW_BAT_ACT (warning), the vehicle does not act on it by itself.

Frames: MAVLink's local frame is NED; the world here is ENU with x east, y north, z up.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np

from .loopback import LoopbackVehicle
from .sim import Quadrotor, QuadrotorParams, _mj_line

os.environ.setdefault("MAVLINK20", "1")

ARDU_GUIDED, ARDU_LAND, ARDU_STABILIZE = 4, 9, 0
PX4_OFFBOARD = 6 << 16
PX4_TAKEOFF, PX4_LOITER, PX4_LAND = (4 << 16) | (2 << 24), (4 << 16) | (3 << 24), (4 << 16) | (6 << 24)
PX4_POSCTL = 3 << 16
FORCE_DISARM = 21196
EARTH_R = 6378137.0


def enu_to_ned(v) -> np.ndarray:
    """World (x east, y north, z up) to MAVLink local (north, east, down)."""
    v = np.asarray(v, float)
    return np.array([v[1], v[0], -v[2]])


def ned_to_enu(v) -> np.ndarray:
    """MAVLink local (north, east, down) to world (x east, y north, z up)."""
    v = np.asarray(v, float)
    return np.array([v[1], v[0], -v[2]])


class LoopbackMavlink(LoopbackVehicle):
    """An ArduPilot- or PX4-flavoured MAVLink vehicle that sends to the ground station at 127.0.0.1:`port`."""

    thread_name = "loopback-mavlink"

    def __init__(self, port: int = 14550, host: str = "127.0.0.1", autopilot: str = "ardupilot", start=(0, 0, 0),
                 wind_mps: float = 0.0, seed: int = 0, gcs_timeout_s: float = 1.5, offboard_timeout_s: float = 0.5,
                 origin=(47.397742, 8.545594, 488.0), battery_v: float = 12.4, sim_rate_hz: float = 500.0,
                 drain_v_per_s: float = 0.0):
        super().__init__(battery_v, drain_v_per_s)
        from pymavlink import mavutil

        if autopilot not in ("ardupilot", "px4"):
            raise ValueError(f"autopilot must be 'ardupilot' or 'px4', got {autopilot!r}")
        self.m = mavutil.mavlink
        self.autopilot = autopilot
        self.conn = mavutil.mavlink_connection(f"udpout:{host}:{int(port)}", source_system=1, source_component=1,
                                               dialect="ardupilotmega")
        self.quad = Quadrotor(start, QuadrotorParams(mass_kg=1.2), wind_mps, seed)
        self.dt = 1.0 / sim_rate_hz
        self.gcs_timeout_s, self.offboard_timeout_s = float(gcs_timeout_s), float(offboard_timeout_s)
        self.origin = tuple(float(v) for v in origin)
        self.armed = False
        self.mode = ARDU_STABILIZE if autopilot == "ardupilot" else PX4_POSCTL
        self.relays: dict[int, int] = {}
        self.servos: dict[int, int] = {}
        self.intervals = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "LOCAL_POSITION_NED": 0.1,
                          "GLOBAL_POSITION_INT": 0.2, "EXTENDED_SYS_STATE": 0.5, "SERVO_OUTPUT_RAW": 0.5}
        self._due = {k: 0.0 for k in self.intervals}
        self._segment = None  # ("takeoff"|"land", a, b, t0, duration)
        self._setpoint = None  # (p, v, a, wall time received), ENU
        self._hold = None
        self._last_gcs = None
        self.setpoint_times: list[float] = []  # when each position target arrived (vehicle clock)
        self.events: list[tuple[float, str]] = []
        self.history: list[tuple[float, np.ndarray, dict, dict, bool]] = []

    # --- public --------------------------------------------------------------------------------
    @property
    def in_air(self) -> bool:
        return self.armed and self.quad.p[2] > 0.02

    def _close_link(self) -> None:
        self.conn.close()

    def serve_forever(self) -> None:
        """Answer messages, send telemetry and fly the vehicle in real time until `stop`."""
        next_hist = 0.0
        while not self._stop.is_set():
            while True:
                try:
                    msg = self.conn.recv_match(blocking=False)
                except (OSError, ValueError):
                    msg = None
                if msg is None:
                    break
                if not self._cut:
                    self._handle(msg)
            t = self.now
            with self._lock:
                while self.quad.t + self.dt <= t:
                    self._physics()
            self._failsafes()
            if not self._cut:
                self._telemetry(t)
            if t >= next_hist:
                self.history.append((t, self.quad.p.copy(), dict(self.relays), dict(self.servos), self.armed))
                next_hist = t + 0.02
            self._stop.wait(0.002)

    # --- flight --------------------------------------------------------------------------------
    def _flying_mode(self) -> bool:
        return self.mode == (ARDU_GUIDED if self.autopilot == "ardupilot" else PX4_OFFBOARD)

    def _reference(self, t: float):
        if self._segment is not None:
            kind, a, b, t0, dur = self._segment
            p, v, acc = _mj_line(a, b, (t - t0) / dur, dur)
            return p, v, acc
        if self._flying_mode() and self._setpoint is not None:
            p, v, a, t_rx = self._setpoint
            age = min(max(time.monotonic() - t_rx, 0.0), 0.2)
            return p + v * age + 0.5 * a * age**2, v + a * age, a
        if self._hold is None:
            self._hold = self.quad.p.copy()
        return self._hold, np.zeros(3), np.zeros(3)

    def _physics(self) -> None:
        q = self.quad
        t = q.t + self.dt
        if self.armed and (self._segment is not None or q.p[2] > 0 or self._flying_mode()):
            p, v, a = self._reference(t)
            q.step(self.dt, p, v, a)
            if self._segment is not None and t - self._segment[3] >= self._segment[4]:
                kind = self._segment[0]
                self._segment = None
                self._hold = q.p.copy()
                if kind == "land":
                    self.armed = False
                    self._due["HEARTBEAT"] = 0.0
                    self.events.append((self.now, "landed, disarmed"))
                elif self.autopilot == "px4":
                    self.mode = PX4_LOITER
        else:
            self._fall(t)

    def _line(self, kind: str, target, speed: float = 0.5) -> None:
        a = self.quad.p.copy()
        b = np.asarray(target, float)
        self._segment = (kind, a, b, self.quad.t, max(1.0, float(np.linalg.norm(b - a)) / speed))

    def _land(self, why: str) -> None:
        with self._lock:
            p = self.quad.p.copy()
            self.mode = ARDU_LAND if self.autopilot == "ardupilot" else PX4_LAND
            self._line("land", [p[0], p[1], 0.0])
        self.events.append((self.now, why))

    def _failsafes(self) -> None:
        landing = self._segment is not None and self._segment[0] == "land"
        if not self.in_air or landing:
            return
        wall = time.monotonic()
        if self._last_gcs is not None and wall - self._last_gcs > self.gcs_timeout_s:
            self._land("gcs heartbeat lost: landing")
        elif (self.autopilot == "px4" and self.mode == PX4_OFFBOARD and self._setpoint is not None
              and wall - self._setpoint[3] > self.offboard_timeout_s):
            self._land("offboard setpoints lost: landing")

    # --- messages ------------------------------------------------------------------------------
    def _ack(self, command: int, result: int) -> None:
        self.conn.mav.command_ack_send(command, result)

    def _set_mode(self, custom: int) -> int:
        m = self.m
        allowed = ({ARDU_GUIDED, ARDU_LAND, ARDU_STABILIZE} if self.autopilot == "ardupilot"
                   else {PX4_OFFBOARD, PX4_LAND, PX4_LOITER, PX4_POSCTL, PX4_TAKEOFF})
        if custom not in allowed:
            return m.MAV_RESULT_UNSUPPORTED
        if custom == PX4_OFFBOARD and (self._setpoint is None
                                       or time.monotonic() - self._setpoint[3] > self.offboard_timeout_s):
            return m.MAV_RESULT_DENIED  # PX4 enters OFFBOARD only while setpoints stream
        with self._lock:
            if custom in (ARDU_LAND, PX4_LAND):
                self.mode = custom
                if self.in_air:
                    p = self.quad.p.copy()
                    self._line("land", [p[0], p[1], 0.0])
            else:
                self.mode, self._hold = custom, self.quad.p.copy()
                if self._segment is not None and self._segment[0] == "land":
                    self._segment = None
        self.events.append((self.now, f"mode {custom}"))
        self._due["HEARTBEAT"] = 0.0
        return m.MAV_RESULT_ACCEPTED

    def _command(self, msg) -> None:
        m = self.m
        c, p = msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if c == m.MAV_CMD_DO_SET_MODE:
            custom = int(p[1]) if self.autopilot == "ardupilot" else (int(p[1]) << 16) | (int(p[2]) << 24)
            self._ack(c, self._set_mode(custom))
        elif c == m.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                ok = self.autopilot == "px4" or self.mode in (ARDU_GUIDED, ARDU_STABILIZE)
                self.armed = self.armed or ok
                if ok:
                    self.events.append((self.now, "armed"))
                    self._due["HEARTBEAT"] = 0.0  # tell the ground station at once
            else:
                ok = not self.in_air or int(p[1]) == FORCE_DISARM
                if ok:
                    with self._lock:
                        self.armed, self._segment = False, None
                    self.events.append((self.now, "disarmed"))
            self._ack(c, m.MAV_RESULT_ACCEPTED if ok else m.MAV_RESULT_DENIED)
        elif c == m.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                self._ack(c, m.MAV_RESULT_DENIED)
                return
            if self.autopilot == "ardupilot":
                if self.mode != ARDU_GUIDED:
                    self._ack(c, m.MAV_RESULT_DENIED)
                    return
                height = float(p[6])  # relative to home
            else:
                height = float(p[6]) - self.origin[2]  # PX4: AMSL
                self.mode = PX4_TAKEOFF
            with self._lock:
                q = self.quad.p.copy()
                self._line("takeoff", [q[0], q[1], height])
            self.events.append((self.now, "takeoff"))
            self._ack(c, m.MAV_RESULT_ACCEPTED)
        elif c == m.MAV_CMD_NAV_LAND:
            self._land("land")
            self._ack(c, m.MAV_RESULT_ACCEPTED)
        elif c == m.MAV_CMD_DO_SET_RELAY:
            self.relays[int(p[0])] = int(p[1] >= 0.5)
            self._ack(c, m.MAV_RESULT_ACCEPTED)
        elif c == m.MAV_CMD_DO_SET_SERVO:
            self.servos[int(p[0])] = int(p[1])
            self._ack(c, m.MAV_RESULT_ACCEPTED)
        elif c == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = m.mavlink_map[int(p[0])].msgname if int(p[0]) in m.mavlink_map else None
            if name in self.intervals:
                us = p[1]
                self.intervals[name] = 1e9 if us < 0 else (0.1 if us == 0 else us / 1e6)
                self._ack(c, m.MAV_RESULT_ACCEPTED)
            else:
                self._ack(c, m.MAV_RESULT_UNSUPPORTED)
        else:
            self._ack(c, m.MAV_RESULT_UNSUPPORTED)

    def _handle(self, msg) -> None:
        m = self.m
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.type == m.MAV_TYPE_GCS:
            self._last_gcs = time.monotonic()
        elif kind == "COMMAND_LONG" and msg.target_system in (0, 1):
            self._command(msg)
        elif kind == "SET_MODE" and msg.target_system in (0, 1):
            self._ack(m.MAVLINK_MSG_ID_SET_MODE, self._set_mode(int(msg.custom_mode)))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and msg.coordinate_frame == m.MAV_FRAME_LOCAL_NED:
            mask = msg.type_mask
            p = ned_to_enu([msg.x, msg.y, msg.z])
            v = ned_to_enu([msg.vx, msg.vy, msg.vz]) if not mask & 0b111000 else np.zeros(3)
            a = ned_to_enu([msg.afx, msg.afy, msg.afz]) if not mask & 0b111000000 else np.zeros(3)
            if mask & 0b111:  # position ignored: hold where it is, with the feed-forward
                p = self.quad.p.copy()
            with self._lock:
                self._setpoint = (p, v, a, time.monotonic())
            self.setpoint_times.append(self.now)

    def _telemetry(self, t: float) -> None:
        m, mav = self.m, self.conn.mav
        due = [k for k, iv in self.intervals.items() if t >= self._due[k]]
        if not due:
            return
        with self._lock:
            pos, vel = self.quad.measured_position(), self.quad.v.copy()
        ms = int(t * 1000)
        ned, vned = enu_to_ned(pos), enu_to_ned(vel)
        try:
            for k in due:
                self._due[k] = max(self._due[k] + self.intervals[k], t)
                if k == "HEARTBEAT":
                    base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                    ap = m.MAV_AUTOPILOT_ARDUPILOTMEGA if self.autopilot == "ardupilot" else m.MAV_AUTOPILOT_PX4
                    mav.heartbeat_send(m.MAV_TYPE_QUADROTOR, ap, base, self.mode,
                                       m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY)
                elif k == "SYS_STATUS":
                    sensors = 0x3FFFFFFF  # every sensor present, enabled and healthy, pre-arm checks passed
                    volts = self._battery(t, self.armed, 0.4, 0.01)
                    cells = max(1, round(self.battery_v / 4.0))
                    left = int(np.clip((volts / cells - 3.5) / (4.2 - 3.5) * 100, 0, 100))
                    mav.sys_status_send(sensors, sensors, sensors, 200, int(max(volts, 0) * 1000),
                                        800 if self.armed else 50, left, 0, 0, 0, 0, 0, 0)
                elif k == "LOCAL_POSITION_NED":
                    mav.local_position_ned_send(ms, *ned, *vned)
                elif k == "GLOBAL_POSITION_INT":
                    lat0, lon0, alt0 = self.origin
                    lat = lat0 + math.degrees(ned[0] / EARTH_R)
                    lon = lon0 + math.degrees(ned[1] / (EARTH_R * math.cos(math.radians(lat0))))
                    mav.global_position_int_send(ms, int(lat * 1e7), int(lon * 1e7), int((alt0 - ned[2]) * 1000),
                                                 int(-ned[2] * 1000), *(int(v * 100) for v in vned), 0)
                elif k == "EXTENDED_SYS_STATE":
                    state = m.MAV_LANDED_STATE_IN_AIR if self.in_air else m.MAV_LANDED_STATE_ON_GROUND
                    mav.extended_sys_state_send(m.MAV_VTOL_STATE_MC, state)
                elif k == "SERVO_OUTPUT_RAW":
                    pwm = [self.servos.get(i, 1500 if self.armed else 0) for i in range(1, 17)]
                    mav.servo_output_raw_send(ms * 1000, 0, *pwm)
        except OSError:
            pass
