"""The desk's web server: the page, a small JSON API, the evidence images and a server-sent event stream.

Standard library only (`http.server.ThreadingHTTPServer`). Reading is open to whoever reaches the port
(loopback by default); acknowledging needs the desk's token in the `X-Desk-Token` header, compared in
constant time. A Host header check keeps a loopback desk from being read through DNS rebinding.
"""
from __future__ import annotations

import hmac
import ipaddress
import json
import queue
import re
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlsplit

from . import page
from .store import DeskStore

LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1", "[::1]"}
_ACK_PATH = re.compile(r"^/api/alarms/([A-Za-z0-9_.:-]{1,128})/ack$")
_EVIDENCE_PATH = re.compile(r"^/evidence/([A-Za-z0-9_.:-]{1,128})$")
MAX_BODY = 4096


def is_loopback(host: str) -> bool:
    """Whether `host` names this machine only (127.0.0.0/8, ::1, localhost)."""
    if host.strip("[]") in LOOPBACK_NAMES or host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class Broadcaster:
    """Fan events out to every open event stream; a stream that falls too far behind is dropped."""

    def __init__(self, backlog: int = 1000):
        self._lock = threading.Lock()
        self._queues: set[queue.Queue] = set()
        self.backlog = backlog

    def subscribe(self) -> queue.Queue:
        q = queue.Queue(self.backlog)
        with self._lock:
            self._queues.add(q)
        return q

    def unsubscribe(self, q: queue.Queue) -> None:
        with self._lock:
            self._queues.discard(q)

    def publish(self, kind: str, data) -> None:
        """Send one event (`kind`, JSON `data`) to every stream."""
        text = f"event: {kind}\ndata: {json.dumps(data)}\n\n".encode()
        with self._lock:
            for q in list(self._queues):
                try:
                    q.put_nowait(text)
                except queue.Full:
                    self._queues.discard(q)
                    _end(q)

    def close(self) -> None:
        """End every stream."""
        with self._lock:
            for q in self._queues:
                _end(q)
            self._queues.clear()

    @property
    def streams(self) -> int:
        with self._lock:
            return len(self._queues)


def _end(q: queue.Queue) -> None:
    try:
        q.put_nowait(None)
    except queue.Full:
        try:
            q.get_nowait()
        except queue.Empty:
            pass
        q.put_nowait(None)


class DeskHTTPServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address, store: DeskStore, events: Broadcaster, token: str | None, info: dict):
        self.store, self.events, self.token, self.info = store, events, token, info
        super().__init__(address, DeskHandler)


class DeskHandler(BaseHTTPRequestHandler):
    server: DeskHTTPServer
    protocol_version = "HTTP/1.1"
    server_version = "dronelight-desk"

    def log_message(self, fmt, *args):  # the desk logs alarms, not every request
        pass

    # plumbing

    def _send(self, status: int, body: bytes, ctype: str, extra: dict | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", "default-src 'self'; img-src 'self'; frame-ancestors 'none'")
        self.send_header("Cache-Control", "no-store")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json")

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

    def _host_ok(self) -> bool:
        """On a loopback desk, only loopback Host names (a DNS-rebinding page cannot read the alarms)."""
        if not is_loopback(self.server.server_address[0]):
            return True
        host = self.headers.get("Host", "")
        name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
        return is_loopback(name)

    # routes

    def do_HEAD(self):
        self.do_GET()

    def do_GET(self):
        if not self._host_ok():
            return self._error(HTTPStatus.MISDIRECTED_REQUEST, "this desk answers only on its loopback name")
        url = urlsplit(self.path)
        q = {k: v[-1] for k, v in parse_qs(url.query).items()}
        store = self.server.store
        if url.path in ("/", "/index.html"):
            return self._send(200, page.HTML.encode(), "text/html; charset=utf-8")
        if url.path == "/desk.js":
            return self._send(200, page.JS.encode(), "text/javascript; charset=utf-8")
        if url.path == "/desk.css":
            return self._send(200, page.CSS.encode(), "text/css; charset=utf-8")
        if url.path == "/api/alarms":
            try:
                limit = max(1, min(1000, int(q.get("limit", 200))))
            except ValueError:
                return self._error(400, "limit must be a whole number")
            return self._json(200, {"alarms": store.alarms(q.get("station") or None, q.get("rule") or None, limit)})
        if url.path == "/api/stations":
            return self._json(200, {"now": time.time(), "stations": store.stations()})
        if url.path == "/api/info":
            return self._json(200, dict(self.server.info, acknowledge=bool(self.server.token), rules=store.rules(),
                                        alarms=store.count()))
        m = _EVIDENCE_PATH.match(url.path)
        if m:
            ev = store.evidence(m.group(1))
            if ev is None:
                return self._error(404, "no evidence for this alarm")
            return self._send(200, ev[1], ev[0], {"Cache-Control": "max-age=86400, immutable"})
        if url.path == "/events":
            return self._stream()
        return self._error(404, f"no such page: {url.path}")

    def do_POST(self):
        if not self._host_ok():
            return self._error(HTTPStatus.MISDIRECTED_REQUEST, "this desk answers only on its loopback name")
        m = _ACK_PATH.match(urlsplit(self.path).path)
        if not m:
            return self._error(404, "nothing to post here")
        length = int(self.headers.get("Content-Length") or 0)
        if length > MAX_BODY:
            return self._error(413, "request body too large")
        body = self.rfile.read(length) if length else b""
        token = self.server.token
        if not token:
            return self._error(403, "acknowledging is off: the desk was started without a token")
        given = self.headers.get("X-Desk-Token", "")
        if not given:
            return self._error(401, "acknowledging needs the desk token (header X-Desk-Token)")
        if not hmac.compare_digest(given.encode(), token.encode()):
            return self._error(403, "wrong desk token")
        try:
            by = str(json.loads(body or b"{}").get("by", "")).strip()
        except (ValueError, AttributeError):
            return self._error(400, "body must be JSON like {\"by\": \"name\"}")
        if not by or len(by) > 80:
            return self._error(400, "say who acknowledges: {\"by\": \"name\"} (1 to 80 characters)")
        store = self.server.store
        if store.alarm(m.group(1)) is None:
            return self._error(404, f"no alarm {m.group(1)}")
        row = store.acknowledge(m.group(1), by)
        self.server.events.publish("ack", row)
        return self._json(200, row)

    def _stream(self) -> None:
        """Server-sent events: `alarm`, `ack`, `stations`, until the client or the desk goes."""
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Accel-Buffering", "no")
        self.end_headers()
        self.close_connection = True
        events = self.server.events
        q = events.subscribe()
        try:
            self.wfile.write(b"retry: 1000\nevent: hello\ndata: {}\n\n")
            self.wfile.flush()
            while True:
                try:
                    item = q.get(timeout=10)
                except queue.Empty:
                    item = b": keep-alive\n\n"
                if item is None:
                    break
                self.wfile.write(item)
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass
        finally:
            events.unsubscribe(q)
