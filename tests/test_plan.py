"""Flight plans: within the limits everywhere, smooth, slow in curves and stopped at corners, LED-synced,
refused outside the geofence; and the exports reproduce the plan."""
import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from painter import export as E
from painter import glyphs as G
from painter.errors import InputError
from painter.plan import (CHAR_GAP_S, PEN_UP_DARK_MAX_S, FlightPlan, kinematics, plan_text)

TOL = 1.01


def _tok(name):
    return name if len(name) == 1 else f"<{name}>"


def _dark_runs(plan, t0=-np.inf, t1=np.inf):
    """Durations (s) of the LED-off stretches between t0 and t1."""
    m = (plan.t >= t0) & (plan.t <= t1)
    off, t = ~plan.led_on[m], plan.t[m]
    runs, start = [], None
    for k in range(len(t)):
        if off[k] and start is None:
            start = t[k - 1] if k else t[k]
        if not off[k] and start is not None:
            runs.append(t[k] - start)
            start = None
    return runs


@pytest.fixture(scope="module")
def all_plans():
    return {n: plan_text(_tok(n)) for n in G.SYMBOLS}


def test_every_glyph_within_limits_and_inside_a_character_short_pen_ups(all_plans):
    for name, plan in all_plans.items():
        speed, acc = kinematics(plan.t, plan.xyz)
        assert speed.max() <= plan.limits["v_max"] * TOL, name
        assert acc.max() <= plan.limits["a_max"] * TOL, name
        c = plan.chars[0]
        assert max(_dark_runs(plan, c["t0"], c["t1"]), default=0) < PEN_UP_DARK_MAX_S, name


def test_crazyflie_pieces_reproduce_the_plan_within_limits(all_plans):
    for name in "OX8M":
        plan = all_plans[name]
        pieces = E.crazyflie_pieces(plan)
        assert all(len(p) == 5 and all(len(c) == 8 for c in p[1:]) and p[0] > 0 for p in pieces)
        t, x = E.sample_pieces(pieces, 1000)
        _, v = E.sample_pieces(pieces, 1000, 1)
        _, a = E.sample_pieces(pieces, 1000, 2)
        ref = np.column_stack([np.interp(t, plan.t, plan.xyz[:, k]) for k in range(3)])
        assert np.linalg.norm(x - ref, axis=1).max() < 0.003, name
        assert abs(sum(p[0] for p in pieces) - plan.duration_s) < 1e-6
        assert np.linalg.norm(v, axis=1).max() <= plan.limits["v_max"] * TOL, name
        assert np.linalg.norm(a, axis=1).max() <= plan.limits["a_max"] * TOL, name
        # C2 across knots: position, velocity and acceleration continuous where pieces meet
        for cur, nxt in zip(pieces, pieces[1:]):
            c, n = np.column_stack(cur[1:4]), np.column_stack(nxt[1:4])
            for d in (0, 1, 2):
                np.testing.assert_allclose(E.polyval_cols(c, [cur[0]], d), E.polyval_cols(n, [0.0], d), atol=1e-5)


def test_curves_are_flown_without_stopping_and_slower_than_lines(all_plans):
    o = all_plans["O"]
    speed, _ = kinematics(o.t, o.xyz)
    lit = np.nonzero(o.led_on)[0]
    inner = lit[(o.t[lit] > o.t[lit[0]] + 0.5) & (o.t[lit] < o.t[lit[-1]] - 0.8)]
    assert speed[inner].min() > 0.3  # one smooth sweep, not stop-and-go at the font's vertices
    i = all_plans["I"]
    assert kinematics(i.t, i.xyz)[0].max() > speed.max() + 0.1  # a straight stroke goes faster than a curve
    assert o.chars[0]["t1"] - o.chars[0]["t0"] < 8.0


def test_sharp_corner_is_a_stop(all_plans):
    v = all_plans["V"]
    apex = np.argmin(v.xyz[:, 2] + 10 * ~v.led_on)  # the lowest lit point
    speed, _ = kinematics(v.t, v.xyz)
    assert speed[apex] < 0.05


def test_motion_is_jerk_limited(all_plans):
    for name in "OSW":
        p = all_plans[name]
        dt = np.diff(p.t)[0]
        jerk = np.linalg.norm(np.diff(p.xyz, 3, axis=0), axis=1) / dt**3
        assert jerk.max() < 2 * p.limits["a_max"] / 0.1 * 1.1, name


def test_inplace_gap_between_characters_and_same_place():
    plan = plan_text("HI")
    c0, c1 = plan.chars
    assert c1["t0"] - c0["t1"] >= CHAR_GAP_S - 1e-6
    assert not plan.led_on[(plan.t > c0["t1"] + 0.01) & (plan.t < c1["t0"] - 0.01)].any()
    h = plan.xyz[(plan.t >= c0["t0"]) & (plan.t <= c0["t1"])]
    i = plan.xyz[(plan.t >= c1["t0"]) & (plan.t <= c1["t1"])]
    assert abs(h[:, 0].mean() - i[:, 0].mean()) < 0.2 and np.all(plan.xyz[:, 1] == 0)


def test_row_layout_paints_side_by_side():
    plan = plan_text("HI", layout="row")
    c0, c1 = plan.chars
    x0 = plan.xyz[(plan.t >= c0["t0"]) & (plan.t <= c0["t1"]) & plan.led_on][:, 0]
    x1 = plan.xyz[(plan.t >= c1["t0"]) & (plan.t <= c1["t1"]) & plan.led_on][:, 0]
    assert x0.max() < x1.min()


def test_led_colour_while_painting_and_off_on_pen_up():
    plan = plan_text("T", color=(1, 0, 0))
    lit = plan.rgb[plan.led_on]
    c = plan.chars[0]
    assert np.all(lit == [1, 0, 0]) and len(_dark_runs(plan, c["t0"] + 0.015, c["t1"])) == 1  # T: bar, hop, stem


def test_geofence_refused_with_a_clear_error():
    with pytest.raises(InputError, match="leaves the flight volume"):
        plan_text("HELP", base=4.5)
    with pytest.raises(InputError, match="leaves the flight volume"):
        plan_text("H", volume={"min": [-0.2, -1, 0], "max": [0.2, 1, 3]})
    assert plan_text("H", volume={"min": [-1, -1, 0], "max": [1, 1, 3]}).limits["volume"]["max"] == [1, 1, 3]


def test_too_tall_for_the_station_refused_unless_faster():
    with pytest.raises(InputError, match="pen-up inside 'X'"):
        plan_text("X", height=2.0)
    plan = plan_text("X", height=2.0, v_max=2.5, a_max=6.0)
    c = plan.chars[0]
    assert max(_dark_runs(plan, c["t0"], c["t1"])) < PEN_UP_DARK_MAX_S


@pytest.mark.parametrize("kw, msg", [({"height": -1}, "height"), ({"v_max": 0}, "v-max"),
                                     ({"layout": "circle"}, "layout"), ({"color": (0, 0, 0)}, "colour")])
def test_bad_arguments(kw, msg):
    with pytest.raises(InputError, match=msg):
        plan_text("A", **kw)


def test_csv_and_crazyflie_and_qgc_files(tmp_path):
    plan = plan_text("LT")
    E.save(plan, tmp_path / "p.csv", "csv")
    rows = list(csv.reader(open(tmp_path / "p.csv")))
    assert rows[0] == ["t", "x", "y", "z", "r", "g", "b"] and len(rows) == len(plan.t) + 1
    np.testing.assert_allclose(np.array(rows[1:], float)[:, 1:4], plan.xyz, atol=1e-5)

    E.save(plan, tmp_path / "p.cf.json", "crazyflie")
    pieces, events = E.load_crazyflie(tmp_path / "p.cf.json")
    switches = np.count_nonzero(np.diff(plan.led_on.astype(int)))
    assert len(events) == switches + 1 and events[0][1] == (0.0, 0.0, 0.0)
    on_times = [t for t, c in events if max(c) > 0]
    for t in on_times:  # the LED switches on where the plan's LED does
        assert plan.led_on[np.searchsorted(plan.t, t)]
    assert pieces == E.crazyflie_pieces(plan)

    q = E.qgc_plan(plan, home=(10.0, 20.0, 5.0), led="servo:9:1000:1900")
    items = q["mission"]["items"]
    assert items[0]["command"] == 22 and items[-1]["command"] == 21
    servo = [it["params"][1] for it in items if it["command"] == 183]
    assert servo.count(1900) == switches // 2 + switches % 2
    lat = [it["params"][4] for it in items if it["command"] == 16]
    z = [it["params"][6] for it in items if it["command"] == 16]
    assert abs(min(lat) - 10.0) < 1e-4 and max(z) == pytest.approx(plan.xyz[:, 2].max(), abs=0.02)
    g = E.local_to_global([[0.0, 1000.0, 0.0], [1000.0, 0.0, 0.0]], home=(0.0, 0.0, 0.0))
    assert g[0, 0] == pytest.approx(1000 / 111319.5, rel=1e-3) and g[1, 1] == pytest.approx(1000 / 111319.5, rel=1e-3)
    with pytest.raises(InputError, match="LED output"):
        E.qgc_plan(plan, led="lamp")


def test_png(tmp_path):
    E.plot_png(plan_text("L"), tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["p.png"]


def test_hand_edited_crazyflie_file_refused(tmp_path):
    (tmp_path / "c.json").write_text(json.dumps({"pieces": [{"duration": 1, "x": [0] * 7}], "led_events": []}))
    with pytest.raises(InputError, match="c.json"):
        E.load_crazyflie(tmp_path / "c.json")


def test_plan_cli_formats_and_bad_input_leaves_no_file(tmp_path):
    cli = [sys.executable, "-c", "import sys; from reader.cli import main; sys.exit(main())"]
    out = subprocess.run(cli + ["plan", "--text", "V", "--out", str(tmp_path / "v.plan"), "--format", "qgc", "--json"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout.strip().splitlines()[-1])
    assert d["format"] == "qgc" and d["max_accel_mps2"] <= 2.0 * TOL
    assert json.loads((tmp_path / "v.plan").read_text())["fileType"] == "Plan"
    bad = subprocess.run(cli + ["plan", "--text", "V", "--out", str(tmp_path / "b.json"), "--base", "9"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "flight volume" in bad.stderr and not (tmp_path / "b.json").exists()
    assert len(bad.stderr.strip().splitlines()) == 1


def test_plan_file_roundtrip_keeps_chars(tmp_path):
    plan = plan_text("A1")
    plan.save(tmp_path / "p.json")
    back = FlightPlan.load(tmp_path / "p.json")
    assert [c["symbol"] for c in back.chars] == ["A", "1"]


def test_memory_batches_fit_the_crazyflie_and_keep_every_piece():
    pieces = E.crazyflie_pieces(plan_text("SO"))
    batches = E.memory_batches(pieces)
    assert all(1 <= len(b) <= E.CRAZYFLIE_MEMORY_PIECES for b in batches)
    assert [p for b in batches for p in b] == pieces and len(batches) >= len(pieces) / E.CRAZYFLIE_MEMORY_PIECES
