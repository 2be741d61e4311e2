"""Take the README's screenshot of the rescue desk: a private broker, a desk, three stations, a few alarms.

Evidence images come from the reader's fast trail renderer (long exposures of painted symbols);
two stations beat, one stops beating and turns silent; one alarm is acknowledged, one is updated.

    .venv/bin/python tools/desk_screenshot.py --out docs/desk.png
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from desk_support import Broker, Publisher, chromium, quit_chromium, wait_for  # noqa: E402

from painter.fileio import atomic_write_bytes  # noqa: E402
from reader.desk import Desk  # noqa: E402
from reader.heartbeat import Heartbeat, heartbeat_topic  # noqa: E402
from reader.trainset import render_composite  # noqa: E402

COLOURS = {"SOS": (60, 60, 255), "X": (255, 200, 80), "V": (80, 255, 120), "HELP": (80, 180, 255)}


def evidence(text: str, colour, folder: Path, seed: int) -> str:
    """A long exposure of `text` painted in `colour` (BGR), one character after the other."""
    rng = np.random.default_rng(seed)
    tiles = [cv2.resize(render_composite(ch, rng), (200, 200)) for ch in text]
    tiles = [np.clip((t - np.median(t)) / max(1e-3, 1 - np.median(t)), 0, 1) for t in tiles]  # one sky for all
    grey = np.hstack(tiles)
    img = (grey[..., None] * np.array(colour, np.float32)[None, None, :]).clip(0, 255).astype(np.uint8)
    path = folder / f"alarm_{text}_{seed}.png"
    cv2.imwrite(str(path), img)
    return str(path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "desk.png")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="desk-shot-"))
    broker = Broker(work)
    desk = Desk(work / "desk.sqlite", (broker.host, broker.port), http=("127.0.0.1", 0), token="t", tick_s=0.2).start()
    desk.wait_connected(5)
    beats = [Heartbeat(broker.host, broker.port, s, interval=1.0).start() for s in ("ridge-north", "valley-hut")]
    pub = Publisher(broker)
    pub.raw(heartbeat_topic("lakeside"),
            json.dumps({"station": "lakeside", "state": "alive", "sent": time.time(), "interval": 1.0}), qos=0)
    alarms = [
        dict(station="lakeside", message="V", rule="V", confidence=0.81, time=95.2),
        dict(station="ridge-north", message="SOS", rule="SOS", confidence=0.97, time=41.7),
        dict(station="valley-hut", message="X", rule="X", confidence=0.88, time=12.4),
        # the digits that followed the sign: an update of the X alarm
        dict(station="valley-hut", message="X 3", rule="X", confidence=0.88, time=16.9, updates="shot2"),
        dict(station="ridge-north", message="HELP", rule="HELP", confidence=0.74, time=203.0),
    ]
    sent = []
    for i, a in enumerate(alarms):
        colour = COLOURS[a["rule"]]
        ev = evidence(a["message"].replace(" ", ""), colour, work, seed=20 + i) if a["rule"] != "HELP" else None
        sent.append(pub.alarm(id=f"shot{i}", evidence=ev, **a))
        time.sleep(0.3)
    wait_for(lambda: desk.store.count() == len(alarms), 5)
    desk.store.acknowledge("shot0", "Anna (mountain rescue)")
    browser = chromium(1280, 1240)
    try:
        browser.get(desk.url)
        wait_for(lambda: browser.execute_script("return document.body.dataset.loaded === 'yes'"), 10)
        wait_for(lambda: browser.execute_script(
            "return document.querySelector(\".station[data-station='lakeside']\")?.dataset.state === 'silent'"), 8)
        wait_for(lambda: browser.execute_script(
            "return [...document.images].every(i => i.complete && i.naturalWidth > 0)"), 5)
        browser.find_element("id", "who").send_keys("Bert")
        time.sleep(0.5)
        atomic_write_bytes(args.out, browser.get_screenshot_as_png())
    finally:
        quit_chromium(browser)
        for b in beats:
            b.stop()
        pub.close()
        desk.close()
        broker.stop()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
