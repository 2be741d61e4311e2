"""A simulated quadrotor that flies a `FlightPlan`: position control with feed-forward, thrust and tilt
limits, attitude lag, drag, seeded wind gusts and position-estimate noise; take-off and landing included.

`Quadrotor` is the bare vehicle (step it with setpoints); the loopback Crazyflie and MAVLink vehicles
fly it too, so their telemetry is a consequence of the commands they receive.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..plan import FlightPlan
from . import FlightLog

GRAVITY = 9.81


@dataclass
class QuadrotorParams:
    mass_kg: float = 0.034            # Crazyflie 2.x with an LED ring deck
    max_thrust_g: float = 1.9         # thrust-to-weight ratio
    max_tilt_deg: float = 35.0
    attitude_tau_s: float = 0.04      # first-order lag from commanded to achieved acceleration
    drag_per_s: float = 0.35          # linear drag coefficient / mass
    kp: float = 30.0                  # position gain (1/s^2)
    kd: float = 9.0                   # velocity gain (1/s)
    ki: float = 6.0                   # integral gain against steady wind (1/s^3)
    position_noise_m: float = 0.002   # estimator noise on logged positions


class Quadrotor:
    """Point-mass quadrotor with a cascaded position controller; `step` advances it by `dt` seconds."""

    def __init__(self, start=(0.0, 0.0, 0.0), params: QuadrotorParams | None = None, wind_mps: float = 0.0,
                 seed: int = 0):
        self.p = np.asarray(start, dtype=float).copy()
        self.v = np.zeros(3)
        self.a = np.zeros(3)
        self.params = params or QuadrotorParams()
        self.wind_mps = float(wind_mps)
        self.rng = np.random.default_rng(seed)
        self._wind = np.zeros(3)
        self._integral = np.zeros(3)
        self.t = 0.0

    def _gust(self, dt: float) -> np.ndarray:
        """Ornstein-Uhlenbeck gusts with standard deviation `wind_mps` and a 1.5 s correlation time."""
        if self.wind_mps <= 0:
            return np.zeros(3)
        tau = 1.5
        sigma = self.wind_mps * np.array([1.0, 1.0, 0.3])
        self._wind += -self._wind * dt / tau + sigma * np.sqrt(2 * dt / tau) * self.rng.standard_normal(3)
        return self._wind

    def step(self, dt: float, p_ref, v_ref=(0, 0, 0), a_ref=(0, 0, 0)) -> None:
        pr = self.params
        e = np.asarray(p_ref, float) - self.p
        self._integral = np.clip(self._integral + e * dt, -0.2, 0.2)
        wind = self._gust(dt)
        # the controller knows the drag it will meet, as a feed-forward
        a_cmd = (np.asarray(a_ref, float) + pr.kp * e + pr.kd * (np.asarray(v_ref, float) - self.v)
                 + pr.ki * self._integral + pr.drag_per_s * self.v)
        # thrust and tilt limits: total thrust along the body z axis
        thrust = a_cmd + [0, 0, GRAVITY]
        thrust[2] = np.clip(thrust[2], 0.1 * GRAVITY, pr.max_thrust_g * GRAVITY)
        horiz = np.linalg.norm(thrust[:2])
        max_h = thrust[2] * np.tan(np.radians(pr.max_tilt_deg))
        if horiz > max_h:
            thrust[:2] *= max_h / horiz
        a_target = thrust - [0, 0, GRAVITY]
        # attitude lag
        self.a += (a_target - self.a) * min(1.0, dt / pr.attitude_tau_s)
        a_total = self.a - pr.drag_per_s * (self.v - wind)
        self.v += a_total * dt
        self.p += self.v * dt
        if self.p[2] < 0:  # the ground
            self.p[2] = 0.0
            self.v[2] = max(self.v[2], 0.0)
        self.t += dt

    def measured_position(self) -> np.ndarray:
        return self.p + self.rng.normal(0, self.params.position_noise_m, 3)


@dataclass
class SimDrone:
    """Flies a `FlightPlan` on a simulated `Quadrotor`; returns a 100 Hz `FlightLog` with the LED state."""

    wind_mps: float = 0.0
    seed: int = 0
    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    takeoff_speed_mps: float = 0.5
    log_rate_hz: float = 100.0
    sim_rate_hz: float = 500.0
    name: str = "sim"

    def fly(self, plan: FlightPlan) -> FlightLog:
        start = plan.xyz[0]
        ground = np.array([start[0], start[1], 0.0])
        quad = Quadrotor(ground, self.params, self.wind_mps, self.seed)
        dt = 1.0 / self.sim_rate_hz
        every = int(round(self.sim_rate_hz / self.log_rate_hz))
        ts, ps, cs = [], [], []
        step_i = 0

        def run(duration, ref_fn):
            nonlocal step_i
            n = int(round(duration * self.sim_rate_hz))
            for _ in range(n):
                p, v, a, led = ref_fn(quad.t)
                quad.step(dt, p, v, a)
                step_i += 1
                if step_i % every == 0:
                    ts.append(quad.t)
                    ps.append(quad.measured_position())
                    cs.append(led)

        off = np.zeros(3)
        # take-off: a smooth vertical climb to the plan's first point, then settle
        climb = max(1.0, start[2] / self.takeoff_speed_mps)
        t0 = 0.0
        run(climb + 1.0, lambda t: (*_mj_line(ground, start, (t - t0) / climb, climb), off))
        plan_start = quad.t
        v_plan = np.gradient(plan.xyz, plan.t, axis=0)
        a_plan = np.gradient(v_plan, plan.t, axis=0)

        def along_plan(t):
            tp = t - plan_start + plan.t[0]
            k = np.interp
            p = [k(tp, plan.t, plan.xyz[:, j]) for j in range(3)]
            v = [k(tp, plan.t, v_plan[:, j]) for j in range(3)]
            a = [k(tp, plan.t, a_plan[:, j]) for j in range(3)]
            i = min(np.searchsorted(plan.t, tp, side="right") - 1, len(plan.t) - 1)
            return p, v, a, plan.rgb[max(i, 0)]

        run(plan.duration_s, along_plan)
        end = plan.xyz[-1]
        land_from = quad.p.copy()
        touch = np.array([end[0], end[1], 0.0])
        descent = max(1.0, end[2] / self.takeoff_speed_mps)
        t1 = quad.t
        run(descent + 0.5, lambda t: (*_mj_line(land_from, touch, (t - t1) / descent, descent), off))
        return FlightLog(t=np.asarray(ts), xyz=np.asarray(ps), rgb=np.asarray(cs, dtype=float),
                         backend=self.name, plan_start_s=float(plan_start), text=plan.text)


def _mj_line(a: np.ndarray, b: np.ndarray, tau: float, duration: float):
    """Position, velocity and acceleration of a minimum-jerk straight move from a to b at phase tau."""
    tau = min(max(tau, 0.0), 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration
    dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2
    d = b - a
    return a + s * d, ds * d, dds * d
