"""`gesture synth` gives the same files, byte for byte, on one process, a pool of two and a Ray cluster."""
import subprocess
import sys

import pytest


def _synth(out, *extra):
    p = subprocess.run([sys.executable, "-m", "reader.cli", "gesture", "synth", "--letters", "SO", "--users", "3",
                        "--per-user", "2", "--out", str(out), "--seed", "5", "--json", *extra],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return {f.name: f.read_bytes() for f in sorted(out.glob("*.csv"))}


def test_synth_is_identical_on_every_executor(tmp_path):
    one = _synth(tmp_path / "one")
    assert sorted(one) == [f"{s}_{i}.csv" for s in "OS" for i in range(1, 7)]
    assert _synth(tmp_path / "two", "--workers", "2") == one
    pytest.importorskip("ray")
    assert _synth(tmp_path / "ray", "--executor", "ray", "--workers", "2") == one
