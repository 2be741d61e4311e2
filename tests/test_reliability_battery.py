"""The in-flight battery watch every real backend shares (`Drone._watch_battery`): a dip shorter than the
debounce does not land the vehicle, a sag that lasts does, and nothing counts on the ground or while landing."""
from __future__ import annotations

import time

import pytest

from painter.drones.base import Drone, DroneError


class Airframe(Drone):
    """A drone whose vehicle side is not needed here: only the battery watch is exercised."""

    name = "airframe"
    land_battery_v = 3.2
    low_battery_s = 0.5

    def connect(self): ...
    def preflight(self): raise AssertionError("the pre-flight check must refuse before asking the vehicle")
    def takeoff(self, position, duration_s): ...
    def fly_plan(self, plan): ...
    def flight_log(self, plan_start_s=0.0, text=""): ...
    def land(self): ...
    def emergency_stop(self): ...
    def close(self): ...


def _feed(drone, volts, seconds, step=0.02):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        drone._watch_battery(volts)
        time.sleep(step)
    return drone._watch_battery(volts)


def test_a_short_dip_is_ridden_out_and_a_lasting_sag_lands():
    d = Airframe()
    assert not _feed(d, 3.0, 0.5)  # on the ground: the watch does not count
    d.flying = True
    assert not _feed(d, 3.1, 0.1)  # a dip (a fast climb under load) ...
    assert not _feed(d, 3.6, 0.05)  # ... that recovers restarts the debounce
    assert not _feed(d, 3.1, 0.1) and not d.low_battery
    assert _feed(d, 3.1, 0.5)  # 0.6 s below: land
    assert d.low_battery.startswith("low battery: 3.10 V below 3.20 V for 0.5 s")
    assert d._stop_for()
    d._landing = True
    assert not d._stop_for()  # the landing itself is not cut short
    with pytest.raises(DroneError, match="battery went low on the last flight"):
        d.check()  # and the next flight on this pack is refused


def test_samples_while_landing_do_not_count():
    d = Airframe()
    d.flying, d._landing = True, True
    assert not _feed(d, 2.9, 0.4) and not d.low_battery
