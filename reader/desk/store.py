"""The desk's log book: every alarm and every station heartbeat in one SQLite file.

An alarm is committed (and fsynced by SQLite) before anyone is told of it, so what the page shows is
always on disk; the alarm id is the primary key, so an alarm heard twice (QoS 1 redelivery, a station
replaying its log) is stored once. The evidence image is copied into the file when the alarm arrives,
so the desk can show it even after the station's disk is gone.
"""
from __future__ import annotations

import datetime as _dt
import sqlite3
import threading
import time
from pathlib import Path

from painter.errors import InputError
from painter.glyphs import MEANINGS

from ..alarms import Alarm

EVIDENCE_MAX_BYTES = 16 * 1024 * 1024
IMAGE_TYPES = {b"\x89PNG\r\n\x1a\n": "image/png", b"\xff\xd8\xff": "image/jpeg"}
DEFAULT_INTERVAL_S = 5.0
SILENT_AFTER_BEATS = 3  # a station is silent after this many missed heartbeats

_SCHEMA = """
CREATE TABLE IF NOT EXISTS alarms (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    received REAL NOT NULL,
    time REAL NOT NULL,
    station TEXT NOT NULL,
    message TEXT NOT NULL,
    rule TEXT NOT NULL,
    confidence REAL NOT NULL,
    evidence_path TEXT,
    acked_by TEXT,
    acked_at REAL,
    updates TEXT
);
CREATE INDEX IF NOT EXISTS alarms_station ON alarms(station);
CREATE TABLE IF NOT EXISTS evidence (
    alarm_id TEXT PRIMARY KEY REFERENCES alarms(id),
    mime TEXT NOT NULL,
    data BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS stations (
    name TEXT PRIMARY KEY,
    last_heartbeat REAL,
    interval REAL,
    state TEXT
);
"""


def meaning_of(rule: str) -> str | None:
    """'X: require medical assistance' for an ICAO sign or SOS, None for a rule without a meaning."""
    m = MEANINGS.get(rule)
    return f"{rule}: {m}" if m else None


def read_evidence(path: str | None) -> tuple[str, bytes] | None:
    """(mime, bytes) of a readable PNG or JPEG at `path`, else None (missing, unreadable, not an image, too big)."""
    if not path:
        return None
    try:
        p = Path(path)
        if not p.is_file() or p.stat().st_size > EVIDENCE_MAX_BYTES:
            return None
        data = p.read_bytes()
    except OSError:
        return None
    for magic, mime in IMAGE_TYPES.items():
        if data.startswith(magic):
            return mime, data
    return None


def start_of_today(now: float) -> float:
    """Unix time of the last local midnight before `now`."""
    d = _dt.datetime.fromtimestamp(now).replace(hour=0, minute=0, second=0, microsecond=0)
    return d.timestamp()


class DeskStore:
    """SQLite store of alarms, evidence and station heartbeats; safe to share between threads."""

    def __init__(self, path):
        self.path = Path(path)
        self._lock = threading.Lock()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.db = sqlite3.connect(str(self.path), check_same_thread=False, isolation_level=None)
            self.db.row_factory = sqlite3.Row
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            self.db.executescript(_SCHEMA)
            columns = {r["name"] for r in self.db.execute("PRAGMA table_info(alarms)")}
            if "updates" not in columns:  # a desk database from before alarm updates existed
                self.db.execute("ALTER TABLE alarms ADD COLUMN updates TEXT")
        except sqlite3.DatabaseError as e:
            raise InputError(f"{self.path}: not a desk database ({e})") from None

    def close(self) -> None:
        with self._lock:
            self.db.close()

    # alarms

    def add_alarm(self, alarm: Alarm, received: float | None = None) -> dict | None:
        """Store `alarm` (and a copy of its evidence image); returns its row, or None if its id was already stored."""
        received = time.time() if received is None else received
        evidence = read_evidence(alarm.evidence)
        with self._lock, self.db:
            self.db.execute("BEGIN IMMEDIATE")
            cur = self.db.execute(
                "INSERT OR IGNORE INTO alarms (id, received, time, station, message, rule, confidence, evidence_path,"
                " updates) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (alarm.id, received, alarm.time, alarm.station, alarm.message, alarm.rule, alarm.confidence,
                 alarm.evidence, alarm.updates))
            if cur.rowcount == 0:
                return None
            if evidence:
                self.db.execute("INSERT OR REPLACE INTO evidence (alarm_id, mime, data) VALUES (?, ?, ?)",
                                (alarm.id, *evidence))
        return self.alarm(alarm.id)

    def alarm(self, alarm_id: str) -> dict | None:
        """One stored alarm as the page sees it, or None."""
        rows = self._alarm_rows("WHERE a.id = ?", (alarm_id,), 1)
        return rows[0] if rows else None

    def alarms(self, station: str | None = None, rule: str | None = None, limit: int = 200) -> list[dict]:
        """Stored alarms, newest first, optionally only one station's and/or one rule's."""
        where, params = [], []
        if station:
            where.append("a.station = ?")
            params.append(station)
        if rule:
            where.append("a.rule = ?")
            params.append(rule)
        return self._alarm_rows(("WHERE " + " AND ".join(where)) if where else "", tuple(params), limit)

    def _alarm_rows(self, where: str, params: tuple, limit: int) -> list[dict]:
        sql = ("SELECT a.*, e.mime IS NOT NULL AS has_evidence FROM alarms a"
               f" LEFT JOIN evidence e ON e.alarm_id = a.id {where} ORDER BY a.seq DESC LIMIT ?")
        with self._lock:
            rows = self.db.execute(sql, params + (int(limit),)).fetchall()
        return [self._row_json(r) for r in rows]

    @staticmethod
    def _row_json(r: sqlite3.Row) -> dict:
        return {"id": r["id"], "received": r["received"], "time": r["time"], "station": r["station"],
                "message": r["message"], "rule": r["rule"], "meaning": meaning_of(r["rule"]),
                "confidence": r["confidence"], "evidence": bool(r["has_evidence"]),
                "evidence_path": r["evidence_path"], "acked_by": r["acked_by"], "acked_at": r["acked_at"],
                "updates": r["updates"]}

    def count(self) -> int:
        with self._lock:
            return self.db.execute("SELECT COUNT(*) FROM alarms").fetchone()[0]

    def rules(self) -> list[str]:
        """Every rule seen so far."""
        with self._lock:
            return [r[0] for r in self.db.execute("SELECT DISTINCT rule FROM alarms ORDER BY rule")]

    def evidence(self, alarm_id: str) -> tuple[str, bytes] | None:
        """(mime, bytes) of the evidence image copied for `alarm_id`, or None."""
        with self._lock:
            r = self.db.execute("SELECT mime, data FROM evidence WHERE alarm_id = ?", (alarm_id,)).fetchone()
        return (r["mime"], bytes(r["data"])) if r else None

    def acknowledge(self, alarm_id: str, by: str, at: float | None = None) -> dict | None:
        """Record who acknowledged the alarm and when; the first acknowledgement stands. None if no such alarm."""
        at = time.time() if at is None else at
        with self._lock, self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute("UPDATE alarms SET acked_by = ?, acked_at = ? WHERE id = ? AND acked_by IS NULL",
                            (by, at, alarm_id))
        return self.alarm(alarm_id)

    # stations

    def heartbeat(self, station: str, at: float | None, interval: float = DEFAULT_INTERVAL_S,
                  state: str = "alive") -> None:
        """Record that `station` was heard at `at` (unix time; None: state news only), beating every `interval` s."""
        with self._lock, self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute(
                "INSERT INTO stations (name, last_heartbeat, interval, state) VALUES (?, ?, ?, ?)"
                " ON CONFLICT(name) DO UPDATE SET last_heartbeat ="
                " NULLIF(MAX(COALESCE(last_heartbeat, 0), COALESCE(excluded.last_heartbeat, 0)), 0),"
                " interval = excluded.interval, state = excluded.state",
                (station, at, interval, state))

    def stations(self, now: float | None = None) -> list[dict]:
        """Per-station status: last seen, alarms today and in all, and `alive`, `silent` or `stopped`.

        A station is silent when no heartbeat came for SILENT_AFTER_BEATS of its heartbeat intervals
        (or it never sent one); `stopped` when it said goodbye.
        """
        now = time.time() if now is None else now
        today = start_of_today(now)
        sql = """
            SELECT n.name, s.last_heartbeat, s.interval, s.state,
                   (SELECT MAX(received) FROM alarms WHERE station = n.name) AS last_alarm,
                   (SELECT COUNT(*) FROM alarms WHERE station = n.name AND received >= ?) AS today,
                   (SELECT COUNT(*) FROM alarms WHERE station = n.name) AS total
            FROM (SELECT name FROM stations UNION SELECT DISTINCT station FROM alarms) n
            LEFT JOIN stations s ON s.name = n.name ORDER BY n.name"""
        with self._lock:
            rows = self.db.execute(sql, (today,)).fetchall()
        out = []
        for r in rows:
            beat, interval = r["last_heartbeat"], r["interval"] or DEFAULT_INTERVAL_S
            if r["state"] == "stopped":
                state = "stopped"
            elif beat is not None and r["state"] == "alive" and now - beat <= SILENT_AFTER_BEATS * interval:
                state = "alive"
            else:
                state = "silent"
            seen = [t for t in (beat, r["last_alarm"]) if t is not None]
            out.append({"station": r["name"], "state": state, "last_seen": max(seen) if seen else None,
                        "last_heartbeat": beat, "interval": interval,
                        "alarms_today": r["today"], "alarms_total": r["total"]})
        return out
