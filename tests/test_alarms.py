"""Alarm rules, the JSONL log, and MQTT delivery through a real mosquitto (including a broker restart)."""
from __future__ import annotations

import json

import pytest

from reader.alarms import Alarm, JsonlSink, MqttSink, alarm_id, match_rule, read_alarms
from station_support import MOSQUITTO, Broker, Subscriber

import os

needs_mosquitto = pytest.mark.skipif(not os.path.exists(MOSQUITTO), reason="mosquitto is not installed")


def _alarm(message="SOS", rule="SOS", t=12.5):
    return Alarm(id=alarm_id("s1", "v.mp4", t, message), time=t, station="s1", message=message, rule=rule,
                 confidence=0.9, evidence=None)


@pytest.mark.parametrize("message,rule", [
    ("SOS", "SOS"), ("S0S", "SOS"), ("ASOSB", "SOS"), ("HELP", "HELP"), ("HELP 2", "HELP"),
    ("V", "V"), ("X", "X"), ("X 3", "X"), ("N", "N"), ("Y 12", "Y"), ("arrow", "arrow"), ("arrow 2", "arrow"),
])
def test_distress_messages_match_their_rule(message, rule):
    assert match_rule(message) == rule


@pytest.mark.parametrize("message", ["", "HELLO", "A", "XA", "VX", "3", "heart", "SO", "HLP"])
def test_other_messages_raise_nothing(message):
    assert match_rule(message) is None


def test_alarm_ids_are_stable_and_distinct():
    assert alarm_id("s1", "v", 3.04, "SOS") == alarm_id("s1", "v", 3.01, "SOS")
    assert alarm_id("s1", "v", 3.0, "SOS") != alarm_id("s1", "v", 9.0, "SOS")
    assert alarm_id("s1", "v", 3.0, "SOS") != alarm_id("s2", "v", 3.0, "SOS")


def test_jsonl_sink_writes_each_alarm_once_even_after_a_restart(tmp_path):
    path = tmp_path / "alarms.jsonl"
    a = _alarm()
    assert JsonlSink(path).emit(a) is True
    assert JsonlSink(path).emit(a) is False  # a restarted station raising the same alarm again
    lines = path.read_text().splitlines()
    assert len(lines) == 1
    assert set(json.loads(lines[0])) == {"id", "time", "station", "message", "rule", "confidence", "evidence",
                                           "updates"}
    assert read_alarms(path) == [a]


@pytest.mark.parametrize("cut", ["mid-alarm", "before its newline"])
def test_an_alarm_log_torn_by_a_crash_takes_the_next_alarm_and_keeps_the_fragment(tmp_path, cut):
    """A crash mid-write leaves the last line without its newline. The next alarm used to be appended onto
    that fragment: one bad line, the new alarm lost in it, and every later start refused the log."""
    path = tmp_path / "alarms.jsonl"
    first, second, third = _alarm(t=1.0), _alarm(t=2.0), _alarm(t=3.0)
    JsonlSink(path).emit(first)
    whole = json.dumps(second.to_json())
    with open(path, "a") as f:
        f.write(whole[:40] if cut == "mid-alarm" else whole)
    sink = JsonlSink(path)
    assert sink.emit(third) is True
    kept = [first, third] if cut == "mid-alarm" else [first, second, third]
    assert read_alarms(path) == kept
    assert JsonlSink(path).emit(third) is False  # and the log still opens, knowing every alarm in it
    torn = tmp_path / "alarms.jsonl.torn"
    assert (torn.read_text() == whole[:40] + "\n") if cut == "mid-alarm" else not torn.exists()


@needs_mosquitto
def test_alarm_reaches_a_subscriber_with_qos1(tmp_path):
    broker = Broker(tmp_path)
    sub = sink = None
    try:
        sub = Subscriber(broker.host, broker.port, "t/alarms", "team-1")
        path = tmp_path / "alarms.jsonl"
        sink = MqttSink(broker.host, broker.port, "t/alarms", client_id="st-1", outbox=path)
        a = _alarm()
        JsonlSink(path).emit(a)
        assert sink.emit(a)
        assert sink.flush(10), "the broker did not acknowledge the alarm"
        got = sub.wait_for(1)
        assert [Alarm.from_json(m) for m in got] == [a]
        assert (tmp_path / "alarms.jsonl.mqtt-acked").read_text().split() == [a.id]
    finally:
        for c in (sink, sub):
            if c is not None:
                c.close() if c is sub else c.close(0)
        broker.stop()


@needs_mosquitto
def test_alarms_raised_while_the_broker_is_down_arrive_when_it_returns(tmp_path):
    broker = Broker(tmp_path)
    path = tmp_path / "alarms.jsonl"
    sub = sink = sink2 = None
    try:
        sub = Subscriber(broker.host, broker.port, "t/alarms", "team-2")
        sink = MqttSink(broker.host, broker.port, "t/alarms", client_id="st-2", outbox=path)
        broker.stop()
        a, b = _alarm(), _alarm("X 3", "X", 40.0)
        for alarm in (a, b):
            JsonlSink(path).emit(alarm)
            sink.emit(alarm)
        assert not sink.flush(1.5) and len(sink.pending) == 2  # kept, not lost
        broker.start()
        assert sink.flush(15), "alarms kept during the outage were not delivered after it"
        got = sub.wait_for(2)
        assert sorted(m["id"] for m in got) == sorted([a.id, b.id])
        sink.close(0)
        sink = None
        # a restarted station re-reads the log: nothing is sent twice
        sink2 = MqttSink(broker.host, broker.port, "t/alarms", client_id="st-2", outbox=path)
        assert sink2.pending == [] and sink2.emit(a) is False
    finally:
        for c in (sink, sink2):
            if c is not None:
                c.close(0)
        if sub is not None:
            sub.close()
        broker.stop()


@needs_mosquitto
def test_a_station_restarted_during_an_outage_sends_the_logged_alarms(tmp_path):
    broker = Broker(tmp_path)
    path = tmp_path / "alarms.jsonl"
    sub = sink = None
    try:
        sub = Subscriber(broker.host, broker.port, "t/alarms", "team-3")
        broker.stop()
        a = _alarm("HELP", "HELP", 7.0)
        JsonlSink(path).emit(a)  # written by a station that then died before the broker came back
        broker.start()
        sink = MqttSink(broker.host, broker.port, "t/alarms", client_id="st-3", outbox=path)
        assert sink.flush(10)
        assert [m["id"] for m in sub.wait_for(1)] == [a.id]
    finally:
        if sink is not None:
            sink.close(0)
        if sub is not None:
            sub.close()
        broker.stop()
