"""The camera station: watch frames, cut the painted message into characters by the LED-off gaps,
composite and read each character, assemble the message and raise one alarm per message.

Timing: a character ends after `char_gap_s` of darkness (the planner keeps the LED off longer than that
between characters, and shorter inside one). To alarm quickly, after `peek_s` of darkness the station
reads the character so far, and if the message with it completes a rule (SOS, HELP) it raises the alarm
at once instead of waiting for the gap.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .alarms import Alarm, alarm_id, match_rule
from .cnn import NONE, Reader, Reading

WORD_RULES = ("SOS", "HELP")


@dataclass
class Character:
    t0: float
    t1: float
    image: np.ndarray
    reading: Reading | None = None


@dataclass
class Message:
    t0: float
    chars: list = field(default_factory=list)
    alarm: Alarm | None = None

    @property
    def symbols(self) -> list[str]:
        return [c.reading.symbol for c in self.chars if c.reading and c.reading.symbol != NONE]

    @property
    def text(self) -> str:
        return _message_text(self.symbols)

    @property
    def confidence(self) -> float:
        confs = [c.reading.confidence for c in self.chars if c.reading and c.reading.symbol != NONE]
        return float(min(confs)) if confs else 0.0


def _message_text(symbols: list[str]) -> str:
    """Symbols to message text: a sign followed by digits is written 'X 3'."""
    out = ""
    for i, s in enumerate(symbols):
        if i > 0 and s.isdigit() and not symbols[i - 1].isdigit():
            out += " "
        out += s if len(s) == 1 else (" " if out else "") + s
    return " ".join(out.split())


class Station:
    """Feed it (time, frame) pairs; it calls each sink's `emit(alarm)` as alarms are raised."""

    def __init__(self, reader: Reader, *, station: str = "station-1", source: str = "", sinks=(),
                 evidence_dir=None, char_gap_s: float = 1.6, message_gap_s: float = 4.0, peek_s: float = 0.5,
                 min_confidence: float = 0.5, threshold: int = 60, log=None):
        self.reader, self.station, self.source = reader, station, source
        self.sinks = list(sinks)
        self.evidence_dir = Path(evidence_dir) if evidence_dir else None
        self.char_gap_s, self.message_gap_s, self.peek_s = char_gap_s, message_gap_s, peek_s
        self.min_confidence, self.threshold = min_confidence, threshold
        self.log = log or (lambda msg: None)
        self.bg = None
        self.acc = None
        self.seg_t0 = self.last_lit = None
        self.peeked = False
        self.message: Message | None = None
        self.messages: list[Message] = []
        self.alarms: list[Alarm] = []
        self.frames = 0
        self.skipped = 0

    # --- per frame ------------------------------------------------------------------------------
    def feed(self, t: float, frame: np.ndarray | None) -> None:
        if frame is None or frame.ndim != 3:
            self.skipped += 1
            self.log(f"frame at {t:.2f}s could not be decoded; skipped")
            return
        self.frames += 1
        b, g, r = cv2.split(frame)
        gray = cv2.max(cv2.max(b, g), r)
        if self.bg is None:
            self.bg = gray.astype(np.float32)
            self.bg_u8 = frame.copy()
        diff = cv2.subtract(gray, cv2.convertScaleAbs(self.bg))
        lit = int(cv2.countNonZero(cv2.threshold(diff, self.threshold, 255, cv2.THRESH_BINARY)[1])) >= 2
        if lit:
            if self.acc is None:
                self.acc = np.zeros_like(frame)
                self.seg_t0 = t
                if self.message is None:
                    self.message = Message(t0=t)
            cv2.max(self.acc, cv2.subtract(frame, self.bg_u8), dst=self.acc)
            self.last_lit = t
            self.peeked = False
        else:
            cv2.accumulateWeighted(gray, self.bg, 0.05)
            if self.frames % 15 == 0:
                self.bg_u8 = self._bg_frame(frame)
        self._tick(t)

    def _bg_frame(self, frame: np.ndarray) -> np.ndarray:
        # a colour background: the current dark frame blended into the old one
        return cv2.addWeighted(self.bg_u8, 0.7, frame, 0.3, 0)

    def _tick(self, t: float) -> None:
        if self.acc is not None and self.last_lit is not None:
            dark = t - self.last_lit
            if dark >= self.char_gap_s:
                self._close_char()
            elif dark >= self.peek_s and not self.peeked:
                self.peeked = True
                self._peek(t)
        if self.message is not None and self.acc is None and self.last_lit is not None \
                and t - self.last_lit >= self.message_gap_s:
            self._close_message(t)

    # --- characters and messages ----------------------------------------------------------------
    def _read_current(self) -> Reading:
        return self.reader.read(self.acc)

    def _peek(self, t: float) -> None:
        """Read the character so far; if it completes a word rule, raise the alarm now."""
        if self.message is None or self.message.alarm is not None:
            return
        r = self._read_current()
        symbols = self.message.symbols
        if r.symbol != NONE:
            symbols.append(r.symbol)
        text = _message_text(symbols)
        rule = match_rule(text)
        if rule in WORD_RULES:
            conf = min([c.reading.confidence for c in self.message.chars if c.reading.symbol != NONE] + [r.confidence])
            if conf >= self.min_confidence:
                chars = self.message.chars + [Character(self.seg_t0, self.last_lit, self.acc.copy(), r)]
                self._raise(text, rule, conf, t, chars)

    def _close_char(self) -> None:
        r = self._read_current()
        ch = Character(self.seg_t0, self.last_lit, self.acc, r)
        self.message.chars.append(ch)
        self.log(f"character {len(self.message.chars)} at {ch.t0:.1f}-{ch.t1:.1f}s read as {r.symbol} "
                 f"({r.confidence:.2f})")
        self.acc = None
        self.peeked = False
        text = self.message.text
        rule = match_rule(text)
        if rule in WORD_RULES and self.message.alarm is None and self.message.confidence >= self.min_confidence:
            self._raise(text, rule, self.message.confidence, self.last_lit + self.char_gap_s, self.message.chars)

    def _close_message(self, t: float) -> None:
        msg = self.message
        text = msg.text
        rule = match_rule(text)
        if rule and msg.alarm is None and msg.confidence >= self.min_confidence:
            self._raise(text, rule, msg.confidence, t, msg.chars)
        self.messages.append(msg)
        self.log(f"message {text!r} ended at {t:.1f}s" + (f", alarm {msg.alarm.rule}" if msg.alarm else ""))
        self.message = None

    def _raise(self, text: str, rule: str, conf: float, t: float, chars) -> None:
        aid = alarm_id(self.station, self.source, self.message.t0, text)
        evidence = None
        if self.evidence_dir is not None:
            try:
                img = chars[0].image.copy()
                for c in chars[1:]:
                    cv2.max(img, c.image, dst=img)
                self.evidence_dir.mkdir(parents=True, exist_ok=True)
                path = self.evidence_dir / f"alarm_{aid}.png"
                if not cv2.imwrite(str(path), img):
                    raise OSError("cv2.imwrite failed")
                evidence = str(path)
            except OSError as e:  # a full disk must not stop the alarm
                self.log(f"evidence image not written ({e}); the alarm is raised without it")
        alarm = Alarm(id=aid, time=round(float(t), 3), station=self.station, message=text, rule=rule,
                      confidence=round(float(conf), 4), evidence=evidence)
        self.message.alarm = alarm
        self.alarms.append(alarm)
        for s in self.sinks:
            s.emit(alarm)

    def finish(self, t: float | None = None) -> None:
        """End of the stream: close what is open."""
        t = t if t is not None else (self.last_lit or 0.0) + self.message_gap_s
        if self.acc is not None:
            self._close_char()
        if self.message is not None:
            self._close_message(t)

    def summary(self) -> dict:
        return {"frames": self.frames, "skipped_frames": self.skipped, "alarms": len(self.alarms),
                "messages": [m.text for m in self.messages]}
