"""End to end: the demo as a user runs it, through the installed CLI, on the shipped models."""
import json
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

DRONELIGHT = [sys.executable, "-m", "reader.cli"]


@pytest.mark.slow
def test_demo_paints_reads_and_raises_the_sos_alarm(tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([*DRONELIGHT, "demo", "--text", "SOS", "--out", str(out), "--seed", "0", "--json"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert {"text_in", "gestures", "read", "alarm", "alarm_rule", "seconds"} <= set(res)
    assert res["gestures"] == ["S", "O", "S"]
    assert res["read"] == "SOS"
    assert res["alarm"] is True and res["alarm_rule"] == "SOS"
    alarms = [json.loads(line) for line in (out / "alarms.jsonl").read_text().splitlines()]
    assert len(alarms) == 1
    assert {"id", "time", "station", "message", "rule", "confidence", "evidence"} <= set(alarms[0])
    assert alarms[0]["message"] == "SOS" and Path(alarms[0]["evidence"]).exists()
    # one composite per painted letter, each with light in it, and the whole flight
    for i in range(3):
        img = cv2.imread(str(out / f"composite_{i}.png"))
        assert img is not None and img.max() > 150
    cap = cv2.VideoCapture(str(out / "flight.mp4"))
    assert cap.isOpened() and cap.get(cv2.CAP_PROP_FRAME_COUNT) > 30 * 20
    assert cv2.imread(str(out / "composite.png")).shape == (720, 1280, 3)


@pytest.mark.parametrize("args, names", [
    (["demo", "--text", "#!", "--out", "{tmp}/d"], "cannot paint"),
    (["plan", "--text", "S", "--out", "{tmp}/p.json", "--height", "9"], "flight volume"),
    (["fly", "--plan", "{tmp}/missing.json", "--backend", "sim", "--log", "{tmp}/l.json"], "missing.json"),
    (["read", "{tmp}/nothing.png"], "nothing.png"),
    (["plan", "--text"], "argument"),
])
def test_bad_input_is_one_line_on_stderr_and_exit_2(tmp_path, args, names):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    p = subprocess.run([*DRONELIGHT, *args], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0] and "Traceback" not in p.stderr
    assert not (tmp_path / "p.json").exists() and not (tmp_path / "l.json").exists()
