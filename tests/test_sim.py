"""The simulated quadrotor: tracks a plan to the centimetre, worse in gusts, seeded, with take-off and landing."""
import json
import subprocess
import sys

import numpy as np
import pytest

from painter.drones import FlightLog, flight_metrics
from painter.drones.sim import GRAVITY, Quadrotor, QuadrotorParams, SimDrone
from painter.errors import InputError
from painter.plan import plan_text


@pytest.fixture(scope="module")
def plan():
    return plan_text("Z")


@pytest.fixture(scope="module")
def calm(plan):
    return SimDrone(wind_mps=0.0, seed=3).fly(plan)


def test_tracks_the_plan_without_and_with_gusts(plan, calm):
    m0 = flight_metrics(plan, calm)
    gusty = SimDrone(wind_mps=0.5, seed=3).fly(plan)
    m1 = flight_metrics(plan, gusty)
    assert m0["rms_error_m"] <= 0.02 and m1["rms_error_m"] <= 0.05
    assert m0["max_error_m"] >= m0["rms_error_m"] > 0
    assert np.linalg.norm(gusty.xyz - calm.xyz, axis=1).max() > 0.005  # the gusts push it about
    assert m0["max_speed_mps"] <= plan.limits["v_max"] * 1.2


def test_log_at_100_hz_with_the_plans_led_and_ground_at_both_ends(plan, calm):
    assert np.allclose(np.diff(calm.t), 0.01)
    assert calm.led_switches() == np.count_nonzero(np.diff(plan.led_on.astype(int)))
    assert calm.xyz[0, 2] < 0.02 and calm.xyz[-1, 2] < 0.05  # take-off from and landing on the ground
    assert calm.plan_start_s > 1.0 and calm.t[-1] > calm.plan_start_s + plan.duration_s
    assert not calm.led_on[calm.t < calm.plan_start_s].any()  # dark during take-off


def test_seeded(plan, calm):
    again = SimDrone(wind_mps=0.0, seed=3).fly(plan)
    other = SimDrone(wind_mps=0.0, seed=4).fly(plan)
    np.testing.assert_array_equal(again.xyz, calm.xyz)
    assert not np.array_equal(other.xyz, calm.xyz)


def test_thrust_and_tilt_limits_hold_on_a_wild_setpoint():
    params = QuadrotorParams()
    q = Quadrotor((0, 0, 1.0), params, 0.0, 0)
    acc = []
    for _ in range(300):
        q.step(0.002, (20.0, 0.0, 1.0))
        acc.append(q.a.copy())
    acc = np.array(acc)
    tilt = np.degrees(np.arctan2(np.linalg.norm(acc[:, :2], axis=1), acc[:, 2] + GRAVITY))
    assert tilt.max() <= params.max_tilt_deg + 0.5
    assert (acc[:, 2] + GRAVITY).max() <= params.max_thrust_g * GRAVITY + 1e-6
    assert q.v[0] > 0.5  # it does set off towards the setpoint


def test_flight_log_refuses_a_garbled_file(tmp_path, calm):
    d = calm.to_json()
    d["t"][5] = d["t"][4]
    (tmp_path / "f.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match="increase"):
        FlightLog.load(tmp_path / "f.json")


def test_fly_cli_prints_the_metrics(tmp_path, plan):
    plan.save(tmp_path / "p.json")
    cli = [sys.executable, "-c", "import sys; from reader.cli import main; sys.exit(main())"]
    out = subprocess.run(cli + ["fly", "--plan", str(tmp_path / "p.json"), "--backend", "sim", "--log",
                                str(tmp_path / "f.json"), "--wind", "0.3", "--seed", "1", "--json"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    m = json.loads(out.stdout.strip().splitlines()[-1])
    assert {"duration_s", "rms_error_m", "max_error_m", "max_speed_mps", "max_accel_mps2"} <= set(m)
    assert m["rms_error_m"] < 0.05 and FlightLog.load(tmp_path / "f.json").backend == "sim"
