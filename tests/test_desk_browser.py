"""The desk page in a real headless Chromium (Selenium + Debian's chromedriver) against a real mosquitto.

An alarm a station publishes appears without reloading; acknowledging works with the token and is
refused without it; the history survives a desk restart; the filters and the station status work.
"""
from __future__ import annotations

import json
import os
import time

import cv2
import numpy as np
import pytest

from desk_support import Publisher, chromium, have_browser, quit_chromium, wait_for
from reader.desk import Desk
from reader.heartbeat import heartbeat_topic

# in CI (.ci/run installs them) a missing browser is a failure, elsewhere a skip
pytestmark = pytest.mark.skipif(not have_browser() and not os.environ.get("CI"),
                                reason="needs selenium, chromium and chromium-driver (.ci/run installs them)")
TOKEN = "desk-token-42"


@pytest.fixture(scope="module")
def browser():
    driver = chromium()
    yield driver
    quit_chromium(driver)


@pytest.fixture
def station(broker):
    p = Publisher(broker)
    yield p
    p.close()


def _start(db, broker, port=0):
    d = Desk(db, (broker.host, broker.port), http=("127.0.0.1", port), token=TOKEN, tick_s=0.2).start()
    assert d.wait_connected(5)
    return d


def _open(browser, url):
    browser.get(url)
    assert wait_for(lambda: browser.execute_script("return document.body.dataset.loaded === 'yes'"), 10)
    browser.execute_script("window.__not_reloaded = true")


def _cards(browser):
    """(id, text) of every alarm card on the page, top to bottom."""
    return browser.execute_script(
        "return [...document.querySelectorAll('article.alarm')].map(e => [e.dataset.id, e.innerText])")


def _card_text(browser, alarm_id):
    return dict(_cards(browser)).get(alarm_id)


def _type(browser, element_id, text):
    e = browser.find_element("id", element_id)
    e.clear()
    e.send_keys(text)


def _click_ack(browser, alarm_id):
    browser.find_element("css selector", f"article.alarm[data-id='{alarm_id}'] button.ack-button").click()


def test_a_published_alarm_appears_live_and_is_acknowledged_only_with_the_token(broker, browser, station, tmp_path):
    png = tmp_path / "evidence.png"
    cv2.imwrite(str(png), np.full((90, 120, 3), (30, 30, 200), np.uint8))
    desk = _start(tmp_path / "desk.sqlite", broker)
    try:
        _open(browser, desk.url)
        a = station.alarm(station="ridge-north", rule="X", message="X 3", confidence=0.87, evidence=str(png))
        # within a few seconds on a loaded machine; the latency itself is measured by tools/bench_desk.py
        assert wait_for(lambda: _card_text(browser, a["id"]), 5), "the alarm did not appear on the page"
        assert browser.execute_script("return window.__not_reloaded === true")  # live, not by reloading
        text = _card_text(browser, a["id"])
        for words in ("X 3", "X: require medical assistance", "ridge-north", "87 %", "12.5 s into the video"):
            assert words in text, f"{words!r} not on the card: {text!r}"
        # the card is drawn before its image has arrived; wait for the image, then check its size
        width = (f"const i = document.querySelector(\"article[data-id='{a['id']}'] img\"); "
                 "return i && i.complete && i.naturalWidth")
        assert wait_for(lambda: browser.execute_script(width), 5), "the evidence image did not load"
        assert browser.execute_script(width) == 120  # the evidence image the desk serves, at its real size

        # no token: refused, and nothing changes
        _type(browser, "who", "Anna")
        browser.find_element("id", "token").clear()
        _click_ack(browser, a["id"])
        assert wait_for(lambda: "refused" in (_card_text(browser, a["id"]) or ""), 5)
        _type(browser, "token", "wrong")
        _click_ack(browser, a["id"])
        assert wait_for(lambda: "wrong desk token" in (_card_text(browser, a["id"]) or ""), 5)
        assert desk.store.alarm(a["id"])["acked_by"] is None

        # the token: acknowledged, recorded with who and when
        _type(browser, "token", TOKEN)
        _click_ack(browser, a["id"])
        assert wait_for(lambda: "acknowledged by Anna" in (_card_text(browser, a["id"]) or ""), 5)
        row = desk.store.alarm(a["id"])
        assert row["acked_by"] == "Anna" and abs(row["acked_at"] - time.time()) < 10

        # the station read more of the message: an update arrives as its own card naming the first
        upd = station.alarm(station="ridge-north", rule="X", message="X 35", updates=a["id"])
        assert wait_for(lambda: _card_text(browser, upd["id"]), 5), "the update did not appear on the page"
        assert f"update of alarm {a['id'][:8]}" in _card_text(browser, upd["id"])
        assert "update of" not in _card_text(browser, a["id"])
    finally:
        desk.close()


def test_history_survives_a_desk_restart_and_duplicates_show_once(broker, browser, station, tmp_path):
    db = tmp_path / "desk.sqlite"
    desk = _start(db, broker)
    port = desk.httpd.server_address[1]
    try:
        sos = station.alarm(station="valley", rule="SOS", message="SOS", evidence=None)
        station.alarm(**sos)  # heard twice
        v = station.alarm(station="ridge-north", rule="V", message="V")
        assert wait_for(lambda: desk.store.count() == 2, 5)
        desk.store.acknowledge(v["id"], "Bert")
        _open(browser, desk.url)
    finally:
        desk.close()
    assert wait_for(lambda: browser.execute_script("return document.body.dataset.live === 'no'"), 5)
    desk = _start(db, broker, port)  # same address: the open page reconnects by itself
    try:
        after = station.alarm(station="valley", rule="HELP", message="HELP")
        assert wait_for(lambda: [i for i, _ in _cards(browser)] == [after["id"], v["id"], sos["id"]], 8)
        assert browser.execute_script("return window.__not_reloaded === true")
        browser.refresh()
        assert wait_for(lambda: browser.execute_script("return document.body.dataset.loaded === 'yes'"), 10)
        assert [i for i, _ in _cards(browser)] == [after["id"], v["id"], sos["id"]]  # newest first, each once
        assert "no evidence" in _card_text(browser, sos["id"])
        assert "acknowledged by Bert" in _card_text(browser, v["id"])

        # filters: by station, by rule, also from the address
        browser.get(desk.url + "?station=valley")
        assert wait_for(lambda: browser.execute_script("return document.body.dataset.loaded === 'yes'"), 10)
        assert [i for i, _ in _cards(browser)] == [after["id"], sos["id"]]
        browser.get(desk.url + "?rule=V")
        assert wait_for(lambda: browser.execute_script("return document.body.dataset.loaded === 'yes'"), 10)
        assert [i for i, _ in _cards(browser)] == [v["id"]]
        late = station.alarm(station="valley", rule="SOS", message="SOS")  # live, but filtered out
        assert wait_for(lambda: desk.store.count() == 4, 5)
        time.sleep(0.3)
        assert [i for i, _ in _cards(browser)] == [v["id"]]
        from selenium.webdriver.support.ui import Select

        Select(browser.find_element("id", "rule-filter")).select_by_value("")
        assert wait_for(lambda: [i for i, _ in _cards(browser)][:1] == [late["id"]], 5)
    finally:
        desk.close()


def test_station_status_shows_alive_then_silent(broker, browser, station, tmp_path):
    desk = _start(tmp_path / "desk.sqlite", broker)
    try:
        _open(browser, desk.url)
        station.raw(heartbeat_topic("summit"),
                    json.dumps({"station": "summit", "state": "alive", "sent": time.time(), "interval": 1.0}), qos=0)
        station.alarm(station="summit", rule="SOS", message="SOS")

        def state():
            return browser.execute_script(
                "const e = document.querySelector(\".station[data-station='summit']\");"
                "return e && [e.dataset.state, e.innerText]")

        # the heartbeat and the alarm arrive separately: wait for the card to show both
        assert wait_for(lambda: (state() or [None])[0] == "alive" and "1 alarm today" in state()[1], 5), state()
        assert "last seen" in state()[1]
        assert wait_for(lambda: (state() or [None])[0] == "silent", 12), "the station never turned silent"
        assert browser.execute_script("return window.__not_reloaded === true")
    finally:
        desk.close()
