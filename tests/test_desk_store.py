"""The desk's SQLite store: once per id, history across reopening, acknowledgements, evidence copies, station status."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from painter.errors import InputError
from painter.glyphs import MEANINGS
from reader.alarms import Alarm
from reader.desk.store import SILENT_AFTER_BEATS, DeskStore, meaning_of, start_of_today


def _alarm(i: int = 0, **kw) -> Alarm:
    d = dict(id=f"id{i}", time=3.0 + i, station="ridge", message="SOS", rule="SOS", confidence=0.9, evidence=None)
    d.update(kw)
    return Alarm(**d)


def _png(path, value=200):
    img = np.zeros((40, 60, 3), np.uint8)
    cv2.circle(img, (30, 20), 10, (value, value, 255), -1)
    cv2.imwrite(str(path), img)
    return path


def test_an_alarm_received_twice_is_stored_once(tmp_path):
    store = DeskStore(tmp_path / "d.sqlite")
    first = store.add_alarm(_alarm(1), received=100.0)
    again = store.add_alarm(_alarm(1, message="changed"), received=200.0)
    assert first is not None and first["id"] == "id1"
    assert again is None
    assert store.count() == 1
    assert store.alarm("id1")["message"] == "SOS" and store.alarm("id1")["received"] == 100.0


def test_history_and_acknowledgements_survive_reopening(tmp_path):
    db = tmp_path / "d.sqlite"
    store = DeskStore(db)
    for i in range(3):
        store.add_alarm(_alarm(i), received=100.0 + i)
    store.acknowledge("id1", "Anna", at=150.0)
    store.close()
    again = DeskStore(db)
    rows = again.alarms()
    assert [r["id"] for r in rows] == ["id2", "id1", "id0"]  # newest first
    assert rows[1]["acked_by"] == "Anna" and rows[1]["acked_at"] == 150.0
    assert rows[0]["acked_by"] is None


def test_the_first_acknowledgement_stands(tmp_path):
    store = DeskStore(tmp_path / "d.sqlite")
    store.add_alarm(_alarm(0))
    store.acknowledge("id0", "Anna", at=10.0)
    row = store.acknowledge("id0", "Bert", at=20.0)
    assert (row["acked_by"], row["acked_at"]) == ("Anna", 10.0)
    assert store.acknowledge("nope", "Anna") is None


def test_filters_by_station_and_rule(tmp_path):
    store = DeskStore(tmp_path / "d.sqlite")
    store.add_alarm(_alarm(0, station="ridge", rule="SOS"))
    store.add_alarm(_alarm(1, station="valley", rule="X", message="X"))
    store.add_alarm(_alarm(2, station="valley", rule="SOS"))
    assert {r["id"] for r in store.alarms(station="valley")} == {"id1", "id2"}
    assert {r["id"] for r in store.alarms(rule="SOS")} == {"id0", "id2"}
    assert [r["id"] for r in store.alarms(station="valley", rule="X")] == ["id1"]
    assert store.rules() == ["SOS", "X"]


def test_evidence_is_copied_in_and_outlives_the_station_file(tmp_path):
    store = DeskStore(tmp_path / "d.sqlite")
    png = _png(tmp_path / "ev.png")
    original = png.read_bytes()
    row = store.add_alarm(_alarm(0, evidence=str(png)))
    png.unlink()
    assert row["evidence"] is True
    mime, data = store.evidence("id0")
    assert mime == "image/png" and data == original
    assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR).shape == (40, 60, 3)


@pytest.mark.parametrize("what", ["missing", "not an image", "none"])
def test_no_evidence_when_the_path_gives_no_image(tmp_path, what):
    store = DeskStore(tmp_path / "d.sqlite")
    path = {"missing": str(tmp_path / "gone.png"), "none": None}.get(what)
    if what == "not an image":
        path = str(tmp_path / "secret.txt")
        (tmp_path / "secret.txt").write_text("password=hunter2\n")
    row = store.add_alarm(_alarm(0, evidence=path))
    assert row["evidence"] is False and store.evidence("id0") is None
    assert row["evidence_path"] == path  # what the station said is kept


def test_station_turns_silent_after_missed_heartbeats(tmp_path):
    store = DeskStore(tmp_path / "d.sqlite")
    store.heartbeat("ridge", at=1000.0, interval=2.0)
    just_in_time = 1000.0 + SILENT_AFTER_BEATS * 2.0 - 0.1
    too_late = 1000.0 + SILENT_AFTER_BEATS * 2.0 + 0.1
    assert store.stations(now=just_in_time)[0]["state"] == "alive"
    assert store.stations(now=too_late)[0]["state"] == "silent"
    store.heartbeat("ridge", at=too_late, interval=2.0)
    assert store.stations(now=too_late + 1)[0]["state"] == "alive"
    store.heartbeat("ridge", at=too_late + 1.5, interval=2.0, state="stopped")
    assert store.stations(now=too_late + 2)[0]["state"] == "stopped"


def test_a_lost_station_keeps_its_last_beat_as_last_seen(tmp_path):
    store = DeskStore(tmp_path / "d.sqlite")
    store.heartbeat("ridge", at=500.0, interval=1.0)
    store.heartbeat("ridge", at=None, interval=1.0, state="lost")
    s = store.stations(now=500.5)[0]
    assert s["state"] == "silent" and s["last_seen"] == 500.0


def test_station_status_counts_todays_alarms_and_knows_stations_without_heartbeat(tmp_path):
    store = DeskStore(tmp_path / "d.sqlite")
    now = start_of_today(1_800_000_000.0) + 12 * 3600
    store.add_alarm(_alarm(0, station="valley"), received=now - 30 * 3600)  # yesterday
    store.add_alarm(_alarm(1, station="valley"), received=now - 60)
    store.add_alarm(_alarm(2, station="valley"), received=now - 30)
    (s,) = store.stations(now=now)
    assert s["station"] == "valley" and s["alarms_today"] == 2 and s["alarms_total"] == 3
    assert s["last_seen"] == now - 30 and s["state"] == "silent"  # alarms, but never a heartbeat


def test_meaning_names_the_sign():
    assert meaning_of("X") == f"X: {MEANINGS['X']}"
    assert MEANINGS["X"] in meaning_of("X")
    assert meaning_of("HELP") is None


def test_a_file_that_is_not_a_database_is_an_input_error(tmp_path):
    bad = tmp_path / "d.sqlite"
    bad.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(InputError, match="d.sqlite"):
        DeskStore(bad)


def test_an_update_names_the_alarm_it_updates_and_old_databases_gain_the_column(tmp_path):
    import sqlite3

    db = tmp_path / "old.sqlite"
    old = sqlite3.connect(db)  # a desk database written before alarm updates existed
    old.executescript("CREATE TABLE alarms (seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE,"
                      " received REAL NOT NULL, time REAL NOT NULL, station TEXT NOT NULL, message TEXT NOT NULL,"
                      " rule TEXT NOT NULL, confidence REAL NOT NULL, evidence_path TEXT, acked_by TEXT,"
                      " acked_at REAL);"
                      "INSERT INTO alarms (id, received, time, station, message, rule, confidence)"
                      " VALUES ('old1', 1.0, 2.0, 'ridge', 'V', 'V', 0.9);")
    old.commit()
    old.close()
    store = DeskStore(db)
    assert store.alarm("old1")["updates"] is None and store.alarm("old1")["message"] == "V"
    store.add_alarm(_alarm(1, message="X", rule="X"))
    row = store.add_alarm(_alarm(2, message="X 3", rule="X", updates="id1"))
    assert row["updates"] == "id1" and row["message"] == "X 3"
    assert store.alarm("id1")["updates"] is None
    assert [a["id"] for a in store.alarms(rule="X")] == ["id2", "id1"]
