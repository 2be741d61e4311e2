"""`tools/bench_sim_to_real.py --set`: the constants a run may change, and the clear error for any other."""
from pathlib import Path

import pytest

from painter import gestnet
from painter import glovesim as GS

TOOLS = Path(__file__).resolve().parent.parent / "tools"


@pytest.fixture
def bench(monkeypatch, load_tool):
    monkeypatch.syspath_prepend(str(TOOLS))
    mod = load_tool("bench_sim_to_real")
    # every setting is undone after the test
    for name in ("USE_DURATION", "SEQ_LEN"):
        monkeypatch.setattr(gestnet, name, getattr(gestnet, name))
    monkeypatch.setattr(GS, "UNEVEN_PACE_P", GS.UNEVEN_PACE_P)
    monkeypatch.setitem(gestnet.AUG, "rot", gestnet.AUG["rot"])
    return mod


def test_net_prefix_sets_a_gestnet_constant_and_parses_booleans(bench):
    bench.apply_setting("net.USE_DURATION=0")
    assert gestnet.USE_DURATION is False
    bench.apply_setting("net.USE_DURATION=true")
    assert gestnet.USE_DURATION is True
    bench.apply_setting("net.SEQ_LEN=48")
    assert gestnet.SEQ_LEN == 48


def test_simulator_and_augmentation_settings(bench):
    bench.apply_setting("UNEVEN_PACE_P=0")
    assert GS.UNEVEN_PACE_P == 0
    bench.apply_setting("aug.rot=45")
    assert gestnet.AUG["rot"] == 45.0


@pytest.mark.parametrize("text, message", [
    ("net.USE_DURATION=2", "is not a bool"),
    ("net.NO_SUCH=1", "painter.gestnet has no constant"),
    ("NO_SUCH=1", "painter.glovesim has no constant"),
    ("aug.nope=1", "gestnet.AUG has no"),
    ("UNEVEN_PACE_P", "expected NAME=VALUE"),
])
def test_bad_settings_exit_with_one_line(bench, text, message):
    before = (gestnet.USE_DURATION, GS.UNEVEN_PACE_P)
    with pytest.raises(SystemExit) as e:
        bench.apply_setting(text)
    assert message in str(e.value) and "\n" not in str(e.value)
    assert (gestnet.USE_DURATION, GS.UNEVEN_PACE_P) == before
