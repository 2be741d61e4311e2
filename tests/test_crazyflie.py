"""The Crazyflie backend through the real cflib, over real UDP sockets, against the loopback Crazyflie."""
from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from painter.drones import FlightLog, flight_metrics
from painter.drones.base import DroneError
from painter.drones.crazyflie import CrazyflieDrone, fit_pieces
from painter.drones.loopback_crazyflie import LoopbackCrazyflie
from painter.plan import plan_text
from reader.cli import main

pytest.importorskip("cflib")


@pytest.fixture(scope="module")
def plan_s():
    return plan_text("S", height=0.5, base=0.5)


@pytest.fixture
def vehicle(udp_port, plan_s):
    x, y, _ = plan_s.xyz[0]
    v = LoopbackCrazyflie(port=udp_port, start=(x, y, 0.0)).start()
    yield v
    v.stop()


def _switch_times(t, on):
    return t[1:][np.diff(on.astype(int)) != 0]


def test_pieces_follow_the_plan_and_fit_the_trajectory_memory(plan_s):
    pieces = fit_pieces(plan_s)
    assert 132 * len(pieces) <= 4096
    assert sum(p[0] for p in pieces) == pytest.approx(plan_s.duration_s, abs=1e-6)
    start, worst = plan_s.t[0], 0.0
    for d, cx, cy, cz, _ in pieces:
        inside = (plan_s.t >= start) & (plan_s.t <= start + d)
        tau = plan_s.t[inside] - start
        got = np.column_stack([np.polyval(c[::-1], tau) for c in (cx, cy, cz)])
        worst = max(worst, float(np.max(np.linalg.norm(got - plan_s.xyz[inside], axis=1))))
        start += d
    assert worst < 0.005


def test_fly_s_through_cflib_matches_plan_and_switches_led(vehicle, plan_s, tmp_path, capsys):
    plan_path, log_path = tmp_path / "s.json", tmp_path / "flight.json"
    plan_s.save(plan_path)
    rc = main(["fly", "--plan", str(plan_path), "--backend", "crazyflie", "--uri",
               f"udp://127.0.0.1:{vehicle.port}", "--log", str(log_path), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("duration_s", "rms_error_m", "max_error_m", "max_speed_mps", "max_accel_mps2", "led_switches"):
        assert key in out
    assert out["rms_error_m"] <= 0.05
    log = FlightLog.load(log_path)
    assert log.backend == "crazyflie"
    assert out == flight_metrics(plan_s, log)
    # LED on where the stroke starts, off where it ends, on the telemetry clock
    planned = _switch_times(plan_s.t, plan_s.led_on)
    flown = _switch_times(log.t - log.plan_start_s, log.led_on)
    assert out["led_switches"] == len(planned) == len(flown)
    assert np.max(np.abs(flown - planned)) < 0.15  # within the stroke-end hold
    # and the vehicle itself showed it (its own record), and is back on the ground with motors off
    t_up = next(t for t, e in vehicle.events if e == "takeoff")
    hist = [h for h in vehicle.history if h[0] >= t_up]  # (before take-off it showed its boot animation)
    hist_t = np.array([h[0] for h in hist])
    lit = np.array([max(h[2]) > 0 for h in hist])
    assert len(_switch_times(hist_t, lit)) == len(planned)
    assert vehicle.position[2] < 0.02 and not vehicle.motors_on
    assert any(e == "trajectory 1" for _, e in vehicle.events)


def cut_after_start(vehicle, marker: str, seconds: float) -> threading.Thread:
    """Cut the vehicle's link `seconds` after its event log shows `marker` (the plan has started)."""
    def watch():
        stop = threading.Event()
        for _ in range(1000):
            if any(e.startswith(marker) for _, e in list(vehicle.events)):
                stop.wait(seconds)
                vehicle.cut_link()
                return
            stop.wait(0.02)
    th = threading.Thread(target=watch, daemon=True)
    th.start()
    return th


def test_link_cut_mid_flight_lands_and_keeps_the_log(vehicle, plan_s, tmp_path):
    watcher = cut_after_start(vehicle, "trajectory", 2.0)
    with CrazyflieDrone(f"udp://127.0.0.1:{vehicle.port}", cache_dir=tmp_path / "cache") as drone:
        log = drone.fly(plan_s)
    watcher.join(timeout=1)
    assert drone.link_lost
    tp = log.t - log.plan_start_s
    assert 1.5 < tp[-1] < plan_s.duration_s  # the log keeps what came before the cut, and stops there
    wait = threading.Event()
    for _ in range(100):  # the vehicle lands by itself
        if not vehicle.motors_on:
            break
        wait.wait(0.05)
    assert not vehicle.motors_on and vehicle.position[2] < 0.02
    assert [e for _, e in vehicle.events if e.startswith("link lost")]


def test_toc_cache_is_written_by_crc_and_reused(vehicle, tmp_path):
    cache = tmp_path / "cache"
    with CrazyflieDrone(f"udp://127.0.0.1:{vehicle.port}", cache_dir=cache) as drone:
        pf = drone.preflight()
    files = sorted(p.name for p in cache.glob("*.json"))
    assert len(files) == 2  # the log and the parameter TOC, each under its CRC
    assert pf.battery_v > 3.5 and pf.estimator_ok and pf.armable and not pf.armed
    with CrazyflieDrone(f"udp://127.0.0.1:{vehicle.port}", cache_dir=cache) as drone:
        assert drone.cf.log.toc.get_element_by_complete_name("stateEstimate.z") is not None
        assert drone.cf.param.toc.get_element_by_complete_name("ring.effect") is not None
    assert sorted(p.name for p in cache.glob("*.json")) == files


def test_nobody_listening_is_a_one_line_error(udp_port, tmp_path, plan_s, capsys):
    plan_path = tmp_path / "s.json"
    plan_s.save(plan_path)
    with pytest.raises(DroneError):
        with CrazyflieDrone(f"udp://127.0.0.1:{udp_port}", cache_dir=tmp_path, connect_timeout_s=2):
            pass
    rc = main(["fly", "--plan", str(plan_path), "--backend", "crazyflie", "--uri", "bluetooth://x",
               "--log", str(tmp_path / "f.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--uri" in err[0]
    assert not (tmp_path / "f.json").exists()


def test_sitl_served_vehicle_lands_on_ctrl_c_mid_flight(udp_port, plan_s, tmp_path):
    """`dronelight sitl crazyflie` serves it; `dronelight fly` flies it; Ctrl-C on fly lands it, then closes."""
    import signal
    import subprocess
    import sys
    import time

    plan_path, log_path = tmp_path / "s.json", tmp_path / "flight.json"
    plan_s.save(plan_path)
    x, y, _ = plan_s.xyz[0]
    def ctrl_c_works():  # a shell that starts CI in the background hands its children SIGINT ignored
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    sitl = subprocess.Popen([sys.executable, "-m", "reader.cli", "sitl", "crazyflie", "--port", str(udp_port),
                             "--start", f"{x},{y},0", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=ctrl_c_works)
    fly = None
    try:
        deadline = time.monotonic() + 20
        while "udp://" not in (sitl.stderr.readline() or ""):
            assert time.monotonic() < deadline and sitl.poll() is None, "sitl did not start"
        fly = subprocess.Popen([sys.executable, "-m", "reader.cli", "fly", "--plan", str(plan_path), "--backend",
                                "crazyflie", "--uri", f"udp://127.0.0.1:{udp_port}", "--log", str(log_path)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=ctrl_c_works)
        while "painting" not in (fly.stderr.readline() or "painting"):
            pass
        assert fly.poll() is None, "the flight never started"
        time.sleep(1.5)
        fly.send_signal(signal.SIGINT)
        _, err = fly.communicate(timeout=20)
        sitl.send_signal(signal.SIGINT)
        out, _ = sitl.communicate(timeout=10)
    finally:
        for proc in (sitl, fly):
            if proc is not None:
                proc.kill()
    assert fly.returncode == 130 and "interrupted" in err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["vehicle"] == "crazyflie" and summary["port"] == udp_port
    events = summary["events"]
    assert events.index("takeoff") < events.index("land")  # a commanded landing, not the link-loss failsafe
    assert "landed" in events and not [e for e in events if e.startswith("link lost")]
    assert summary["position"][2] < 0.02
    assert not log_path.exists()  # no partial output


def test_sitl_battery_drain_makes_fly_land_and_exit_1(udp_port, plan_s, tmp_path):
    """`dronelight sitl crazyflie --battery-drain` sags under load; `dronelight fly` lands it and says why."""
    import subprocess
    import sys
    import time

    plan_path, log_path = tmp_path / "s.json", tmp_path / "flight.json"
    plan_s.save(plan_path)
    x, y, _ = plan_s.xyz[0]
    sitl = subprocess.Popen([sys.executable, "-m", "reader.cli", "sitl", "crazyflie", "--port", str(udp_port),
                             "--start", f"{x},{y},0", "--battery-drain", "0.3", "--duration", "40"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while "udp://" not in (sitl.stderr.readline() or ""):
            assert time.monotonic() < deadline and sitl.poll() is None, "sitl did not start"
        fly = subprocess.run([sys.executable, "-m", "reader.cli", "fly", "--plan", str(plan_path), "--backend",
                              "crazyflie", "--uri", f"udp://127.0.0.1:{udp_port}", "--log", str(log_path), "--json"],
                             capture_output=True, text=True, timeout=60)
    finally:
        sitl.kill()
    assert fly.returncode == 1, fly.stderr
    assert "low battery" in fly.stderr and "landed" in fly.stderr
    assert "battery" in json.loads(fly.stdout.strip().splitlines()[-1])["aborted"]
    assert "battery" in FlightLog.load(log_path).aborted  # the log keeps what was flown, and why it stopped


def test_low_battery_fails_preflight_and_emergency_stop_locks(udp_port, tmp_path):
    vehicle = LoopbackCrazyflie(port=udp_port, battery_v=3.3).start()
    try:
        with CrazyflieDrone(f"udp://127.0.0.1:{udp_port}", cache_dir=tmp_path) as drone:
            with pytest.raises(DroneError, match="battery"):
                drone.check()
            drone.emergency_stop()
            for _ in range(50):
                if vehicle.locked:
                    break
                threading.Event().wait(0.02)
            threading.Event().wait(0.15)  # cflib caches the supervisor bits for 0.1 s
            assert drone.preflight().armable is False  # locked until rebooted
    finally:
        vehicle.stop()
    assert vehicle.locked and not vehicle.motors_on


@pytest.mark.parametrize("param_latency_s", [0.0, 0.25], ids=["fast link", "slow parameter writes"])
def test_battery_sagging_in_flight_stops_the_plan_and_lands(udp_port, plan_s, tmp_path, capsys, param_latency_s):
    """The loopback battery drains under load; below pm.lowVoltage for 1 s, the plan stops, LED off, landed.

    cflib sends a parameter write only once the one before it is answered, while commander packets go out at
    once: with slow parameter answers a land sent straight after the LED-off would descend painting."""
    x, y, _ = plan_s.xyz[0]
    vehicle = LoopbackCrazyflie(port=udp_port, start=(x, y, 0.0), drain_v_per_s=0.2,
                                param_latency_s=param_latency_s).start()
    plan_path, log_path = tmp_path / "s.json", tmp_path / "flight.json"
    plan_s.save(plan_path)
    try:
        rc = main(["fly", "--plan", str(plan_path), "--backend", "crazyflie", "--uri",
                   f"udp://127.0.0.1:{vehicle.port}", "--log", str(log_path), "--json"])
    finally:
        vehicle.stop()
    captured = capsys.readouterr()
    assert rc == 1
    err = captured.err.strip().splitlines()
    assert "low battery" in err[-1] and "below 3.20 V" in err[-1]  # the firmware's pm.lowVoltage
    assert json.loads(captured.out.strip().splitlines()[-1])["aborted"].startswith("low battery")
    log = FlightLog.load(log_path)
    assert log.aborted.startswith("low battery")
    events = dict((e, t) for t, e in vehicle.events)
    t_traj, t_land = events["trajectory 1"], events["land"]
    assert 0.5 < t_land - t_traj < plan_s.duration_s - 1.0  # cut short, well before the letter's end
    assert "landed" in events and not [e for e in events if e.startswith("link lost")]
    after = [h for h in vehicle.history if h[0] >= t_land]
    assert after and not any(max(h[2]) > 0 for h in after)  # the LED stayed off from the landing on
    assert any(max(h[2]) > 0 for h in vehicle.history if t_traj <= h[0] < t_land)  # it had been painting
    assert vehicle.position[2] < 0.02 and not vehicle.motors_on
