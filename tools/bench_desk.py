"""How fast an alarm reaches the rescue desk: publish -> stored in SQLite -> on the page in headless Chromium.

A private mosquitto, a desk, one browser page; N alarms published one after another (with evidence
images). Prints median, 95th percentile and worst latency of each step. The issue asks for < 1 s on the page.

    .venv/bin/python tools/bench_desk.py [--alarms 30]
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

from reader.desk import Desk  # noqa: E402


def _stats(xs: list[float]) -> dict:
    a = np.sort(np.array(xs)) * 1000
    return {"median_ms": round(float(np.median(a)), 1), "p95_ms": round(float(np.percentile(a, 95)), 1),
            "max_ms": round(float(a.max()), 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alarms", type=int, default=30)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="desk-bench-"))
    png = work / "ev.png"
    cv2.imwrite(str(png), (np.random.default_rng(0).random((360, 640, 3)) * 60).astype(np.uint8))
    broker = Broker(work)
    desk = Desk(work / "desk.sqlite", (broker.host, broker.port), http=("127.0.0.1", 0), token="t").start()
    desk.wait_connected(5)
    pub = Publisher(broker)
    browser = chromium()
    stored, shown = [], []
    try:
        browser.get(desk.url)
        wait_for(lambda: browser.execute_script("return document.body.dataset.loaded === 'yes'"), 10)
        for i in range(args.alarms):
            t0 = time.perf_counter()
            a = pub.alarm(id=f"bench{i}", evidence=str(png))
            wait_for(lambda: desk.store.alarm(a["id"]), 5, step=0.001)
            stored.append(time.perf_counter() - t0)
            sel = f"article.alarm[data-id='{a['id']}']"
            wait_for(lambda: browser.execute_script(f"return !!document.querySelector(\"{sel}\")"), 5, step=0.005)
            shown.append(time.perf_counter() - t0)
    finally:
        quit_chromium(browser)
        pub.close()
        desk.close()
        broker.stop()
    print(json.dumps({"alarms": args.alarms, "publish_to_stored": _stats(stored), "publish_to_page": _stats(shown),
                      "under_1s_on_page": sum(s < 1.0 for s in shown)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
