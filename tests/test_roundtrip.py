"""The round-trip evaluation: seeded trials give the same figures on any number of workers; conditions parse strictly."""
import json
from pathlib import Path

import numpy as np
import pytest

from painter.errors import InputError
from reader.conditions import Conditions
from reader.roundtrip import PICTURES, evaluate, plan_trials

SMALL = {"width": 480, "height": 270, "distance_m": [5, 6], "letter_height_m": [0.8, 0.8]}


def _strip(results):
    return [{k: v for k, v in r.items() if k not in PICTURES} for r in results]


@pytest.mark.slow
def test_trials_are_identical_for_one_or_two_workers():
    one = evaluate(trials=2, letters="LV", conditions=SMALL, negatives=1, workers=1, seed=3)
    two = evaluate(trials=2, letters="LV", conditions=SMALL, negatives=1, workers=2, seed=3)
    assert _strip(one["results"]) == _strip(two["results"])
    s = one["summary"]
    assert s["trials"] == 2 and s["negative_trials"] == 1
    assert set(s["per_symbol"]) == {"L", "V"}
    for r in one["results"]:
        if not r.get("negative") and r["rms_error_m"] is not None:
            assert r["rms_error_m"] < 0.05  # the simulated drone really painted it


def test_trials_are_balanced_over_symbols_and_seeded():
    specs, negs = plan_trials(6, "SOS", "synthetic", Conditions().to_json(), 2, 7, False)
    assert [s["symbol"] for s in specs] == ["S", "O", "S", "S", "O", "S"]
    assert len(negs) == 2 and all(n["seed"] == 7 for n in negs)


def test_conditions_draw_cameras_within_their_ranges():
    cond = Conditions.from_json({"distance_m": [6, 7], "hfov_deg": [40, 45], "scene": ["city"]})
    rng = np.random.default_rng(0)
    for _ in range(20):
        d = cond.draw(rng)
        cam = d["camera"]
        dist = np.linalg.norm(np.subtract(cam.position, cam.look_at))
        assert 5.99 <= dist <= 7.01 or cam.position[2] == 0.3
        assert 40 <= cam.hfov_deg <= 45 and d["scene"] == "city"
        uv, front = cam.project(np.array([cam.look_at]))
        assert front[0] and np.allclose(uv[0], [cam.width / 2, cam.height / 2], atol=1)


def test_a_roll_range_turns_the_cameras_and_conditions_without_one_draw_the_trials_as_before():
    plain, level = Conditions(), Conditions.from_json({"roll_deg": [0, 0]})
    tilted = Conditions.from_json({"roll_deg": [-20, 20]})
    rolls = []
    for i in range(10):
        a, b, c = (cond.draw(np.random.default_rng(i)) for cond in (plain, level, tilted))
        assert a["camera"] == b["camera"] and a["camera"].roll_deg == 0.0
        assert c["camera"].position == a["camera"].position  # the same camera, turned
        rolls.append(c["camera"].roll_deg)
    assert all(-20 <= r <= 20 for r in rolls) and np.ptp(rolls) > 10


def test_a_shake_range_is_drawn_only_when_asked_for():
    plain, shaky = Conditions(), Conditions.from_json({"shake_px": [1, 3]})
    for i in range(10):
        a, b = plain.draw(np.random.default_rng(i)), shaky.draw(np.random.default_rng(i))
        assert a["shake_px"] == 0.0 and 1 <= b["shake_px"] <= 3
        assert a["camera"] == b["camera"]  # the same camera, shaking
    assert Conditions.from_json(Conditions.from_json({"shake_px": [0, 2]}).to_json()).shake_px == (0.0, 2.0)


@pytest.mark.parametrize("bad, message", [
    ({"distance_m": [8, 5]}, "low <= high"),
    ({"shake_px": [-1, 2]}, "shake_px"),
    ({"shake_px": [0, 500]}, "shake_px"),
    ({"roll_deg": [-200, 0]}, "roll_deg"),
    ({"distance_m": 5}, "range"),
    ({"scene": ["moon"]}, "scene"),
    ({"wind": [0, 1]}, "unknown"),
    ({"width": 10}, "width"),
    ({"station_threshold": 0}, "station_threshold"),
    ({"station_threshold": "high"}, "station_threshold"),
    ({"station_threshold": 2.5}, "station_threshold"),
    ([1, 2], "object"),
])
def test_bad_conditions_are_refused(tmp_path, bad, message):
    p = tmp_path / "c.json"
    p.write_text(json.dumps(bad))
    with pytest.raises(InputError, match=message):
        Conditions.load(p)


def test_shipped_condition_files_load_and_every_probe_changes_the_default():
    root = Path(__file__).resolve().parent.parent / "datasets" / "conditions"
    default = Conditions.load(root / "default.json").to_json()
    for name in ("default.json", "hard.json", "extreme.json"):
        Conditions.load(root / name)
    probes = sorted((root / "probes").glob("*.json"))
    assert len(probes) >= 14
    for path in probes:
        raw = json.loads(path.read_text())
        changed = {k for k, v in Conditions.load(path).to_json().items() if v != default[k]}
        assert raw.get("description") and changed, (path.name, changed)


@pytest.mark.slow
def test_report_names_the_command_and_shows_every_stage(tmp_path):
    import cv2

    from reader.report import write_report

    res = evaluate(trials=2, letters="VL", conditions=dict(SMALL, roll_deg=[10, 20]), negatives=1, workers=1,
                   seed=4, keep_images=True)
    s = res["summary"]
    md = write_report(tmp_path, s, res["results"], "dronelight evaluate --trials 2 --seed 4").read_text()
    painted = [r for r in res["results"] if not r.get("negative")]
    assert painted and all(10 <= r["roll_deg"] <= 20 for r in painted)  # each trial says how its camera stood
    assert '"roll_deg": [10' in md  # and the report's conditions line names the range
    assert "dronelight evaluate --trials 2 --seed 4" in md and "(seed 4;" in md
    assert f"| {s['roundtrip_accuracy']:.4f} |" in md and f"{s['negative_trials']} / {s['false_alarms']}" in md
    pictures = ["confusion_gesture.png", "confusion_roundtrip.png", "examples.png"]
    if any(r.get("read") is not None for r in res["results"] if not r.get("negative")):
        pictures += ["confusion_reader.png", "tracking_errors.png"]
    for name in pictures:
        assert f"]({name})" in md
        img = cv2.imread(str(tmp_path / name))
        assert img is not None and img.shape[0] > 50 and img.std() > 5, name  # a real picture, not a blank


def test_a_long_lens_station_reads_a_far_letter_with_the_automatic_threshold():
    """Trial 10 of seed 1 through a 20-30 deg lens (`datasets/conditions/probes/tele.json`), moved 26-30 m
    away: the LED stands under a fixed threshold of 50 and nothing is read; the conditions' default
    `station_threshold` (auto, as `watch`'s) reads the K. (At the probe's own 19.6 m the threshold of 50
    missed it too, until lights were found on the brightest of each 2x2 pixels rather than their mean.)"""
    from reader.roundtrip import run_trial

    tele = json.loads((Path(__file__).parent.parent / "datasets/conditions/probes/tele.json").read_text())
    assert "station_threshold" not in tele
    tele["distance_m"] = [26.0, 30.0]
    spec = {"index": 10, "seed": 1, "symbol": "K", "keep_images": False}
    assert run_trial(dict(spec, conditions=dict(tele, station_threshold=50)))["read"] == "none"
    assert run_trial(dict(spec, conditions=tele))["read"] == "K"
    assert run_trial(dict(spec, conditions=dict(tele, station_threshold="auto")))["read"] == "K"
    assert Conditions.from_json(tele).to_json()["station_threshold"] == "auto"


@pytest.mark.parametrize("conditions, index, symbol", [("default", 47, "J"), ("hard", 176, "Y"), ("extreme", 174, "W"),
                                                     ("default", 86, "K")])
def test_the_painting_light_is_not_lost_to_a_dim_passing_light_beside_it(conditions, index, symbol):
    """Trials (seed 0) that the automatic threshold once lost: it sees a beacon's dim glow, which flickers
    about it. The J's LED lit 24 px from the glow's track and took it over (it was then dropped with the
    glow as a steady mover); the Y's second stroke lit 19 px below the glow's line while the glow was under
    the threshold for a frame; the W's light went on where an earlier piece of the glow would have been by
    then, and was judged with it. The K's last stroke began with a stray spot 18 px from where its light
    went on, and looked lit up moving (a passing glow, not a stroke) until both first steps had to be fast.
    Each is read right."""
    from reader.roundtrip import run_trial

    cond = json.loads((Path(__file__).parent.parent / f"datasets/conditions/{conditions}.json").read_text())
    out = run_trial({"index": index, "seed": 0, "symbol": symbol, "keep_images": False, "conditions": cond})
    assert out["gesture"] == symbol and out["read"] == symbol, out


@pytest.mark.parametrize("index, symbol", [(1, "B"), (4, "E"), (13, "N")])
def test_a_far_led_is_found_on_the_brightest_of_each_four_pixels(index, symbol):
    """Trials of `datasets/conditions/probes/far.json` (seed 1: a 1 m letter 24 m away through a 50-70 deg
    lens). The LED is a point a pixel or two wide, and the station found lights on the mean of each 2x2
    pixels, which divided its peak by 2-3: the B was not seen at all and the E lost a stroke (read F). On
    the brightest of the four pixels both are read. The N, lit at rest, was dropped whole as a light that
    lit up moving: its dim centre wandered as far per 0.1 s as half its later speed."""
    from reader.roundtrip import run_trial

    cond = json.loads((Path(__file__).parent.parent / "datasets/conditions/probes/far.json").read_text())
    out = run_trial({"index": index, "seed": 1, "symbol": symbol, "keep_images": False, "conditions": cond})
    assert out["distance_m"] > 23 and out["gesture"] == symbol and out["read"] == symbol, out


def test_a_light_leaving_a_corner_at_a_low_frame_rate_is_followed():
    """Trial 15 of seed 1 of the default conditions filmed at 4-6 fps: leaving a corner of the P, the LED
    moved 13 px (half resolution) in one frame while its speed over the last 0.5 s was near 0. A track's
    reach allowed 20 px/s of speeding up (8 px here), the light was lost and the P read as nothing."""
    from reader.roundtrip import run_trial

    cond = json.loads((Path(__file__).parent.parent / "datasets/conditions/default.json").read_text())
    cond["fps"] = [4.0, 6.0]
    out = run_trial({"index": 15, "seed": 1, "symbol": "P", "keep_images": False, "conditions": cond})
    assert out["gesture"] == "P" and out["read"] == "P", out


@pytest.mark.parametrize("conditions, index, symbol", [("hard", 66, "2"), ("extreme", 36, "heart")])
def test_a_far_stroke_that_starts_slowly_is_not_taken_for_a_light_lit_up_moving(conditions, index, symbol):
    """Trials (seed 0) lost by an intermediate version that found lights on the brightest of each 2x2 pixels
    but placed them at the unweighted centre of their pixel mask. The mask grows by whole pixels, so the
    centre jumped half a pixel between frames: the single stroke of a 2 10.8 m away, starting slowly,
    looked lit up at speed (6 px/s over its first 0.1 s against 11 px/s later) and was dropped, and so was a
    heart's. A light is now placed at its brightness-weighted centre. (Both read right on the mean of each
    2x2 pixels, the version before.)"""
    from reader.roundtrip import run_trial

    cond = json.loads((Path(__file__).parent.parent / f"datasets/conditions/{conditions}.json").read_text())
    out = run_trial({"index": index, "seed": 0, "symbol": symbol, "keep_images": False, "conditions": cond})
    assert out["gesture"] == symbol and out["read"] == symbol, out


@pytest.mark.parametrize("index", [10, 48])
def test_half_a_k_read_at_a_pen_up_raises_no_y_alarm(index):
    """Trials 10 and 48 of seed 0 (default conditions) paint a K. At the pen-up before its last stroke the
    station reads the character so far, K's upper arm and stem, and alarms at once if it matches a rule with
    confidence 0.8 (`Station._peek`). A reader never shown half a letter read it as Y at 0.84 and raised a Y
    alarm 2.2 s before the K was finished; one trained with first strokes as `none`
    (`reader.trainset.PARTIAL_NONE`) raises none, and still reads the whole K."""
    from reader.roundtrip import run_trial

    cond = json.loads((Path(__file__).parent.parent / "datasets/conditions/default.json").read_text())
    out = run_trial({"index": index, "seed": 0, "symbol": "K", "keep_images": False, "conditions": cond})
    assert out["gesture"] == "K" and out["read"] == "K" and out["alarm_rule"] is None, out


def test_a_car_s_lamps_lit_before_the_watch_began_are_no_character():
    """Trial 164 of seed 0 (extreme conditions, a city 11 m away) paints an M. A car's two lamps were already
    shining in the video's first frame and drove slowly off; the station took them for the painting, built a
    character of their patches and read it as X: an X alarm ("medical help") for an M. A light found in the
    watch's first `PRELIT_S` was not seen to light up, so it is now a passer-by until it proves otherwise."""
    from reader.roundtrip import run_trial

    cond = json.loads((Path(__file__).parent.parent / "datasets/conditions/extreme.json").read_text())
    out = run_trial({"index": 164, "seed": 0, "symbol": "M", "keep_images": False, "conditions": cond})
    assert out["gesture"] == "M" and out["read"] == "M" and out["alarm_rule"] is None, out


def test_a_gestures_folder_with_a_file_not_named_for_its_letter_is_refused_before_any_trial(tmp_path):
    """Its label comes from the name: such a file once ran every trial and then failed in the summary."""
    real = Path(__file__).parent.parent.parent / "shared/data/dronelight-glove/recordings"
    if not real.is_dir():
        pytest.skip("the shared glove recordings are not here")
    (tmp_path / "s_1.csv").write_bytes((real / "s_1.csv").read_bytes())
    (tmp_path / "notes.csv").write_bytes((real / "s_2.csv").read_bytes())
    with pytest.raises(InputError, match="notes.csv is not named"):
        plan_trials(2, "ALL", str(tmp_path), Conditions().to_json(), 0, 0, False)


def test_evaluate_exits_1_when_every_task_failed(tmp_path, capsys):
    """Letters 10 m tall leave the flight volume: every trial fails (twice), and the run must not look fine."""
    from reader.cli import main

    cond = tmp_path / "c.json"
    cond.write_text(json.dumps(dict(SMALL, letter_height_m=[10, 10])))
    assert main(["evaluate", "--trials", "1", "--negatives", "0", "--workers", "1", "--letters", "L",
                 "--conditions", str(cond)]) == 1
    assert "every one of the 1 tasks failed" in capsys.readouterr().err


def test_the_report_shows_what_was_drawn_for_a_gesture_the_glove_stage_got_wrong(tmp_path, capsys):
    """A still hand filed as a K is rejected, so nothing is painted: its failure row shows the glove's
    accelerometer and the model's likeliest classes, and results.json still holds every figure."""
    import cv2

    from reader.cli import main

    folder = tmp_path / "gestures"
    folder.mkdir()
    rng = np.random.default_rng(0)
    counts = np.round([0, 0, 16384] + rng.normal(0, 40, (80, 3))).astype(int)
    (folder / "K_1.csv").write_text("\n".join(",".join(map(str, row)) for row in counts) + "\n")
    report = tmp_path / "report"
    assert main(["evaluate", "--trials", "1", "--negatives", "0", "--workers", "1", "--gestures", str(folder),
                 "--report", str(report), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["gesture_accuracy"] == 0.0
    results = json.loads((report / "results.json").read_text())["results"]
    assert results[0]["gesture"] == "-" and not set(PICTURES) & set(results[0])
    md = (report / "report.md").read_text()
    assert "| 0 | K | - (" in md and "![](failure_0_gesture.png)" in md
    img = cv2.imread(str(report / "failure_0_gesture.png"))
    assert img is not None and img.shape[1] > 300 and img.std() > 5


def test_a_simulated_gesture_keeps_the_path_drawn_on_request_and_is_the_same_recording():
    from painter.glovesim import random_user, simulate_gesture
    from reader.report import gesture_png

    rec = simulate_gesture("F", random_user(np.random.default_rng(5)), np.random.default_rng(6))
    kept = simulate_gesture("F", random_user(np.random.default_rng(5)), np.random.default_rng(6), keep_path=True)
    np.testing.assert_array_equal(rec.accel, kept.accel)
    path = kept.extra["hand_xyz"]
    assert "hand_xyz" not in rec.extra and path.shape[1] == 3
    assert 0.1 < np.ptp(path[:, 2]) < 1.0  # a letter's height, in metres, up the drawing plane
    import cv2

    top = [("F", 0.5), ("P", 0.3), ("E", 0.1)]
    both = cv2.imdecode(np.frombuffer(gesture_png(kept, "F", top), np.uint8), cv2.IMREAD_COLOR)
    trace = cv2.imdecode(np.frombuffer(gesture_png(rec, "F", top), np.uint8), cv2.IMREAD_COLOR)
    assert both.shape[1] > 1.4 * trace.shape[1]  # the path drawn beside the accelerometer trace
