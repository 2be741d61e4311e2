"""What the loopback vehicles (Crazyflie over CRTP/UDP, MAVLink over UDP) share: a serving thread, a clock,
the simulated quadrotor's position, a link that a test can cut, and a battery that a test can drain.

The battery: `battery_v` at rest when it boots; under load (motors on) it sags by the vehicle's load sag
and drains by `drain_v_per_s` for every second the motors run; `drop_battery(volts)` makes it fall at
once (a cold pack, a failing cell); idle, it loses a little per minute."""
from __future__ import annotations

import threading
import time

import numpy as np

from .sim import GRAVITY


class LoopbackVehicle:
    """Base of the loopback vehicles: subclasses set `self.quad`, implement `serve_forever` and `_close_link`."""

    thread_name = "loopback-vehicle"

    def __init__(self, battery_v: float = 4.1, drain_v_per_s: float = 0.0):
        if drain_v_per_s < 0:
            raise ValueError(f"drain_v_per_s must be >= 0, got {drain_v_per_s}")
        self.battery_v = float(battery_v)
        self.drain_v_per_s = float(drain_v_per_s)
        self._drained_v = 0.0
        self._battery_t = None
        self._cut = False
        self._stop = threading.Event()
        self._thread = None
        self._lock = threading.Lock()
        self._t_boot = time.monotonic()

    @property
    def now(self) -> float:
        """Seconds since the vehicle booted (its own clock)."""
        return time.monotonic() - self._t_boot

    @property
    def position(self) -> np.ndarray:
        with self._lock:
            return self.quad.p.copy()

    def start(self):
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self.serve_forever, name=self.thread_name, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the link."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self._close_link()

    def cut_link(self) -> None:
        """The radio goes out of range: nothing in, nothing out."""
        self._cut = True

    def drop_battery(self, volts: float) -> None:
        """The battery voltage falls by `volts` now and stays down (a cold pack, a failing cell)."""
        with self._lock:
            self._drained_v += float(volts)

    def _battery(self, t: float, loaded: bool, sag_v: float, idle_v_per_min: float) -> float:
        """The battery voltage at vehicle time `t`; drains while `loaded` (motors on) since the last call."""
        with self._lock:
            if loaded and self._battery_t is not None:
                self._drained_v += self.drain_v_per_s * max(0.0, t - self._battery_t)
            self._battery_t = t
            return self.battery_v - self._drained_v - (sag_v if loaded else 0.0) - idle_v_per_min * t / 60

    def _fall(self, t: float) -> None:
        """Motors off: the airframe falls under gravity and drag until it rests on the ground."""
        q = self.quad
        q.a[:] = 0
        q.v += np.array([0, 0, -GRAVITY]) * self.dt - q.params.drag_per_s * q.v * self.dt
        if q.p[2] <= 0:
            q.v[:] = 0
        q.p += q.v * self.dt
        q.p[2] = max(q.p[2], 0.0)
        q.t = t

    def serve_forever(self) -> None:  # pragma: no cover - every vehicle has its own
        raise NotImplementedError

    def _close_link(self) -> None:  # pragma: no cover
        raise NotImplementedError
