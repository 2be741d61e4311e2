"""The desk against a real mosquitto: alarms in over MQTT, out over HTTP and server-sent events; the token; heartbeats."""
from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import time
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

from desk_support import EventStream, Publisher, wait_for
from reader.desk import Desk
from reader.heartbeat import Heartbeat, heartbeat_topic

TOKEN = "s3cret-token"


@pytest.fixture
def desk(broker, tmp_path):
    d = Desk(tmp_path / "desk.sqlite", (broker.host, broker.port), http=("127.0.0.1", 0), token=TOKEN,
             tick_s=0.2).start()
    assert d.wait_connected(5)
    yield d
    d.close()


@pytest.fixture
def station(broker):
    p = Publisher(broker)
    yield p
    p.close()


def _get(url: str, headers=None):
    with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=5) as r:
        return r.status, r.read()


def _ack(desk, alarm_id, headers, by="Anna"):
    req = urllib.request.Request(f"{desk.url}api/alarms/{alarm_id}/ack", data=json.dumps({"by": by}).encode(),
                                 headers=dict({"Content-Type": "application/json"}, **headers), method="POST")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def _alarms(desk):
    return json.loads(_get(desk.url + "api/alarms")[1])["alarms"]


def test_an_alarm_is_on_disk_before_the_page_hears_of_it(desk, station, tmp_path):
    seen_on_disk = {}

    def check(kind, data):
        if kind == "alarm":
            with sqlite3.connect(desk.store.path) as db:
                seen_on_disk[data["id"]] = db.execute("SELECT COUNT(*) FROM alarms WHERE id = ?",
                                                      (data["id"],)).fetchone()[0]

    stream = EventStream(desk.url, on_event=check)
    assert wait_for(lambda: stream.of("hello"), 5)
    a = station.alarm(rule="X", message="X 3")
    assert wait_for(lambda: stream.of("alarm"), 5), "no alarm event within 5 s"  # latency: tools/bench_desk.py
    stream.close()
    (event,) = stream.of("alarm")
    assert event["id"] == a["id"] and event["meaning"] == "X: require medical assistance"
    assert seen_on_disk == {a["id"]: 1}


def test_a_duplicate_alarm_is_stored_and_announced_once(desk, station):
    stream = EventStream(desk.url)
    assert wait_for(lambda: stream.of("hello"), 5)
    a = station.alarm()
    station.alarm(id=a["id"])
    marker = station.alarm(message="SOS", rule="SOS")  # arrives after both copies (one client, QoS 1, in order)
    assert wait_for(lambda: any(e["id"] == marker["id"] for e in stream.of("alarm")), 5)
    stream.close()
    assert [e["id"] for e in stream.of("alarm")].count(a["id"]) == 1
    assert [r["id"] for r in _alarms(desk)].count(a["id"]) == 1 and desk.store.count() == 2


def test_evidence_is_served_by_the_desk(desk, station, tmp_path):
    png = tmp_path / "ev.png"
    cv2.imwrite(str(png), np.full((30, 40, 3), 90, np.uint8))
    with_image = station.alarm(evidence=str(png))
    without = station.alarm(evidence=str(tmp_path / "not-there.png"))
    assert wait_for(lambda: desk.store.count() == 2, 5)
    status, body = _get(f"{desk.url}evidence/{with_image['id']}")
    assert status == 200 and body == png.read_bytes()
    with pytest.raises(urllib.error.HTTPError) as e:
        _get(f"{desk.url}evidence/{without['id']}")
    assert e.value.code == 404


def test_acknowledging_needs_the_token(desk, station):
    a = station.alarm()
    assert wait_for(lambda: desk.store.count() == 1, 5)
    assert _ack(desk, a["id"], {})[0] == 401
    assert _ack(desk, a["id"], {"X-Desk-Token": "guess"})[0] == 403
    assert desk.store.alarm(a["id"])["acked_by"] is None
    status, row = _ack(desk, a["id"], {"X-Desk-Token": TOKEN}, by="Anna")
    assert status == 200 and row["acked_by"] == "Anna" and abs(row["acked_at"] - time.time()) < 5
    assert desk.store.alarm(a["id"])["acked_by"] == "Anna"
    assert _ack(desk, "no-such-alarm", {"X-Desk-Token": TOKEN})[0] == 404
    assert _ack(desk, a["id"], {"X-Desk-Token": TOKEN}, by="")[0] == 400


def test_a_desk_without_token_refuses_every_acknowledgement(broker, station, tmp_path):
    with Desk(tmp_path / "ro.sqlite", (broker.host, broker.port), http=("127.0.0.1", 0), token=None) as d:
        assert d.wait_connected(5)
        a = station.alarm()
        assert wait_for(lambda: d.store.count() == 1, 5)
        status, body = _ack(d, a["id"], {"X-Desk-Token": ""})
        assert status == 403 and "token" in body["error"]
        assert d.store.alarm(a["id"])["acked_by"] is None


def test_a_foreign_host_name_is_refused(desk):
    with pytest.raises(urllib.error.HTTPError) as e:
        _get(desk.url + "api/alarms", headers={"Host": "attacker.example:8080"})
    assert e.value.code == 421
    assert _get(desk.url + "api/alarms", headers={"Host": "localhost:8080"})[0] == 200


def test_garbage_on_the_alarm_topic_is_ignored(desk, station):
    station.raw("dronelight/alarms", b"\xff not json")
    station.raw("dronelight/alarms", json.dumps({"id": "x", "station": "ridge"}))
    good = station.alarm()
    assert wait_for(lambda: desk.store.count() == 1, 5)
    assert desk.subscriber.rejected == 2 and _alarms(desk)[0]["id"] == good["id"]


def test_alarms_published_while_the_desk_is_down_arrive_when_it_returns(broker, station, tmp_path):
    db = tmp_path / "desk.sqlite"
    first = station.alarm()
    with Desk(db, (broker.host, broker.port), http=("127.0.0.1", 0)) as d:
        assert d.wait_connected(5)
        before = station.alarm()
        assert wait_for(lambda: d.store.count() == 1, 5)
    during = station.alarm()  # the broker keeps it for the desk's persistent session
    with Desk(db, (broker.host, broker.port), http=("127.0.0.1", 0)) as d:
        assert wait_for(lambda: d.store.count() == 2, 5)
        ids = [r["id"] for r in _alarms(d)]
    assert ids == [during["id"], before["id"]] and first["id"] not in ids


def test_heartbeat_marks_the_station_alive_then_stopped(desk, broker):
    stream = EventStream(desk.url)
    hb = Heartbeat(broker.host, broker.port, "ridge-north", interval=0.3).start()

    def state():
        return {s["station"]: s["state"] for s in desk.store.stations()}.get("ridge-north")

    assert wait_for(lambda: state() == "alive", 5)
    assert wait_for(lambda: hb.beats >= 3, 5)
    hb.stop()
    assert wait_for(lambda: state() == "stopped", 5)

    def states():
        return [s["state"] for d in stream.of("stations") for s in d["stations"] if s["station"] == "ridge-north"]

    assert wait_for(lambda: states() and states()[-1] == "stopped", 3)
    stream.close()
    assert "alive" in states()


def test_a_station_that_stops_beating_turns_silent(desk, station):
    topic = heartbeat_topic("valley")
    station.raw(topic, json.dumps({"station": "valley", "state": "alive", "sent": time.time(), "interval": 0.2}),
                qos=0)

    def state():
        return {s["station"]: s["state"] for s in desk.store.stations()}.get("valley")

    assert wait_for(lambda: state() == "alive", 3)
    assert wait_for(lambda: state() == "silent", 3)
    station.raw(topic, "", retain=True)  # clear the retained beat for other tests


def test_cli_serves_and_stops_on_sigterm(broker, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "reader.cli", "desk", "--mqtt", f"{broker.host}:{broker.port}",
                             "--http", "127.0.0.1:0", "--db", str(tmp_path / "cli.sqlite"), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={"DRONELIGHT_DESK_TOKEN": TOKEN, "PATH": "/usr/bin:/bin"})
    try:
        ready = json.loads(proc.stdout.readline())
        assert ready["acknowledge"] is True and ready["url"].startswith("http://127.0.0.1:")
        status, body = _get(ready["url"])
        assert status == 200 and b"rescue desk" in body
        info = json.loads(_get(ready["url"] + "api/info")[1])
        assert info["acknowledge"] is True and info["alarms"] == 0
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(10)
    assert rc == 0


@pytest.mark.parametrize("argv, word", [(["--http", "localhost"], "--http"), (["--mqtt", "h:x"], "--mqtt")])
def test_cli_bad_address_is_one_line_and_exit_2(tmp_path, argv, word):
    r = subprocess.run([sys.executable, "-m", "reader.cli", "desk", "--db", str(tmp_path / "x.sqlite"), *argv],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and word in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.sqlite").exists()


def test_dronelight_watch_beats_and_the_desk_sees_the_station(desk, broker, tmp_path):
    video = tmp_path / "dark.mp4"
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10, (160, 120))
    for _ in range(20):
        out.write(np.zeros((120, 160, 3), np.uint8))
    out.release()
    r = subprocess.run([sys.executable, "-m", "reader.cli", "watch", "--source", str(video),
                        "--alarms", str(tmp_path / "alarms.jsonl"), "--mqtt", f"{broker.host}:{broker.port}",
                        "--station", "dark-valley", "--json"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr

    def status():
        return {s["station"]: s for s in desk.store.stations()}.get("dark-valley")

    assert wait_for(lambda: status() and status()["state"] == "stopped", 5), status()
    assert time.time() - status()["last_seen"] < 120


def test_a_desk_started_later_learns_each_station_from_its_retained_beat(broker, station, tmp_path):
    sent = time.time() - 100
    station.raw(heartbeat_topic("old-hut"), json.dumps({"station": "old-hut", "state": "alive", "sent": sent,
                                                         "interval": 1.0}), retain=True)
    with Desk(tmp_path / "late.sqlite", (broker.host, broker.port), http=("127.0.0.1", 0)) as d:
        assert d.wait_connected(5)

        def status():
            return {s["station"]: s for s in d.store.stations()}.get("old-hut")

        assert wait_for(status, 5)
        assert status()["state"] == "silent" and abs(status()["last_seen"] - sent) < 0.01
    station.raw(heartbeat_topic("old-hut"), "", retain=True)
