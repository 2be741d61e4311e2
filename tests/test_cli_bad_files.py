"""Every subcommand that reads a file, given a bad one, exits 2 with one stderr line naming the file, and
leaves no output behind."""
import subprocess
import sys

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
