"""The data objects that cross files survive a round trip through the file unchanged, and refuse bad files."""
import json

import numpy as np
import pytest

from painter.drones import FlightLog
from painter.errors import InputError
from painter.glove import ImuRecording, load_recording, write_recording
from painter.glyphs import Glyph, glyph
from painter.plan import FlightPlan, plan_text
from reader.alarms import Alarm, read_alarms, JsonlSink
from reader.camera import Camera
from reader.cnn import Reading


def test_imu_recording_json_roundtrip(tmp_path):
    rng = np.random.default_rng(1)
    rec = ImuRecording(accel=rng.normal(0, 1, (60, 3)), gyro=rng.normal(0, 50, (60, 3)), rate_hz=52.5,
                       label="K", source="test")
    rec.save(tmp_path / "r.json")
    back = ImuRecording.load(tmp_path / "r.json")
    np.testing.assert_array_equal(back.accel, rec.accel)
    np.testing.assert_array_equal(back.gyro, rec.gyro)
    assert (back.rate_hz, back.label) == (52.5, "K")


def test_recording_csv_roundtrip_is_lossless_in_counts(tmp_path):
    counts = np.random.default_rng(2).integers(-32768, 32767, (50, 3))
    rec = ImuRecording(accel=counts / 16384.0, label="S")
    write_recording(tmp_path / "s_7.csv", rec)
    back = load_recording(tmp_path / "s_7.csv")
    np.testing.assert_array_equal(back.to_raw_counts(), counts)
    assert back.label == "S"


def test_flight_plan_json_roundtrip_and_keys(tmp_path):
    plan = plan_text("SO")
    plan.save(tmp_path / "p.json")
    d = json.loads((tmp_path / "p.json").read_text())
    assert {"t", "xyz", "rgb", "text", "limits"} <= set(d)
    assert {"v_max", "a_max"} <= set(d["limits"])
    back = FlightPlan.load(tmp_path / "p.json")
    np.testing.assert_array_equal(back.t, plan.t)
    np.testing.assert_array_equal(back.xyz, plan.xyz)
    np.testing.assert_array_equal(back.rgb, plan.rgb)
    assert back.text == "SO" and back.limits == plan.limits and back.chars == plan.chars


def test_flight_log_json_roundtrip(tmp_path):
    rng = np.random.default_rng(3)
    log = FlightLog(t=np.arange(10) / 100, xyz=rng.normal(size=(10, 3)), rgb=rng.uniform(size=(10, 3)),
                    backend="sim", plan_start_s=1.25, text="S")
    log.save(tmp_path / "f.json")
    assert {"t", "xyz", "rgb", "backend"} <= set(json.loads((tmp_path / "f.json").read_text()))
    back = FlightLog.load(tmp_path / "f.json")
    np.testing.assert_array_equal(back.xyz, log.xyz)
    np.testing.assert_array_equal(back.rgb, log.rgb)
    assert (back.backend, back.plan_start_s) == ("sim", 1.25)


def test_camera_glyph_reading_alarm_roundtrip(tmp_path):
    cam = Camera(width=640, height=480, hfov_deg=70, distortion=(0.1, -0.01, 0.001, 0.0), position=(1, -5, 2))
    cam.save(tmp_path / "c.json")
    assert Camera.load(tmp_path / "c.json") == cam

    g = glyph("K")
    back = Glyph.from_json(json.loads(json.dumps(g.to_json())))
    assert back.name == "K" and all(np.array_equal(a, b) for a, b in zip(back.strokes, g.strokes))

    r = Reading("S", 0.97, (("S", 0.97), ("5", 0.02)), (10, 20, 30, 40))
    assert Reading.from_json(json.loads(json.dumps(r.to_json()))) == r

    a = Alarm("abc", 12.5, "st", "SOS", "SOS", 0.91, "/tmp/e.png")
    sink = JsonlSink(tmp_path / "alarms.jsonl")
    assert sink.emit(a) and not sink.emit(a)  # the same id is written once
    assert read_alarms(tmp_path / "alarms.jsonl") == [a]


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.pop("limits"), "lacks key"),
    (lambda d: d["xyz"].__setitem__(5, [0.0, 0.0, 9.0]), "flight volume"),
    (lambda d: d["t"].__setitem__(3, d["t"][2]), "increase"),
    (lambda d: d["xyz"].__setitem__(5, "x"), "numbers"),
])
def test_plan_edited_by_hand_is_refused(tmp_path, edit, message):
    d = plan_text("L").to_json()
    edit(d)
    (tmp_path / "p.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match=message):
        FlightPlan.load(tmp_path / "p.json")


def test_plan_too_fast_for_its_limits_is_refused(tmp_path):
    d = plan_text("L").to_json()
    d["limits"]["v_max"] = 0.1
    (tmp_path / "p.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match="v_max"):
        FlightPlan.load(tmp_path / "p.json")
