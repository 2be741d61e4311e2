"""train-reader renders its composites as seeded tasks: the same dataset, bit for bit, on one process, a
local pool of two and a local Ray cluster, and the same trained weights whichever executor rendered them."""
import subprocess
import sys

import numpy as np
import pytest
import torch

from painter.executor import Executor
from reader import trainset as TS
from reader.cnn import NONE

CLASSES = ("S", "O", "3", NONE)


def _data(ex):
    return TS.make_dataset(3, seed=9, classes=CLASSES, executor=ex, per_class=1)


def test_dataset_is_identical_on_every_executor():
    X, y = _data(None)
    assert X.shape == (12, 64, 64) and list(np.bincount(y)) == [3, 3, 3, 3]
    assert X.max() == 1.0 and not np.array_equal(X[0], X[4])  # drawn, and each sample its own
    with Executor("local", workers=2, progress=False) as ex:
        X2, y2 = _data(ex)
    assert np.array_equal(X, X2) and np.array_equal(y, y2)
    other, _ = TS.make_dataset(3, seed=10, classes=CLASSES, per_class=1)
    assert not np.array_equal(X, other)
    pytest.importorskip("ray")
    with Executor("ray", workers=2, progress=False) as ex:
        X3, y3 = _data(ex)
    assert np.array_equal(X, X3) and np.array_equal(y, y3)


def _train(out, *extra):
    p = subprocess.run([sys.executable, "-m", "reader.cli", "train-reader", "--out", str(out), "--samples", "1",
                        "--epochs", "1", "--seed", "4", "--threads", "1", "--json", *extra],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    from safetensors import safe_open

    with safe_open(str(out), framework="pt") as f:  # the header's key order may differ: compare the contents
        return f.metadata(), {k: f.get_tensor(k) for k in f.keys()}


def test_train_reader_weights_do_not_depend_on_the_executor(tmp_path):
    meta, one = _train(tmp_path / "one.safetensors")
    meta2, two = _train(tmp_path / "two.safetensors", "--executor", "local", "--workers", "2")
    assert meta2 == meta and sorted(two) == sorted(one) and len(one) > 10
    assert all(torch.equal(one[k], two[k]) for k in one)  # bit for bit
    bad = subprocess.run([sys.executable, "-m", "reader.cli", "train-reader", "--out", str(tmp_path / "x"),
                          "--executor", "dask"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--executor" in bad.stderr and not (tmp_path / "x").exists()
