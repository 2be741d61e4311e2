"""`tools/bench_gesture.py --writer-users`: the shipped recipe trained on some of the writer's recordings reads
his others, none of which it was trained on."""


def test_the_writer_rows_train_on_three_recordings_a_letter_and_read_the_other_nine(load_tool, recordings_dir):
    bench = load_tool("bench_gesture")
    rows = bench.writer_rows(recordings_dir, 2, lambda *a: None)  # 2 simulated users: seconds, not minutes
    assert len(rows) == 2
    for row in rows.values():
        # S, K, O and L have 12 recordings, J one: 3 of each and J train, the other 36 test
        assert row["n"] == 36
        assert row["value"] >= 0.8  # so few simulated users that the writer's own 13 recordings dominate
