"""tools/compare_readers.py reads every model on the very same composites."""
from pathlib import Path

import pytest

from reader.cnn import Reader, ReaderNet

SHIPPED = Path(__file__).resolve().parent.parent / "models" / "reader.safetensors"


@pytest.fixture(scope="module")
def tool(load_tool):
    return load_tool("compare_readers")


def test_the_same_model_twice_scores_the_same_and_an_untrained_one_scores_worse(tool, tmp_path):
    untrained = Reader(ReaderNet(39), aspect_gamma=Reader.load(SHIPPED).aspect_gamma).save(tmp_path / "untrained.safetensors")
    rows = tool.compare([SHIPPED, SHIPPED, untrained], per_class=1, clutter=4, priors=(10.0,))
    shipped, again, bad = rows
    assert {k: v for k, v in shipped.items() if k != "model"} == {k: v for k, v in again.items() if k != "model"}
    for k in ("held_out_777", "held_out_9191", "training_ranges"):
        assert 0 <= bad[k] <= 1 and 0 <= shipped[k] <= 1
    # the shipped reader reads the training ranges far better than chance (1/39); an untrained one does not
    assert shipped["training_ranges_true_box"] >= 0.6 > bad["training_ranges_true_box"]


def test_the_none_prior_is_applied_to_each_row(tool):
    plain, sure = tool.compare([SHIPPED], per_class=1, clutter=30, priors=(1.0, 1e9))
    assert (plain["none_prior"], sure["none_prior"]) == (1.0, 1e9)
    # weighed a billion times, `none` wins nearly everywhere: symbols are lost and no clutter is a symbol
    assert sure["training_ranges"] < plain["training_ranges"] - 0.3
    assert sure["none_false_positive_rate"] <= plain["none_false_positive_rate"]


def test_bad_priors_exit_with_a_usage_error(tool, capsys):
    with pytest.raises(SystemExit) as e:
        tool.main([str(SHIPPED), "--priors", "ten"])
    assert e.value.code == 2 and "--priors" in capsys.readouterr().err
