"""`tools/bench_gesture.py --writer-users`: the shipped recipe trained on some of the writer's recordings reads
his others, none of which it was trained on."""
import json

from painter.glove import load_folder


def test_the_writer_rows_train_on_some_of_his_recordings_and_read_the_others(load_tool, recordings_dir):
    bench = load_tool("bench_gesture")
    rows = list(bench.writer_rows(load_folder(recordings_dir), 2, lambda *a: None).items())  # 2 simulated users: seconds
    assert len(rows) == 6
    for name, row in rows[:2]:
        # S, K, O and L have 12 recordings, J one: 3 of each and J train, the other 36 test
        assert "trained on" in name and row["n"] == 36
        assert row["value"] >= 0.8  # so few simulated users that the writer's own 13 recordings dominate
    for (name, row), letter in zip(rows[2:], "KLOS"):
        # one letter recorded once (its recording 1) beside all the others: its other 11 test
        assert name.endswith(f"{letter} recorded once, the others all") and row["n"] == 11
        assert json.loads(row["note"]).keys() == {letter}
