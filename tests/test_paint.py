"""`dronelight paint`: glove gestures replayed from a folder, recognised, planned and flown one by one."""
from __future__ import annotations

import json

import pytest

from painter.drones import FlightLog
from painter.glove import load_folder, write_recording
from painter.glovesim import synthetic_dataset, synthetic_non_gestures
from reader.cli import main


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A small model trained on simulated users, and a replay folder of new simulated gestures + a non-gesture."""
    from painter.gesture import train_rf

    root = tmp_path_factory.mktemp("paint")
    model = train_rf(synthetic_dataset("SOL", users=3, per_user=2, seed=1), n_estimators=40,
                     negatives=synthetic_non_gestures(6, seed=2))
    model_path = root / "gesture.skops"
    model.save(model_path)
    glove = root / "glove"
    glove.mkdir()
    for k, rec in enumerate(synthetic_dataset("SOL", users=1, per_user=1, seed=7)):
        write_recording(glove / f"{rec.label}_{k + 1}.csv", rec)
    write_recording(glove / "L_9.csv", synthetic_non_gestures(1, seed=9)[0])  # labelled by name only
    return model_path, glove


def test_paint_replay_recognises_each_gesture_and_flies_them_in_turn(session, tmp_path, capsys):
    from painter.gesture import GestureModel

    model_path, glove = session
    logs = tmp_path / "logs"
    rc = main(["paint", "--glove", f"replay:{glove}", "--backend", "sim", "--model", str(model_path),
               "--log-dir", str(logs), "--json"])
    captured = capsys.readouterr()
    assert rc == 0
    summary = json.loads(captured.out.strip().splitlines()[-1])
    expected = [label for label, _ in GestureModel.load(model_path).predict(load_folder(glove))]
    assert summary["gestures"] == len(expected) == 4
    assert summary["recognised"] == expected  # in name order, '-' for a rejected one
    assert summary["rejected"] == expected.count("-")
    assert summary["flights"] == len(expected) - expected.count("-") == len(summary["flown"]) >= 1
    flown = [label for label in expected if label != "-"]
    files = sorted(logs.glob("*.json"))
    assert [FlightLog.load(f).text for f in files] == flown
    assert all(f["rms_error_m"] <= 0.05 and f["led_switches"] >= 2 for f in summary["flown"])
    lines = [ln for ln in captured.err.splitlines() if ln.startswith("gesture ")]
    assert len(lines) == len(expected)
    for line, label in zip(lines, expected):
        assert ("not a gesture" in line) == (label == "-")
        if label != "-":
            assert f": {label} (" in line and "RMS" in line


def test_paint_flies_nothing_for_a_clasp_held_longer_than_a_gesture_and_says_why(session, tmp_path, capsys):
    import numpy as np

    from painter.glove import ImuRecording

    model_path, _ = session
    glove = tmp_path / "glove"
    glove.mkdir()
    rng = np.random.default_rng(0)
    held = ImuRecording(accel=np.array([-0.4, 0.05, 0.8]) + rng.normal(0, 0.05, (1000, 3)), rate_hz=50.0)
    write_recording(glove / "S_1.csv", held)  # 20 s of a clasped hand
    rc = main(["paint", "--glove", f"replay:{glove}", "--backend", "sim", "--model", str(model_path),
               "--log-dir", str(tmp_path / "logs"), "--json"])
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert rc == 0 and summary["rejected"] == 1 and summary["flights"] == 0
    assert not list((tmp_path / "logs").glob("*.json"))
    assert "gesture 1: not a gesture (20.0 s, longer than a gesture (6 s)), skipped" in captured.err


def test_a_glove_sending_the_other_units_is_named_once_and_the_units_option_reads_it(session, tmp_path, capsys):
    """A glove stream in g replayed as raw counts (the default) reads 1/16384 g: `paint` says once which
    units the numbers look like; with `--units g` it says nothing and cuts the clasped gesture as before."""
    from painter.glovesim import random_user, simulate_gesture
    import numpy as np

    model_path, _ = session
    rng = np.random.default_rng(4)
    rec = simulate_gesture("O", random_user(rng), rng)
    rest = [f"{x:.4f},{y:.4f},{z:.4f},100" for x, y, z in np.tile(rec.accel[0], (30, 1))]
    moving = [f"{x:.4f},{y:.4f},{z:.4f},900" for x, y, z in rec.accel]
    stream = tmp_path / "glove_in_g.csv"
    stream.write_text("\n".join(rest + moving + rest) + "\n")
    for units, warned in ((None, True), ("g", False)):
        args = ["paint", "--glove", f"replay:{stream}", "--backend", "sim", "--model", str(model_path), "--json"]
        rc = main(args + (["--units", units] if units else []))
        captured = capsys.readouterr()
        summary = json.loads(captured.out.strip().splitlines()[-1])
        assert rc == 0 and summary["gestures"] == 1
        notes = [ln for ln in captured.err.splitlines() if "are its units 'g'?" in ln]
        assert len(notes) == (1 if warned else 0), captured.err
        if warned:
            assert "e-05 g at the median" in notes[0]  # 1 g / 16384
            # and the gesture is no gesture, whatever the model: this random forest read it as L and flew it
            assert summary["rejected"] == 1 and summary["flights"] == 0
            assert "gesture 1: not a gesture (it reads" in captured.err and "a glove on a hand about 1 g" in captured.err


def test_paint_bad_sources_are_one_line_errors(session, tmp_path, capsys):
    model_path, _ = session
    for spec in ("bogus:1", f"replay:{tmp_path / 'nothing'}", "udp:"):
        rc = main(["paint", "--glove", spec, "--backend", "sim", "--model", str(model_path)])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and ("glove" in err[0] or "nothing" in err[0]), (spec, err)
    rc = main(["paint", "--glove", "replay:x", "--backend", "sim", "--uri", "udp://127.0.0.1:1"])
    assert rc == 2


def _paint_on(vehicle, session, udp_port, capsys):
    """`dronelight paint` of the replay folder on a started loopback Crazyflie (stopped after); (rc, output)."""
    model_path, glove = session
    try:
        rc = main(["paint", "--glove", f"replay:{glove}", "--backend", "crazyflie", "--uri",
                   f"udp://127.0.0.1:{udp_port}", "--model", str(model_path), "--json"])
        return rc, capsys.readouterr()
    finally:
        vehicle.stop()


def test_ctrl_c_during_a_live_flight_lands_and_closes(session, udp_port, capsys):
    import os
    import signal
    import threading

    from painter.drones.loopback_crazyflie import LoopbackCrazyflie

    vehicle = LoopbackCrazyflie(port=udp_port).start()

    def interrupt_when_painting():
        wait = threading.Event()
        for _ in range(2000):
            if any(e.startswith("trajectory") for _, e in list(vehicle.events)):
                wait.wait(1.0)
                os.kill(os.getpid(), signal.SIGINT)  # what Ctrl-C does: a real signal, which also wakes a
                return                              # main thread blocked in a wait (interrupt_main does not)
            wait.wait(0.02)

    threading.Thread(target=interrupt_when_painting, daemon=True).start()
    # Ctrl-C raises KeyboardInterrupt even where CI was started in the background (SIGINT then ignored)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        rc, captured = _paint_on(vehicle, session, udp_port, capsys)
    finally:
        signal.signal(signal.SIGINT, before)
    assert rc == 130 and "interrupted" in captured.err
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["flights"] == 0 and summary["gestures"] >= 1  # the interrupted flight is not counted
    events = [e for _, e in vehicle.events]
    assert "land" in events and "landed" in events and not [e for e in events if e.startswith("link lost")]
    assert not vehicle.motors_on and vehicle.position[2] < 0.02


def test_a_low_battery_landing_ends_the_session_and_says_why(session, udp_port, capsys):
    """The battery sags during the first letter: that flight lands, no later gesture is flown, exit 1."""
    from painter.drones.loopback_crazyflie import LoopbackCrazyflie

    vehicle = LoopbackCrazyflie(port=udp_port, drain_v_per_s=0.25).start()
    rc, captured = _paint_on(vehicle, session, udp_port, capsys)
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert rc == 1, captured.err
    assert "battery" in summary["aborted"] and summary["flights"] == 1
    assert "battery" in summary["flown"][0]["aborted"]
    assert "ABORTED" in captured.err
    assert not vehicle.motors_on and vehicle.position[2] < 0.02
