"""A loopback Crazyflie: CRTP over UDP the way cflib's UDP driver speaks it (one CRTP packet per datagram,
header byte then data), with enough of the firmware that the real cflib connects and flies unchanged.

It answers the link services (null, echo, the 'Bitcraze Crazyflie' source string), the platform
protocol version (12), the log and parameter tables of contents (v2, with a CRC so cflib's cache works),
parameter read/write, log blocks (create, append, start, stop, delete, reset) and their data packets,
the memory subsystem (a trajectory memory and an LED ring memory), the supervisor (state bits, arming,
emergency stop) and the high-level commander (take off, land, go to, stop, define and start trajectory).
The vehicle is a `Quadrotor`: the high-level commander's setpoints are what it tracks, so the telemetry
it logs is a consequence of the commands. If no packet arrives for `link_timeout_s` while flying (cflib
pings ten times a second), it lands by itself. The battery (see `LoopbackVehicle`) is logged as pm.vbat,
and pm.state turns lowPower after pm.vbat stays below pm.lowVoltage for 5 s, as the firmware does; like
the firmware it only reports it, the client decides to land.
"""
from __future__ import annotations

import errno
import select
import socket
import struct
import time
import zlib

import numpy as np

from .loopback import LoopbackVehicle
from .sim import Quadrotor, QuadrotorParams, _mj_line

PROTOCOL_VERSION = 12
PORT_PARAM, PORT_COMMANDER, PORT_MEM, PORT_LOG, PORT_LOC, PORT_HL, PORT_SUPERVISOR = 2, 3, 4, 5, 6, 8, 9
PORT_PLATFORM, PORT_LINK = 13, 15
MEM_TYPE_LED, MEM_TYPE_TRAJ = 0x10, 0x12
TRAJ_MEM_BYTES = 4096
PIECE_BYTES = 132  # Poly4D: 4 x 8 float32 coefficients and a float32 duration
EFFECT_OFF, EFFECT_SOLID, EFFECT_VIRTUAL_MEM = 0, 7, 13
LOG_TYPES = {"uint8_t": (0x01, "<B"), "uint16_t": (0x02, "<H"), "uint32_t": (0x03, "<L"), "int8_t": (0x04, "<b"),
             "int16_t": (0x05, "<h"), "int32_t": (0x06, "<i"), "float": (0x07, "<f"), "FP16": (0x08, "<e")}
LOG_PACK = {code: fmt for code, fmt in LOG_TYPES.values()}
PARAM_TYPES = {"uint8_t": (0x08, "<B"), "uint16_t": (0x09, "<H"), "uint32_t": (0x0A, "<L"), "float": (0x06, "<f")}
PARAM_RO = 0x40
PM_LOW_POWER, LOW_POWER_AFTER_S = 3, 5.0  # pm.state lowPower; the firmware's DEFAULT_BAT_LOW_DURATION_TO_TRIGGER_SEC

LOG_TOC = [("stateEstimate", n, "float") for n in ("x", "y", "z", "vx", "vy", "vz")] + [
    ("pm", "vbat", "float"), ("pm", "state", "int8_t"),
    ("kalman", "varPX", "float"), ("kalman", "varPY", "float"), ("kalman", "varPZ", "float"),
    ("supervisor", "info", "uint16_t")]
PARAM_TOC = [  # group, name, type, read-only, boot value
    ("commander", "enHighLevel", "uint8_t", False, 0), ("stabilizer", "estimator", "uint8_t", False, 2),
    ("stabilizer", "controller", "uint8_t", False, 1), ("kalman", "resetEstimation", "uint8_t", False, 0),
    ("ring", "effect", "uint8_t", False, 6), ("ring", "solidRed", "uint8_t", False, 20),
    ("ring", "solidGreen", "uint8_t", False, 20), ("ring", "solidBlue", "uint8_t", False, 20),
    ("ring", "headlightEnable", "uint8_t", False, 0), ("deck", "bcLedRing", "uint8_t", True, 1),
    ("pm", "lowVoltage", "float", False, 3.2)]


def _hdr(port: int, channel: int) -> int:
    return (port & 0x0F) << 4 | 0x0C | (channel & 0x03)


def _toc_items(toc, types, param: bool) -> list[bytes]:
    items = []
    for entry in toc:
        group, name, ctype = entry[:3]
        code = types[ctype][0] | (PARAM_RO if param and entry[3] else 0)
        items.append(bytes([code]) + group.encode() + b"\0" + name.encode() + b"\0")
    return items


def _poly(c: np.ndarray, t: float) -> tuple[float, float, float]:
    """Value, first and second derivative of the ascending-order polynomial c at t."""
    k = np.arange(len(c))
    p = float(np.sum(c * t ** k))
    v = float(np.sum((k * c)[1:] * t ** (k[1:] - 1)))
    a = float(np.sum((k * (k - 1) * c)[2:] * t ** (k[2:] - 2)))
    return p, v, a


class LoopbackCrazyflie(LoopbackVehicle):
    """A Crazyflie 2.x with an LED ring deck, served over CRTP-on-UDP at 127.0.0.1:`port`."""

    thread_name = "loopback-crazyflie"

    def __init__(self, port: int = 19850, host: str = "127.0.0.1", start=(0.0, 0.0, 0.0), wind_mps: float = 0.0,
                 seed: int = 0, link_timeout_s: float = 0.5, battery_v: float = 4.1, sim_rate_hz: float = 500.0,
                 drain_v_per_s: float = 0.0, param_latency_s: float = 0.0):
        super().__init__(battery_v, drain_v_per_s)
        self.param_latency_s = float(param_latency_s)  # a parameter write takes effect (and is answered) this late
        self._param_writes: list[tuple[float, int, bytes]] = []
        self.addr = (host, int(port))
        self.quad = Quadrotor(start, QuadrotorParams(), wind_mps, seed)
        self.link_timeout_s = float(link_timeout_s)
        self._low_since = None  # when pm.vbat fell below pm.lowVoltage
        self.dt = 1.0 / sim_rate_hz
        self.params = {i: e[4] for i, e in enumerate(PARAM_TOC)}
        self._param_id = {f"{e[0]}.{e[1]}": i for i, e in enumerate(PARAM_TOC)}
        self._log_items = _toc_items(LOG_TOC, LOG_TYPES, False)
        self._param_items = _toc_items(PARAM_TOC, PARAM_TYPES, True)
        self.mems = [(MEM_TYPE_TRAJ, bytearray(TRAJ_MEM_BYTES)), (MEM_TYPE_LED, bytearray(24))]
        self.trajectories: dict[int, tuple[int, int]] = {}
        self.blocks: dict[int, dict] = {}
        self.armed = False
        self.locked = False  # after an emergency stop, until rebooted
        self._segment = None  # what the high-level commander flies: (kind, data, t0, duration)
        self._motors = False
        self._traj_finished = False
        self.events: list[tuple[float, str]] = []
        self.history: list[tuple[float, np.ndarray, tuple, bool]] = []
        self._client = None
        self._last_rx = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(self.addr)
        self.port = self.sock.getsockname()[1]

    # --- public --------------------------------------------------------------------------------
    @property
    def motors_on(self) -> bool:
        return self._motors

    @property
    def led_rgb(self) -> tuple[float, float, float]:
        """What the LED ring shows (0..1): solid colour, the first LED of the ring memory, or off."""
        p = self.params
        effect = p[self._param_id["ring.effect"]]
        if effect == EFFECT_OFF:
            return (0.0, 0.0, 0.0)
        if effect == EFFECT_SOLID:
            return tuple(p[self._param_id[f"ring.solid{c}"]] / 255.0 for c in ("Red", "Green", "Blue"))
        if effect == EFFECT_VIRTUAL_MEM:
            v = struct.unpack("<H", bytes(self.mems[1][1][:2]))[0]  # RGB565
            return ((v >> 11) / 31.0, ((v >> 5) & 0x3F) / 63.0, (v & 0x1F) / 31.0)
        return (0.5, 0.5, 0.5)  # one of the animated effects

    def _close_link(self) -> None:
        self.sock.close()

    def serve_forever(self) -> None:
        """Answer packets and fly the quadrotor in real time until `stop`."""
        next_hist = 0.0
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.sock], [], [], self.dt)
            except (OSError, ValueError):
                break
            while ready:
                try:
                    data, addr = self.sock.recvfrom(64)
                except OSError:
                    break
                if data and not self._cut:
                    self._client, self._last_rx = addr, time.monotonic()
                    self._handle(data[0], bytes(data[1:]))
                ready, _, _ = select.select([self.sock], [], [], 0)
            t = self.now
            self._apply_param_writes(time.monotonic())
            with self._lock:
                while self.quad.t + self.dt <= t:
                    self._physics()
            self._failsafe()
            self._send_logs(t)
            if t >= next_hist:
                self.history.append((t, self.quad.p.copy(), self.led_rgb, self._motors))
                next_hist = t + 0.02

    # --- physics and the high-level commander --------------------------------------------------
    def _reference(self, t: float):
        kind, data, t0, dur = self._segment
        if kind == "line":
            a, b, _ = data
            p, v, acc = _mj_line(a, b, (t - t0) / dur, dur)
            return p, v, acc, t - t0 >= dur
        pieces, scale, shift = data
        tau = (t - t0) / scale
        for coeffs, d in pieces:
            if tau <= d:
                break
            tau -= d
        else:
            coeffs, d = pieces[-1]
            tau = d
        pva = np.array([_poly(coeffs[k], min(tau, d)) for k in range(3)])
        done = t - t0 >= dur
        return pva[:, 0] + shift, pva[:, 1] / scale, pva[:, 2] / scale**2, done

    def _physics(self) -> None:
        q = self.quad
        t = q.t + self.dt
        if self._motors and self._segment is not None:
            p, v, a, done = self._reference(t)
            q.step(self.dt, p, v, a)
            if done and self._segment[0] == "traj":
                self._traj_finished = True
            if done and self._segment[0] == "line" and self._segment[1][2] == "land":
                self._motors, self._segment = False, None
                self.events.append((t, "landed"))
        elif self._motors:  # armed, spinning, no setpoint: idle on the ground
            q.t = t
        else:  # motors off: fall
            self._fall(t)

    def _setpoint(self) -> np.ndarray:
        if self._segment is None:
            return self.quad.p.copy()
        return np.asarray(self._reference(self.quad.t)[0])

    def _line(self, target, duration: float, tag: str = "go") -> None:
        a = self._setpoint()
        b = np.asarray(target, dtype=float)
        self._segment = ("line", (a, b, tag), self.quad.t, max(float(duration), 1e-3))

    def _failsafe(self) -> None:
        if (self._motors and self._last_rx is not None and time.monotonic() - self._last_rx > self.link_timeout_s
                and not (self._segment and self._segment[0] == "line" and self._segment[1][2] == "land")):
            with self._lock:
                p = self._setpoint()
                self._line([p[0], p[1], 0.0], max(1.0, p[2] / 0.4), "land")
            self.events.append((self.now, "link lost: landing"))

    def _hl(self, d: bytes) -> None:
        cmd = d[0]
        if not self.params[self._param_id["commander.enHighLevel"]] or not self.armed or self.locked:
            return
        with self._lock:
            if cmd in (7, 8):  # take-off / land to an absolute height
                _, _, height, _yaw, _use_yaw, duration = struct.unpack("<BBff?f", d[:15])
                p = self._setpoint()
                if cmd == 7:
                    self._motors = True
                    self._traj_finished = False
                    self._line([p[0], p[1], height], duration, "takeoff")
                else:
                    self._line([p[0], p[1], height], duration, "land")
                self.events.append((self.now, "takeoff" if cmd == 7 else "land"))
            elif cmd == 3:  # stop: motors off
                self._motors, self._segment = False, None
                self.events.append((self.now, "stop"))
            elif cmd in (4, 12) and self._motors:
                if cmd == 4:
                    _, _, rel, x, y, z, _yaw, duration = struct.unpack("<BBBfffff", d[:23])
                else:
                    _, _, rel, _lin, x, y, z, _yaw, duration = struct.unpack("<BBBBfffff", d[:24])
                target = np.array([x, y, z]) + (self._setpoint() if rel else 0)
                self._line(target, duration)
            elif cmd == 6:  # define trajectory
                _, tid, _loc, kind, offset, n = struct.unpack("<BBBBIB", d[:10])
                if kind == 0:
                    self.trajectories[tid] = (offset, n)
            elif cmd in (5, 13) and self._motors:
                if cmd == 5:
                    _, _, rel, rev, tid, scale = struct.unpack("<BBBBBf", d[:10])
                else:
                    _, _, rel, _ryaw, rev, tid, scale = struct.unpack("<BBBBBBf", d[:11])
                if tid not in self.trajectories or rev:
                    return
                offset, n = self.trajectories[tid]
                mem = self.mems[0][1]
                pieces = []
                for i in range(n):
                    vals = struct.unpack("<33f", bytes(mem[offset + i * PIECE_BYTES: offset + (i + 1) * PIECE_BYTES]))
                    pieces.append((np.array(vals[:32]).reshape(4, 8), vals[32]))
                scale = scale if scale > 0 else 1.0
                shift = np.zeros(3)
                if rel:
                    shift = self._setpoint() - np.array([pieces[0][0][k][0] for k in range(3)])
                dur = sum(d for _, d in pieces) * scale
                self._segment = ("traj", (pieces, scale, shift), self.quad.t, dur)
                self._traj_finished = False
                self.events.append((self.now, f"trajectory {tid}"))

    # --- CRTP --------------------------------------------------------------------------------
    def _send(self, port: int, channel: int, data: bytes) -> None:
        if self._client is None or self._cut:
            return
        try:
            self.sock.sendto(bytes([_hdr(port, channel)]) + bytes(data), self._client)
        except OSError:
            pass

    def _handle(self, header: int, d: bytes) -> None:
        port, ch = header >> 4, header & 0x03
        if header == 0xFF or (port == PORT_LINK and ch == 3):
            self._send(PORT_LINK, 3, b"")
        elif port == PORT_LINK and ch == 0:
            self._send(PORT_LINK, 0, d)
        elif port == PORT_LINK and ch == 1:
            self._send(PORT_LINK, 1, b"Bitcraze Crazyflie")
        elif port == PORT_PLATFORM and ch == 1 and d:
            if d[0] == 0:
                self._send(PORT_PLATFORM, 1, bytes([0, PROTOCOL_VERSION]))
            elif d[0] == 1:
                self._send(PORT_PLATFORM, 1, bytes([1]) + b"loopback")
        elif port in (PORT_LOG, PORT_PARAM) and ch == 0 and d:
            self._toc(port, d)
        elif port == PORT_LOG and ch == 1 and d:
            self._log_settings(d)
        elif port == PORT_PARAM and d:
            self._param(ch, d)
        elif port == PORT_MEM and d:
            self._mem(ch, d)
        elif port == PORT_HL and d:
            self._hl(d)
        elif port == PORT_SUPERVISOR and d:
            self._supervisor(ch, d)
        elif port == PORT_LOC and ch == 1 and d and d[0] == 3:
            self._emergency()
        elif port == PORT_COMMANDER and len(d) >= 14:
            roll, pitch, yawrate, thrust = struct.unpack("<fffH", d[:14])
            if thrust == 0 and self._motors:  # a zero low-level setpoint overrides the high-level commander
                with self._lock:
                    self._motors, self._segment = False, None
                self.events.append((self.now, "motors off by setpoint"))

    def _toc(self, port: int, d: bytes) -> None:
        items = self._log_items if port == PORT_LOG else self._param_items
        if d[0] == 3:  # info v2: count and CRC
            crc = zlib.crc32(b"".join(items)) & 0xFFFFFFFF
            self._send(port, 0, struct.pack("<BHIBB", 3, len(items), crc, 16, 128))
        elif d[0] == 2 and len(d) >= 3:
            i = d[1] | d[2] << 8
            if i < len(items):
                self._send(port, 0, struct.pack("<BH", 2, i) + items[i])

    def _log_settings(self, d: bytes) -> None:
        cmd = d[0]
        bid = d[1] if len(d) > 1 else 0
        if cmd in (6, 7):  # create / append, v2: (storage|fetch type, id lo, id hi) per variable
            if cmd == 6 and bid in self.blocks:
                self._send(PORT_LOG, 1, bytes([cmd, bid, errno.EEXIST]))
                return
            if cmd == 7 and bid not in self.blocks:
                self._send(PORT_LOG, 1, bytes([cmd, bid, errno.ENOENT]))
                return
            block = self.blocks.setdefault(bid, {"vars": [], "period": 0.1, "on": False, "due": 0.0})
            body = d[2:]
            for k in range(0, len(body) - 2, 3):
                fetch, vid = body[k] & 0x0F, body[k + 1] | body[k + 2] << 8
                if vid >= len(LOG_TOC) or fetch not in LOG_PACK:
                    self.blocks.pop(bid, None)
                    self._send(PORT_LOG, 1, bytes([cmd, bid, errno.ENOENT]))
                    return
                block["vars"].append((vid, fetch))
            if sum(struct.calcsize(LOG_PACK[f]) for _, f in block["vars"]) > 26:
                self.blocks.pop(bid, None)
                self._send(PORT_LOG, 1, bytes([cmd, bid, errno.E2BIG]))
                return
            self._send(PORT_LOG, 1, bytes([cmd, bid, 0]))
        elif cmd == 3:  # start, period in 10 ms
            if bid not in self.blocks:
                self._send(PORT_LOG, 1, bytes([cmd, bid, errno.ENOENT]))
                return
            b = self.blocks[bid]
            b["period"], b["on"], b["due"] = max(d[2], 1) / 100.0, True, self.now
            self._send(PORT_LOG, 1, bytes([cmd, bid, 0]))
        elif cmd == 4:
            if bid in self.blocks:
                self.blocks[bid]["on"] = False
            self._send(PORT_LOG, 1, bytes([cmd, bid, 0 if bid in self.blocks else errno.ENOENT]))
        elif cmd == 2:
            found = self.blocks.pop(bid, None) is not None
            self._send(PORT_LOG, 1, bytes([cmd, bid, 0 if found else errno.ENOENT]))
        elif cmd == 5:
            self.blocks.clear()
            self._send(PORT_LOG, 1, bytes([cmd, 0, 0]))

    def _log_values(self) -> dict:
        q = self.quad
        with self._lock:
            p, v = q.measured_position(), q.v.copy()
        converged = self.now > 0.3
        var = 1e-5 if converged else 1.0
        t = self.now
        vbat = self._battery(t, self._motors, 0.15, 0.002)
        if vbat >= self.params[self._param_id["pm.lowVoltage"]]:
            self._low_since = None
        elif self._low_since is None:
            self._low_since = t
        state = PM_LOW_POWER if self._low_since is not None and t - self._low_since >= LOW_POWER_AFTER_S else 0
        return {0: p[0], 1: p[1], 2: p[2], 3: v[0], 4: v[1], 5: v[2], 6: vbat, 7: state, 8: var, 9: var, 10: var,
                11: self._bitfield()}

    def _send_logs(self, t: float) -> None:
        due = [(bid, b) for bid, b in self.blocks.items() if b["on"] and t >= b["due"]]
        if not due:
            return
        values = self._log_values()
        ms = int(t * 1000) & 0xFFFFFF
        for bid, b in due:
            b["due"] = max(b["due"] + b["period"], t)
            payload = b"".join(struct.pack(LOG_PACK[f], int(values[v]) if LOG_PACK[f][-1] in "BbHhLli"
                                           else float(values[v])) for v, f in b["vars"])
            self._send(PORT_LOG, 2, bytes([bid, ms & 0xFF, (ms >> 8) & 0xFF, ms >> 16]) + payload)

    def _param(self, ch: int, d: bytes) -> None:
        if ch == 0:
            self._toc(PORT_PARAM, d)
            return
        if ch == 3:
            self._send(PORT_PARAM, 3, d[:3] + bytes([errno.ENOENT]))
            return
        if len(d) < 2:
            return
        pid = d[0] | d[1] << 8
        if pid >= len(PARAM_TOC):
            return
        group, name, ctype, ro, _ = PARAM_TOC[pid]
        fmt = PARAM_TYPES[ctype][1]
        if ch == 2 and not ro and len(d) >= 2 + struct.calcsize(fmt):
            self._param_writes.append((time.monotonic() + self.param_latency_s, pid, d))
            self._apply_param_writes(time.monotonic())
        elif ch == 1:
            self._send(PORT_PARAM, 1, d[:2] + b"\0" + struct.pack(fmt, self.params[pid]))

    def _apply_param_writes(self, now: float) -> None:
        """Apply and answer the parameter writes that are due, in the order they came."""
        while self._param_writes and self._param_writes[0][0] <= now:
            _, pid, d = self._param_writes.pop(0)
            fmt = PARAM_TYPES[PARAM_TOC[pid][2]][1]
            self.params[pid] = struct.unpack(fmt, d[2:2 + struct.calcsize(fmt)])[0]
            self._send(PORT_PARAM, 2, d[:2] + struct.pack(fmt, self.params[pid]))

    def _mem(self, ch: int, d: bytes) -> None:
        if ch == 0:
            if d[0] == 1:
                self._send(PORT_MEM, 0, bytes([1, len(self.mems)]))
            elif d[0] == 2 and len(d) > 1 and d[1] < len(self.mems):
                mtype, buf = self.mems[d[1]]
                self._send(PORT_MEM, 0, struct.pack("<BBBI", 2, d[1], mtype, len(buf)) + bytes(8))
            return
        if len(d) < 5 or d[0] >= len(self.mems):
            return
        mid, addr = d[0], struct.unpack("<I", d[1:5])[0]
        buf = self.mems[mid][1]
        if ch == 2:
            chunk = d[5:]
            ok = addr + len(chunk) <= len(buf)
            if ok:
                buf[addr:addr + len(chunk)] = chunk
            self._send(PORT_MEM, 2, d[:5] + bytes([0 if ok else errno.EFAULT]))
        elif ch == 1 and len(d) >= 6:
            n = d[5]
            ok = addr + n <= len(buf)
            self._send(PORT_MEM, 1, d[:5] + bytes([0 if ok else errno.EFAULT]) + (bytes(buf[addr:addr + n]) if ok else b""))

    def _bitfield(self) -> int:
        bits = 0
        if not self.armed and not self.locked:
            bits |= 1 << 0
        if self.armed:
            bits |= 1 << 1 | 1 << 3
        if self._motors and self.quad.p[2] > 0.02:
            bits |= 1 << 4
        if self.locked:
            bits |= 1 << 6
        if self._segment is not None:
            bits |= 1 << 8
        if self._traj_finished:
            bits |= 1 << 9
        if self._segment is None:
            bits |= 1 << 10
        return bits

    def _emergency(self) -> None:
        with self._lock:
            self._motors, self._segment = False, None
        self.armed, self.locked = False, True
        self.events.append((self.now, "emergency stop"))

    def _supervisor(self, ch: int, d: bytes) -> None:
        cmd = d[0]
        if ch == 0 and cmd == 0x0C:
            self._send(PORT_SUPERVISOR, 0, bytes([0x8C]) + struct.pack("<H", self._bitfield()))
        elif ch == 1 and cmd == 1:
            want = bool(d[1]) if len(d) > 1 else True
            ok = not self.locked and (want or not self._motors)
            if ok:
                self.armed = want
            self._send(PORT_SUPERVISOR, 1, bytes([0x81, int(ok), int(self.armed)]))
        elif ch == 1 and cmd == 2:
            self._send(PORT_SUPERVISOR, 1, bytes([0x82, 1, int(not self.locked)]))
        elif ch == 1 and cmd in (3, 4):
            self._emergency()
