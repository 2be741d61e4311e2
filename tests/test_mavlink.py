"""The MAVLink backend through the real pymavlink, over real UDP sockets, against the loopback vehicle."""
from __future__ import annotations

import json
import threading

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from painter.drones import FlightLog, flight_metrics  # noqa: E402
from painter.drones.base import DroneError  # noqa: E402
from painter.drones.loopback_mavlink import LoopbackMavlink, enu_to_ned, ned_to_enu  # noqa: E402
from painter.drones.mavlink import MavlinkDrone, parse_led  # noqa: E402
from painter.errors import InputError  # noqa: E402
from painter.plan import plan_text  # noqa: E402
from reader.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def plan_s():
    return plan_text("S", height=0.5, base=0.5)


def _switch_times(t, on):
    return t[1:][np.diff(on.astype(int)) != 0]


def test_world_enu_maps_to_mavlink_ned():
    # world x east, y north, z up; MAVLink local frame north, east, down
    assert enu_to_ned([1.0, 2.0, 3.0]).tolist() == [2.0, 1.0, -3.0]
    assert ned_to_enu(enu_to_ned([0.3, -0.2, 1.5])).tolist() == pytest.approx([0.3, -0.2, 1.5])


def test_fly_s_on_ardupilot_guided_with_relay_led(udp_port, plan_s, tmp_path, capsys):
    x, y, _ = plan_s.xyz[0]
    vehicle = LoopbackMavlink(port=udp_port, autopilot="ardupilot", start=(x, y, 0.0)).start()
    try:
        plan_path, log_path = tmp_path / "s.json", tmp_path / "flight.json"
        plan_s.save(plan_path)
        rc = main(["fly", "--plan", str(plan_path), "--backend", "mavlink", "--connect", f"udp:127.0.0.1:{udp_port}",
                   "--led", "relay:2", "--log", str(log_path), "--json"])
    finally:
        vehicle.stop()
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    log = FlightLog.load(log_path)
    assert out == flight_metrics(plan_s, log) and log.backend == "mavlink"
    assert out["rms_error_m"] <= 0.05
    planned = _switch_times(plan_s.t, plan_s.led_on)
    flown = _switch_times(log.t - log.plan_start_s, log.led_on)
    assert out["led_switches"] == len(planned) == len(flown)
    assert np.max(np.abs(flown - planned)) < 0.15
    # the vehicle's own record: GUIDED (4), armed, relay 2 on and off once each, painted above the ground
    events = [e for _, e in vehicle.events]
    assert "mode 4" in events and "armed" in events and "landed, disarmed" in events
    relay = np.array([h[2].get(2, 0) for h in vehicle.history])
    assert np.count_nonzero(np.diff(relay)) == len(planned)
    lit_z = np.array([h[1][2] for h in vehicle.history])[relay == 1]
    assert lit_z.min() > plan_s.xyz[:, 2].min() - 0.05
    assert not vehicle.armed and vehicle.position[2] < 0.02
    # position targets streamed at >= 10 Hz through the letter
    st = np.array(vehicle.setpoint_times)
    gaps = np.diff(st[(st > st[0] + 1.0) & (st < st[-1] - 1.0)])
    assert np.median(gaps) <= 0.1 and np.percentile(gaps, 95) <= 0.15


def test_px4_offboard_link_cut_lands_and_keeps_the_log(udp_port, plan_s):
    x, y, _ = plan_s.xyz[0]
    vehicle = LoopbackMavlink(port=udp_port, autopilot="px4", start=(x, y, 0.0)).start()

    def cut_after_servo_on():
        stop = threading.Event()
        for _ in range(1500):
            if vehicle.servos.get(9) == 1900:
                stop.wait(1.5)
                vehicle.cut_link()
                return
            stop.wait(0.02)

    watcher = threading.Thread(target=cut_after_servo_on, daemon=True)
    watcher.start()
    try:
        with MavlinkDrone(f"udp:127.0.0.1:{udp_port}", led=parse_led("servo:9")) as drone:
            assert drone.autopilot == "px4"
            log = drone.fly(plan_s)
        watcher.join(timeout=1)
        assert drone.link_lost
        tp = log.t - log.plan_start_s
        assert 1.0 < tp[-1] < plan_s.duration_s
        assert log.led_on.any()  # the LED came on before the cut, and the log kept it
        wait = threading.Event()
        for _ in range(100):
            if not vehicle.armed:
                break
            wait.wait(0.05)
    finally:
        vehicle.stop()
    assert not vehicle.armed and vehicle.position[2] < 0.02
    assert any("lost: landing" in e for _, e in vehicle.events)
    assert any(e == "mode 393216" for _, e in vehicle.events)  # OFFBOARD


def test_no_vehicle_and_bad_options_are_one_line_errors(udp_port, plan_s, tmp_path, capsys):
    with pytest.raises(DroneError):
        with MavlinkDrone(f"udp:127.0.0.1:{udp_port}", heartbeat_timeout_s=0.5):
            pass
    with pytest.raises(InputError):
        parse_led("servo:9:100:5000")
    with pytest.raises(InputError):
        MavlinkDrone(rate_hz=5)
    plan_path = tmp_path / "s.json"
    plan_s.save(plan_path)
    for extra in (["--uri", "udp://127.0.0.1:1"], ["--led", "lamp:1"]):
        rc = main(["fly", "--plan", str(plan_path), "--backend", "mavlink", *extra, "--log", str(tmp_path / "f.json")])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1
    assert not (tmp_path / "f.json").exists()


def test_ardupilot_lands_when_ground_station_heartbeats_stop(udp_port):
    vehicle = LoopbackMavlink(port=udp_port, autopilot="ardupilot", gcs_timeout_s=0.6).start()
    try:
        with MavlinkDrone(f"udp:127.0.0.1:{udp_port}") as drone:
            assert drone.autopilot == "ardupilot"
            drone.set_mode(True)
            drone.command(drone.m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            drone.command(drone.m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0.4)
            assert drone._spin(5.0, lambda: drone._here()[2] > 0.35)
            threading.Event().wait(3.0)  # the ground station goes quiet: no pump, no heartbeat
        assert not vehicle.armed and vehicle.position[2] < 0.02
        assert any(e.startswith("gcs heartbeat lost") for _, e in vehicle.events)
    finally:
        vehicle.stop()


def test_battery_sagging_in_flight_stops_the_plan_and_lands(udp_port, plan_s, tmp_path, capsys):
    """SYS_STATUS voltage below 10.5 V (ArduCopter's BATT_LOW_VOLT) for 1 s in flight: plan stopped, LED off,
    LAND; the vehicle itself, like ArduCopter by default, only reports the voltage."""
    x, y, _ = plan_s.xyz[0]
    vehicle = LoopbackMavlink(port=udp_port, autopilot="ardupilot", start=(x, y, 0.0), drain_v_per_s=0.35).start()
    plan_path, log_path = tmp_path / "s.json", tmp_path / "flight.json"
    plan_s.save(plan_path)
    try:
        rc = main(["fly", "--plan", str(plan_path), "--backend", "mavlink", "--connect", f"udp:127.0.0.1:{udp_port}",
                   "--led", "relay:2", "--log", str(log_path), "--json"])
    finally:
        vehicle.stop()
    captured = capsys.readouterr()
    assert rc == 1
    err = captured.err.strip().splitlines()
    assert "low battery" in err[-1] and "below 10.50 V" in err[-1]
    assert json.loads(captured.out.strip().splitlines()[-1])["aborted"].startswith("low battery")
    log = FlightLog.load(log_path)
    assert log.aborted.startswith("low battery")
    relay = np.array([h[2].get(2, 0) for h in vehicle.history])
    hist_t = np.array([h[0] for h in vehicle.history])
    t_land = next(t for t, e in vehicle.events if e == "land")
    assert relay[hist_t < t_land].max() == 1  # it had been painting
    assert relay[-1] == 0 and relay[hist_t > t_land + 0.2].max() == 0  # LED off for the descent
    t_on = hist_t[np.argmax(relay == 1)]
    assert t_land - t_on < plan_s.duration_s - 1.0  # cut short, well before the letter's end
    assert not vehicle.armed and vehicle.position[2] < 0.02
    assert "landed, disarmed" in [e for _, e in vehicle.events]
    assert not [e for _, e in vehicle.events if "lost" in e]
