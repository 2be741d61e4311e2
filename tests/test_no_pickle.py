"""A model file from the internet must not run code: pickles offered as models are refused, unexecuted."""
import os
import pickle
import subprocess
import sys

import pytest

from painter.errors import InputError
from painter.gesture import GestureModel
from reader.cnn import Reader


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):  # what a malicious pickle does on load
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture
def evil(tmp_path):
    marker = tmp_path / "pwned"
    data = pickle.dumps(_Payload(marker))
    paths = {}
    for name in ("model.skops", "model.safetensors", "model.pkl"):
        (tmp_path / name).write_bytes(data)
        paths[name] = tmp_path / name
    return paths, marker


def test_gesture_model_refuses_a_pickle(evil):
    paths, marker = evil
    for p in paths.values():
        with pytest.raises(InputError, match="pickle|skops"):
            GestureModel.load(p)
    assert not marker.exists()


def test_reader_model_refuses_a_pickle(evil):
    paths, marker = evil
    for p in paths.values():
        with pytest.raises(InputError, match="pickle|safetensors"):
            Reader.load(p)
    assert not marker.exists()


def test_cli_refuses_pickled_models_with_exit_2(evil, tmp_path):
    paths, marker = evil
    import numpy as np

    from painter.glove import ImuRecording, write_recording

    rec = tmp_path / "s_1.csv"
    write_recording(rec, ImuRecording(accel=np.tile([0.0, 0.0, 1.0], (50, 1))))
    import cv2

    img = tmp_path / "c.png"
    cv2.imwrite(str(img), np.zeros((64, 64, 3), np.uint8))
    for args in (["gesture", "classify", "--model", str(paths["model.skops"]), str(rec)],
                 ["read", "--model", str(paths["model.safetensors"]), str(img)]):
        p = subprocess.run([sys.executable, "-m", "reader.cli", *args], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not marker.exists()
