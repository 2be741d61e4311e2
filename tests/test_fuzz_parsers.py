"""Every parser, fed random and mutated input, either returns a valid object or raises InputError (one line).

Never another exception: a garbled file must give the user a clear message, not a traceback.
"""
import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from painter.errors import InputError
from painter.glove import ImuRecording, parse_recording_csv
from painter.plan import FlightPlan, plan_text
from reader.alarms import read_alarms
from reader.camera import Camera
from reader.conditions import Conditions

EXAMPLES = 300
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

_PLAN = json.dumps(plan_text("L").to_json())
_CAMERA = json.dumps(Camera().to_json())
_CONDITIONS = json.dumps(Conditions().to_json())
_CSV = "".join(f"{a},{b},{c}\n" for a, b, c in np.random.default_rng(0).integers(-20000, 20000, (40, 3)))
_ALARMS = "".join(json.dumps({"id": f"a{i}", "time": i, "station": "s", "message": "SOS", "rule": "SOS",
                              "confidence": 0.9, "evidence": None}) + "\n" for i in range(3))

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=5),
    max_leaves=20)


def mutated(text: str):
    """Valid text cut short, with bytes replaced, or with a span deleted: what a torn or garbled file looks like."""
    n = len(text)
    return st.one_of(
        st.integers(0, n).map(lambda k: text[:k]),
        st.tuples(st.integers(0, n - 1), st.characters()).map(lambda a: text[:a[0]] + a[1] + text[a[0] + 1:]),
        st.tuples(st.integers(0, n), st.integers(0, 50)).map(lambda a: text[:a[0]] + text[a[0] + a[1]:]),
    )


def _parsed_or_one_line_error(parse, *args):
    """What `parse` returns, or None when it raised an InputError (which must be one line)."""
    try:
        return parse(*args)
    except InputError as e:
        assert "\n" not in str(e)
        return None


def _json_or_input_error(text, build):
    try:
        d = json.loads(text)
    except ValueError:
        return
    _parsed_or_one_line_error(build, d)


@FUZZ
@given(mutated(_PLAN))
def test_plan_json_mutated(text):
    _json_or_input_error(text, lambda d: FlightPlan.from_json(d, "plan.json"))


@FUZZ
@given(json_values)
def test_plan_json_random(value):
    _json_or_input_error(json.dumps(value), lambda d: FlightPlan.from_json(d, "plan.json"))


@FUZZ
@given(st.one_of(mutated(_CAMERA), json_values.map(json.dumps)))
def test_camera_json(text):
    _json_or_input_error(text, lambda d: Camera.from_json(d, "cam.json"))


@FUZZ
@given(st.one_of(mutated(_CONDITIONS), json_values.map(json.dumps)))
def test_conditions_json(text):
    _json_or_input_error(text, lambda d: Conditions.from_json(d, "conditions.json"))


@FUZZ
@given(st.one_of(mutated(_CSV), st.text(max_size=300)))
def test_recording_csv(text):
    accel = _parsed_or_one_line_error(parse_recording_csv, text, "s_1.csv")
    if accel is None:
        return
    assert accel.ndim == 2 and accel.shape[1] == 3 and np.all(np.abs(accel) <= 2.0)
    ImuRecording(accel=accel)


@FUZZ
@given(st.one_of(mutated(_ALARMS), st.text(max_size=200)))
def test_alarm_jsonl(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("alarms") / "alarms.jsonl"
    p.write_text(text)
    alarms = _parsed_or_one_line_error(read_alarms, p)
    if alarms is None:
        return
    assert all(a.id for a in alarms)


def test_a_torn_last_alarm_line_keeps_every_complete_alarm(tmp_path):
    p = tmp_path / "alarms.jsonl"
    p.write_text(_ALARMS + _ALARMS.splitlines()[0][:17])
    assert [a.id for a in read_alarms(p)] == ["a0", "a1", "a2"]


_LINES = ["16384,-200,300", "1200,-30,16000,120,-4,7,612", "0.01,0.98,0.1,512", "1,2,3,4,5,6"]
_STREAM_TIMED = "t,Ax,Ay,Az,Gx,Gy,Gz\n" + "".join(f"{i / 54:.4f},0.01,0.02,0.99,1.5,-2.0,0.3\n" for i in range(30))
_STREAM_RAW = "".join(f"{a},{b},{c},{a // 100},{b // 100},{c // 100}\n"
                      for a, b, c in np.random.default_rng(1).integers(-20000, 20000, (30, 3)))


@FUZZ
@given(st.one_of(st.sampled_from(_LINES).flatmap(mutated), st.text(max_size=80)), st.sampled_from(["raw", "g"]))
def test_glove_line(line, units):
    from painter.glovesource import parse_line

    parsed = parse_line(line, units)  # a garbled line is None (skipped and counted), never an exception
    if parsed is not None:
        accel, gyro, flex = parsed
        assert accel.shape == (3,) and np.all(np.isfinite(accel))
        assert gyro is None or (gyro.shape == (3,) and np.all(np.isfinite(gyro)))
        assert flex is None or np.isfinite(flex)


@FUZZ
@given(st.one_of(mutated(_STREAM_TIMED), mutated(_STREAM_RAW), st.text(max_size=200)))
def test_stream_csv(text):
    from painter.glove import parse_stream

    rec = _parsed_or_one_line_error(parse_stream, text, "imu_data.csv")
    if rec is None:
        return
    assert len(rec) >= 2 and rec.rate_hz > 0 and np.all(np.isfinite(rec.accel))
