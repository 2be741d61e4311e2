"""Every subcommand that reads a file, given a bad one, exits 2 with one stderr line naming the file, and
leaves no output behind."""
import subprocess
import sys
from pathlib import Path

import pytest

GARBAGE = "\x00\x01garbage, not,what,you\nwant\n"


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    files = {
        "json": d / "bad.json",            # not JSON
        "csv": d / "s_1.csv",              # not three integer columns
        "video": d / "bad.mp4",            # not a video
        "png": d / "bad.png",              # not an image
        "model": d / "bad.skops",          # not a model
        "sqlite": d / "bad.sqlite",        # not a database
    }
    for p in files.values():
        p.write_text(GARBAGE)
    recs = d / "recs"
    recs.mkdir()
    (recs / "s_1.csv").write_text(GARBAGE)
    files["recs"] = recs
    files["out"] = d / "out"
    return files


CASES = {
    "gesture paper": ["gesture", "paper", "--data", "{recs}", "--json"],
    "gesture train": ["gesture", "train", "--out", "{out}/m.skops", "--data", "{recs}"],
    "gesture eval": ["gesture", "eval", "--model", "{model}", "--data", "{recs}", "--json"],
    "gesture classify": ["gesture", "classify", "{csv}"],
    "fly": ["fly", "--plan", "{json}", "--backend", "sim", "--log", "{out}/log.json"],
    "plot": ["plot", "--plan", "{json}", "--out", "{out}/p.png"],
    "render": ["render", "--log", "{json}", "--out", "{out}/v.mp4"],
    "render camera": ["render", "--log", "{json}", "--camera", "{json}", "--out", "{out}/v.mp4"],
    "composite": ["composite", "{video}", "--out", "{out}/c.png"],
    "read": ["read", "{png}", "--json"],
    "watch": ["watch", "--source", "{video}", "--alarms", "{out}/alarms.jsonl"],
    "evaluate conditions": ["evaluate", "--trials", "1", "--conditions", "{json}", "--json"],
    "evaluate gestures": ["evaluate", "--trials", "1", "--gestures", "{csv}", "--json"],
    "paint": ["paint", "--glove", "replay:{recs}", "--backend", "sim", "--model", "{model}"],
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_file_is_one_line_exit_2_and_no_output(bad, name):
    args = [a.format(**{k: str(v) for k, v in bad.items()}) for a in CASES[name]]
    p = subprocess.run([sys.executable, "-m", "reader.cli", *args], capture_output=True, text=True, timeout=180)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, (p.returncode, p.stderr[-500:])
    assert "Traceback" not in p.stderr
    assert len(lines) == 1, p.stderr
    named = [str(v) for k, v in bad.items() if any(str(v) in a for a in args) and k != "out"]
    assert any(n in lines[0] or n.rsplit("/", 1)[-1] in lines[0] for n in named), lines[0]
    assert not bad["out"].exists() or not any(bad["out"].iterdir())


@pytest.fixture
def plan_and_log(tmp_path):
    from painter.drones.sim import SimDrone
    from painter.plan import plan_text

    plan = plan_text("L")
    plan.save(tmp_path / "plan.json")
    SimDrone().fly(plan).save(tmp_path / "log.json")
    return tmp_path / "plan.json", tmp_path / "log.json"


def _one_line_exit_2(capsys, argv, *unchanged):
    from reader.cli import main

    before = [p.read_bytes() for p in unchanged]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert [p.read_bytes() for p in unchanged] == before
    return err[0]


@pytest.mark.parametrize("extra, says", [
    (["--wind", "nan"], "--wind must be a finite number"),
    (["--wind", "1e6"], "--wind must be in 0..15"),
    (["--seed", "-1"], "--seed must be >= 0"),
])
def test_a_bad_number_changes_no_flight_log(plan_and_log, capsys, extra, says):
    """`fly --wind nan` once wrote a log of NaNs over the one already there."""
    plan, log = plan_and_log
    assert says in _one_line_exit_2(capsys, ["fly", "--plan", str(plan), "--backend", "sim", "--log", str(log), *extra],
                                    plan, log)


@pytest.mark.parametrize("argv", [
    ["fly", "--plan", "{plan}", "--backend", "sim", "--log", "{plan}"],
    ["plot", "--plan", "{plan}", "--out", "{plan}"],
    ["render", "--log", "{log}", "--out", "{log}"],
])
def test_an_output_that_is_the_command_s_input_is_refused(plan_and_log, capsys, argv):
    plan, log = plan_and_log
    argv = [a.format(plan=plan, log=log) for a in argv]
    assert "is also the command's input" in _one_line_exit_2(capsys, argv, plan, log)


def test_a_model_named_json_is_refused_before_training(tmp_path, capsys):
    """Its card is written as NAME.json: a model called m.json was overwritten by its own card."""
    out = tmp_path / "m.json"
    msg = _one_line_exit_2(capsys, ["gesture", "train", "--out", str(out), "--model", "rf", "--synthetic-users", "2",
                                    "--letters", "SK"])
    assert "card" in msg and not out.exists()


def test_a_udp_glove_port_out_of_range_is_one_line(tmp_path, capsys):
    msg = _one_line_exit_2(capsys, ["gesture", "record", "--glove", "udp:127.0.0.1:99999", "--letters", "S",
                                    "--out", str(tmp_path / "rec")])
    assert "0..65535" in msg


def test_too_few_recordings_for_the_paper_split_is_one_line(tmp_path, capsys):
    from painter.glove import write_recording
    from painter.glovesim import synthetic_dataset

    for i, r in enumerate(synthetic_dataset("SKOLJ", 2, 1, seed=0)):
        write_recording(tmp_path / f"{r.label}_{i}.csv", r)
    assert "cannot be split" in _one_line_exit_2(capsys, ["gesture", "paper", "--data", str(tmp_path)])


def test_a_folder_given_as_a_model_output_is_refused_before_training(tmp_path, capsys):
    """train-reader trained, then failed to move its file onto the folder, and left NAME.tmp behind."""
    (tmp_path / "adir").mkdir()
    assert "is a folder" in _one_line_exit_2(capsys, ["train-reader", "--out", str(tmp_path / "adir"), "--samples",
                                                      "1", "--epochs", "1", "--workers", "1"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir"]


def test_fly_keeps_the_site_geofence_whatever_volume_the_plan_declares(tmp_path, capsys):
    """A plan file that declares its own volume of +-100 m passed its own check and flew 50 m out."""
    import json

    from painter.plan import plan_text
    from reader.cli import main

    d = plan_text("L").to_json()
    d["xyz"] = [[x + 50.0, y, z] for x, y, z in d["xyz"]]
    d["limits"]["volume"] = {"min": [-100, -100, -100], "max": [100, 100, 100]}
    plan, log = tmp_path / "far.json", tmp_path / "log.json"
    plan.write_text(json.dumps(d))
    assert "this site's flight volume" in _one_line_exit_2(
        capsys, ["fly", "--plan", str(plan), "--backend", "sim", "--log", str(log)], plan)
    assert not log.exists()
    # a site that really is that big says so
    assert main(["fly", "--plan", str(plan), "--backend", "sim", "--log", str(log), "--volume=40,-5,0,60,5,5"]) == 0
    assert log.exists()


def test_synth_into_a_folder_of_recordings_is_refused_and_changes_nothing(tmp_path, capsys):
    """It replaced K_1.csv, S_1.csv and manifest.json and left the other files, now described by nothing."""
    from reader.cli import main

    out = tmp_path / "syn"
    assert main(["gesture", "synth", "--letters", "SKOLJ", "--users", "1", "--per-user", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    files = sorted(out.iterdir())
    assert "already holds recordings" in _one_line_exit_2(
        capsys, ["gesture", "synth", "--letters", "SK", "--users", "1", "--per-user", "1", "--out", str(out)], *files)
    assert sorted(out.iterdir()) == files


@pytest.mark.parametrize("spec", ["127.0.0.1:99999", "127.0.0.1:0", "127.0.0.1:port"])
def test_a_bad_mqtt_port_is_refused_by_the_station(tmp_path, capsys, spec):
    from reader.alarms import parse_hostport
    from painter.errors import InputError

    with pytest.raises(InputError, match="1..65535"):
        parse_hostport(spec)


@pytest.mark.parametrize("change, says", [
    ({"text": None}, "text must be a string"),
    ({"chars": [{"symbol": "L"}]}, "chars[0]"),
    ({"chars": [{"symbol": "L", "t0": 2.0, "t1": 1.0}]}, "chars[0]"),
])
def test_a_plan_with_mistyped_fields_is_refused(tmp_path, change, says):
    """A plan with "text": null flew as 'None'; characters without times passed."""
    import json

    from painter.errors import InputError
    from painter.plan import FlightPlan, plan_text

    p = tmp_path / "p.json"
    p.write_text(json.dumps(dict(plan_text("L").to_json(), **change)))
    with pytest.raises(InputError, match=says.replace("[", r"\[").replace("]", r"\]")):
        FlightPlan.load(p)


def test_sitl_start_must_be_finite_and_above_ground(capsys):
    for start, says in (("nan,0,0", "finite numbers"), ("0,0,-100", "z >= 0")):
        assert says in _one_line_exit_2(capsys, ["sitl", "crazyflie", "--start", start])


def test_a_gesture_model_given_to_the_reader_is_one_clear_line(capsys):
    model = Path(__file__).parent.parent / "models" / "gesture.safetensors"
    img = Path(__file__).parent.parent / "models"  # any path: the model is refused first
    msg = _one_line_exit_2(capsys, ["read", "--model", str(model), str(img / "reader.json")])
    assert "not a reader model" in msg and msg.endswith(")")


def test_synth_with_no_letters_is_refused_before_making_its_folder(tmp_path, capsys):
    out = tmp_path / "none"
    assert "names no symbol" in _one_line_exit_2(capsys, ["gesture", "synth", "--letters", "", "--users", "1",
                                                          "--per-user", "1", "--out", str(out)])
    assert not out.exists()


def test_paint_refuses_a_letter_size_that_could_never_fit_before_opening_anything(tmp_path, capsys):
    """--height 100: every gesture was recognised, none could be planned, and paint exited 0."""
    logs = tmp_path / "logs"
    msg = _one_line_exit_2(capsys, ["paint", "--glove", f"replay:{tmp_path}", "--backend", "sim", "--height", "100",
                                    "--log-dir", str(logs)])
    assert "no letter fits" in msg and not logs.exists()


def test_a_torn_png_is_one_line_even_though_libpng_complains(tmp_path):
    """libpng writes "libpng error: Read Error" to the process's stderr itself, before our one line."""
    import cv2
    import numpy as np

    ok, buf = cv2.imencode(".png", np.random.default_rng(0).integers(0, 255, (200, 300, 3), dtype=np.uint8))
    torn = tmp_path / "torn.png"
    torn.write_bytes(buf.tobytes()[: len(buf) // 2])
    p = subprocess.run([sys.executable, "-m", "reader.cli", "read", str(torn)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [f"dronelight read: error: {torn}: not a readable image"], p.stderr


def test_record_from_a_garbled_replay_says_so_and_leaves_no_empty_folder(tmp_path, capsys):
    from reader.cli import main

    garbled = tmp_path / "garbled.csv"
    garbled.write_text("garbage\nmore,garbage\n1,2\n")
    out = tmp_path / "rec"
    assert main(["gesture", "record", "--glove", f"replay:{garbled}", "--letters", "S", "--out", str(out)]) == 1
    assert "after 3 garbled lines" in capsys.readouterr().err
    assert not out.exists()


def test_train_names_the_model_kind_by_its_file_and_refuses_a_mismatch(tmp_path, capsys):
    """`--out me/gesture.safetensors` without --model used to write a random forest (skops) under that name."""
    from painter.gesture import GestureModel
    from reader.cli import main

    assert "not written as .safetensors" in _one_line_exit_2(
        capsys, ["gesture", "train", "--out", str(tmp_path / "m.safetensors"), "--model", "rf",
                 "--synthetic-users", "2", "--letters", "SK"])
    assert main(["gesture", "train", "--out", str(tmp_path / "g.safetensors"), "--synthetic-users", "3",
                 "--letters", "SK", "--epochs", "1", "--negatives", "8"]) == 0
    assert GestureModel.load(tmp_path / "g.safetensors").kind == "strong"


def test_small_range_mistakes_are_one_line(tmp_path, capsys):
    import numpy as np

    from reader.render import write_video

    video = tmp_path / "dark.mp4"
    write_video((np.zeros((64, 96, 3), np.uint8) for _ in range(5)), video, 10.0)
    for argv, says in (
            (["gesture", "record", "--glove", f"replay:{tmp_path}", "--letters", "S", "--out", str(tmp_path / "r"),
              "--idle-timeout", "-1"], "--idle-timeout must be > 0"),
            (["composite", str(video), "--out", str(tmp_path / "c.png"), "--start", "-5"], "--start must be >= 0")):
        assert says in _one_line_exit_2(capsys, argv)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dark.mp4"]


def test_paint_that_cannot_reach_its_drone_leaves_no_log_folder(tmp_path, capsys, udp_port):
    logs = tmp_path / "logs"
    real = Path(__file__).parent.parent.parent / "shared/data/dronelight-glove/recordings"
    msg = _one_line_exit_2(capsys, ["paint", "--glove", f"replay:{real}", "--backend", "crazyflie", "--uri",
                                    f"udp://127.0.0.1:{udp_port}", "--log-dir", str(logs), "--max-gestures", "1"])
    assert "cannot connect" in msg and not logs.exists()


@pytest.mark.parametrize("shake", ["-1", "nan", "500"])
def test_a_bad_camera_shake_writes_no_video(plan_and_log, capsys, shake):
    plan, log = plan_and_log
    out = log.parent / "v.mp4"
    assert "--shake" in _one_line_exit_2(capsys, ["render", "--log", str(log), "--out", str(out), "--shake", shake], log)
    assert not out.exists()
