"""The one drone contract every real backend keeps: connect, pre-flight check, take off, fly a plan
into a `FlightLog` built from telemetry, land, emergency stop, and always close the link.

A backend subclasses `Drone` and fills in the `_`-free abstract methods; `fly(plan)` is the whole
mission (pre-flight, take-off to the plan's first point, the plan, landing), so a real backend is a
drop-in for `SimDrone`. On link loss during a flight the backend tells the vehicle to land (or stop)
as far as the link still carries it, sets `link_lost`, and the log keeps what was received.

Low battery in flight: the backend feeds every battery sample it receives to `_watch_battery`; once the
voltage has stayed below `land_battery_v` for `low_battery_s`, `low_battery` says why, the plan stops,
the LED goes off and the vehicle lands where it is; the `FlightLog`'s `aborted` keeps the reason. This is
the ground side's own failsafe: ArduCopter (BATT_FS_LOW_ACT), PX4 (COM_LOW_BAT_ACT) and the Crazyflie
firmware only warn by default, and their own timers (BATT_LOW_TIMER 10 s, the Crazyflie's 5 s) are long
for a letter that takes seconds to paint.
"""
from __future__ import annotations

import abc
import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from ..plan import FlightPlan
from . import FlightLog


class DroneError(OSError):
    """A vehicle that cannot be reached, refuses a command or fails its pre-flight check."""


@dataclass(frozen=True)
class Preflight:
    """What the pre-flight check saw: battery voltage, estimator health, arming state."""

    battery_v: float
    estimator_ok: bool
    armed: bool
    armable: bool

    def problems(self, min_battery_v: float) -> list[str]:
        """The reasons not to fly (empty when the vehicle is fit)."""
        out = []
        if not np.isfinite(self.battery_v) or self.battery_v < min_battery_v:
            out.append(f"battery {self.battery_v:.2f} V is below {min_battery_v:.2f} V")
        if not self.estimator_ok:
            out.append("the position estimator has not converged")
        if not (self.armed or self.armable):
            out.append("the vehicle cannot be armed")
        return out


def led_events(plan: FlightPlan) -> list[tuple[float, tuple[float, float, float]]]:
    """(plan time, colour) at every change of the plan's LED colour, the first sample included."""
    try:  # the planner's own export, where it exists
        from ..export import led_events as exported
        return [(float(t), tuple(float(c) for c in rgb)) for t, rgb in exported(plan)]
    except ImportError:
        pass
    out = [(float(plan.t[0]), tuple(float(c) for c in plan.rgb[0]))]
    change = np.flatnonzero(np.any(np.diff(plan.rgb, axis=0) != 0, axis=1)) + 1
    out += [(float(plan.t[i]), tuple(float(c) for c in plan.rgb[i])) for i in change]
    return out


def log_from_telemetry(pose, led, log_from: float, backend: str, who: str, plan_start_s: float = 0.0,
                       text: str = "") -> FlightLog:
    """A `FlightLog` from received telemetry: `pose` rows (t, x, y, z) and LED switches `led` [(t, rgb)].

    Samples before `log_from` (an earlier flight on the same link) are dropped when enough remain; each
    sample gets the LED colour last switched before it.
    """
    pose = np.array(pose, dtype=float)
    if len(pose) and (pose[:, 0] >= log_from).sum() >= 2:
        pose = pose[pose[:, 0] >= log_from]
    if len(pose) < 2:
        raise DroneError(f"{who}: fewer than two position samples were received")
    led_t = np.array([lt for lt, _ in led])
    idx = np.clip(np.searchsorted(led_t, pose[:, 0], side="right") - 1, 0, len(led) - 1)
    rgb = np.array([led[i][1] for i in idx], dtype=float)
    return FlightLog(t=pose[:, 0], xyz=pose[:, 1:], rgb=rgb, backend=backend, plan_start_s=float(plan_start_s),
                     text=text)


class Drone(abc.ABC):
    """A vehicle that flies `FlightPlan`s; use it as a context manager so the link always closes."""

    name = "drone"
    min_battery_v = 3.5
    land_battery_v = 3.2  # in flight, under load: below this for `low_battery_s`, stop painting and land
    low_battery_s = 1.0
    takeoff_speed_mps = 0.5

    def __init__(self) -> None:
        self.link_lost = False
        self.flying = False
        self.low_battery = ""  # why the flight was cut short for the battery; empty while it is fine
        self._landing = False
        self._low_since = None
        self.on_phase = None  # called with "pre-flight", "take-off", "painting", "landing" as the mission goes

    def _watch_battery(self, volts: float, reported_low: str = "") -> bool:
        """Take one in-flight battery sample; True once it has stayed below `land_battery_v` for `low_battery_s`,
        or at once when the vehicle itself reports low power (`reported_low` says how; then `low_battery` says
        so). Samples on the ground or while landing do not count."""
        if self.low_battery or not self.flying or self._landing:
            return bool(self.low_battery)
        if reported_low:
            self.low_battery = f"low battery: {reported_low} ({volts:.2f} V) in flight; plan stopped, LED off, landed"
            return True
        now = time.monotonic()
        if not volts >= self.land_battery_v:  # NaN counts as low
            self._low_since = now if self._low_since is None else self._low_since
            if now - self._low_since >= self.low_battery_s:
                self.low_battery = (f"low battery: {volts:.2f} V below {self.land_battery_v:.2f} V for "
                                    f"{self.low_battery_s:.1f} s in flight; plan stopped, LED off, landed")
        else:
            self._low_since = None
        return bool(self.low_battery)

    def _stop_for(self) -> bool:
        """Whether the take-off or the plan must stop now: the link is gone or the battery went low."""
        return self.link_lost or (bool(self.low_battery) and not self._landing)

    def _phase(self, what: str) -> None:
        if self.on_phase is not None:
            self.on_phase(what)

    # --- what a backend provides -------------------------------------------------------------
    @abc.abstractmethod
    def connect(self) -> None:
        """Open the link and wait until the vehicle answers (raises `DroneError`)."""

    @abc.abstractmethod
    def preflight(self) -> Preflight:
        """Read battery, estimator and arming state from the vehicle."""

    @abc.abstractmethod
    def takeoff(self, position, duration_s: float) -> None:
        """Arm, climb to `position` (world x, y, z in metres) and hover there; returns when it is reached."""

    @abc.abstractmethod
    def fly_plan(self, plan: FlightPlan) -> float:
        """Fly the plan from its first point (already hovering there), switching the LED as it says;
        returns the time on the telemetry clock at which the plan's t = 0 was flown."""

    @abc.abstractmethod
    def flight_log(self, plan_start_s: float = 0.0, text: str = "") -> FlightLog:
        """Everything the telemetry reported since the link opened: position and LED state."""

    @abc.abstractmethod
    def land(self) -> None:
        """Descend to the ground and stop the motors; returns when landed (or the link is gone)."""

    @abc.abstractmethod
    def emergency_stop(self) -> None:
        """Stop the motors now, wherever the vehicle is."""

    @abc.abstractmethod
    def close(self) -> None:
        """Close the link (idempotent)."""

    # --- the mission -------------------------------------------------------------------------
    def check(self) -> Preflight:
        """The pre-flight check: raises `DroneError` naming what is wrong."""
        if self.low_battery:
            raise DroneError(f"{self.name}: pre-flight check failed: the battery went low on the last flight "
                             f"({self.low_battery.split(';')[0]}); change it first")
        pf = self.preflight()
        problems = pf.problems(self.min_battery_v)
        if problems:
            raise DroneError(f"{self.name}: pre-flight check failed: {'; '.join(problems)}")
        return pf

    def fly(self, plan: FlightPlan) -> FlightLog:
        """The whole mission: pre-flight check, take-off to the first point, the plan, landing."""
        self._phase("pre-flight")
        self.check()
        start = plan.xyz[0]
        self._landing, self._low_since = False, None
        self._phase("take-off")
        self.takeoff(start, max(1.0, float(start[2]) / self.takeoff_speed_mps))
        self._phase("painting")
        plan_start = self.fly_plan(plan)  # returns at once when the take-off was cut short
        if not self.link_lost:
            self._phase("landing (low battery)" if self.low_battery else "landing")
            self._landing = True
            self.land()
        log = self.flight_log(plan_start, plan.text)
        why = self.low_battery or ("link lost: the vehicle's failsafe lands it" if self.link_lost else "")
        return dataclasses.replace(log, aborted=why) if why else log

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            if self.flying and not self.link_lost:
                self.land()  # an exception (Ctrl-C included) mid-flight: bring it down first
        finally:
            self.close()
        return False
