"""Glove formats, the glove simulator, and the live sources (a pseudo-terminal as serial port, real UDP)."""
import json
import os
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from painter import glyphs as G
from painter.errors import InputError
from painter.glove import (MAX_GESTURE_S, ImuRecording, implausible, load_dataset, load_folder, load_recording,
                          load_stream, parse_stream, write_recording)
from painter.glovesim import (NON_GESTURES, random_user, simulate_gesture, simulate_non_gesture,
                              synthetic_dataset, synthetic_non_gestures)
from painter.glovesource import Segmenter, open_glove, parse_line


def test_paper_recordings_load_with_case_insensitive_labels(recordings_dir):
    recs, labels = load_dataset(recordings_dir)
    assert len(recs) == 49 and set(labels) == set("SKOLJ")
    k = [r for r in recs if r.label == "K"]
    assert len(k) == 12 and all(r.source.endswith(".csv") for r in k)
    for r in recs:  # acceleration in g: gravity is about 1 g, nothing beyond the +-2 g range
        assert 48 <= len(r) <= 90
        assert 0.6 < np.linalg.norm(r.accel.mean(axis=0)) < 1.2
        assert np.abs(r.accel).max() <= 32768 / 16384


def test_both_stream_formats_load_in_g_and_deg_per_s(streams_dir):
    raw = load_stream(streams_dir / "data_from_Arduino.csv")
    timed = load_stream(streams_dir / "imu_data.csv")
    for rec in (raw, timed):
        assert rec.gyro is not None and rec.gyro.shape == rec.accel.shape
        assert 0.7 < np.linalg.norm(np.median(rec.accel, axis=0)) < 1.3
    first = np.array([-1188, -688, 15536]) / 16384
    np.testing.assert_allclose(raw.accel[0], first)
    np.testing.assert_allclose(raw.gyro[0], np.array([-2720, -394, 3902]) / 131)
    assert 50 < timed.rate_hz < 58 and len(timed) == 2000


def test_stream_skips_garbled_rows_and_refuses_a_bad_header():
    rec = parse_stream("1,2,16384,0,0,0\ngarbage\n1,2,3\n5,6,16384,131,0,0\n")
    assert len(rec) == 2 and rec.extra["garbled"] == 2
    with pytest.raises(InputError, match="header"):
        parse_stream("t,Ax,Ay\n0,1,2\n")


def test_bad_recording_file_is_an_input_error_naming_the_file(tmp_path):
    bad = tmp_path / "S_1.csv"
    bad.write_text("1,2\n" * 20)
    with pytest.raises(InputError, match="S_1.csv"):
        load_recording(bad)
    with pytest.raises(InputError, match="no recordings"):
        load_folder(tmp_path / "empty") if (tmp_path / "empty").mkdir() is None else None


def test_simulated_gesture_is_physical_and_round_trips_the_paper_format(tmp_path):
    rng = np.random.default_rng(0)
    users = [random_user(rng) for _ in range(6)]
    for user in users:
        assert 0.2 <= user.size_m <= 0.6 and 40 < user.rate_hz < 60
        rec = simulate_gesture("S", user, rng)
        assert rec.label == "S" and rec.gyro is not None
        # at rest before the clasp and in the mean, the sensor sees about 1 g of gravity
        assert 0.6 < np.linalg.norm(rec.accel.mean(axis=0)) < 1.3
        assert np.abs(rec.accel).max() <= 2.0
        assert 0.3 < rec.duration_s < 6
        counts = rec.accel * 16384
        np.testing.assert_array_equal(counts, np.round(counts))  # int16 quantisation
        write_recording(tmp_path / "S_1.csv", rec)
        np.testing.assert_array_equal(load_recording(tmp_path / "S_1.csv").accel, rec.accel)


def test_simulated_hand_moves_within_the_users_effort_and_draws_a_letter_in_seconds():
    from painter.glovesim import hand_trajectory, letterform

    rng = np.random.default_rng(8)
    for _ in range(8):
        user = random_user(rng)
        xyz = hand_trajectory(letterform("S", user, rng), user, rng)
        acc = np.gradient(np.gradient(xyz, axis=0), axis=0) * 250.0**2
        # overlapping submovements can add up a little beyond one movement's limit, never to several g
        assert np.linalg.norm(acc, axis=1).max() < 1.6 * user.effort_g * 9.81 * 1.15
        assert 0.4 < len(xyz) / 250.0 < 4.0


def test_a_curve_starts_and_ends_at_rest_as_a_minimum_jerk_movement_does():
    """A round letter is traversed from rest to rest without creeping at the ends: the first and the last 5 %
    of the way take about as long as a minimum-jerk movement needs for them (17 % of the time), and the
    speed stays near its mean in between (a circle has the same curvature everywhere)."""
    from painter.glovesim import _power_law

    th = np.linspace(0, 2 * np.pi, 200)
    circle = np.column_stack([0.2 * np.cos(th), np.zeros_like(th), 0.2 * np.sin(th)])
    traj = _power_law(circle, 1.0, 250.0)
    way = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(traj, axis=0), axis=1))]) / 0.4 / np.pi
    assert abs(way[-1] - 1) < 0.02
    first, last = np.argmax(way >= 0.05) / len(way), 1 - np.argmax(way >= 0.95) / len(way)
    assert 0.1 < first < 0.22 and 0.1 < last < 0.22, (first, last)
    speed = np.linalg.norm(np.gradient(traj, axis=0), axis=1)
    assert speed.max() < 1.6 * speed.mean()


def test_simulator_draws_every_symbol_and_users_differ(tmp_path):
    recs = synthetic_dataset(G.SYMBOLS, users=1, per_user=1, seed=3)
    assert [r.label for r in recs] == list(G.SYMBOLS)
    for r in recs:  # every symbol survives the paper's file naming
        write_recording(tmp_path / f"{r.label}_1.csv", r)
    assert sorted(r.label for r in load_folder(tmp_path)) == sorted(G.SYMBOLS)
    a, b = synthetic_dataset("O", users=2, per_user=1, seed=5)
    assert not np.allclose(a.accel.mean(axis=0), b.accel.mean(axis=0), atol=0.02)  # glove fit, hand pose
    # the same seed gives the same data
    again = synthetic_dataset("O", users=2, per_user=1, seed=5)
    np.testing.assert_array_equal(again[0].accel, a.accel)


def test_a_simulated_user_is_the_same_however_many_are_simulated_and_wherever(tmp_path):
    """`gesture synth` writes the users `gesture train` trains on, and `gesture train --workers 2` simulates the
    same users (so trains the same model) as one process does: each user draws from their own stream."""
    from painter.executor import Executor
    from reader.cli import main

    assert main(["gesture", "synth", "--letters", "SO", "--users", "3", "--per-user", "1", "--seed", "4",
                 "--out", str(tmp_path / "sim"), "--json"]) == 0
    manifest = json.loads((tmp_path / "sim" / "manifest.json").read_text())
    sim, people, who = synthetic_dataset("SO", users=3, per_user=1, seed=4, return_users=True)
    assert who == [0, 0, 1, 1, 2, 2] and [json.loads(json.dumps(p.to_json())) for p in people] == [
        {k: v for k, v in u.items() if k not in ("user", "files")} for u in manifest["users"]]
    files = [tmp_path / "sim" / f for u in manifest["users"] for f in u["files"]]
    for rec, path in zip(sim, files, strict=True):
        written = load_recording(path)
        assert written.label == rec.label
        np.testing.assert_allclose(written.accel, rec.accel, atol=1e-9)
    last = synthetic_dataset("SO", users=3, per_user=1, seed=4)[4:]  # user 2 of 3 is user 2 of 60
    wide = synthetic_dataset("SO", users=60, per_user=1, seed=4)
    np.testing.assert_array_equal(wide[4].accel, last[0].accel)
    with Executor(workers=2, progress=False) as ex:
        apart = synthetic_dataset("SO", users=60, per_user=1, seed=4, executor=ex)
        neg = synthetic_non_gestures(70, seed=9, symbols="SO", executor=ex)
    assert all(np.array_equal(a.accel, b.accel) and a.label == b.label for a, b in zip(wide, apart))
    assert len(apart) == 120
    here = synthetic_non_gestures(70, seed=9, symbols="SO")
    assert all(np.array_equal(a.accel, b.accel) for a, b in zip(neg, here)) and len(neg) == 70
    # a non-gesture of seed s and index i is not drawn by user i of seed s
    assert not np.array_equal(synthetic_non_gestures(1, seed=4)[0].accel[:5], sim[0].accel[:5])


def test_non_gestures_have_no_label_and_shakes_are_fast():
    rng = np.random.default_rng(1)
    user = random_user(rng)
    for kind in NON_GESTURES:
        rec = simulate_non_gesture(kind, user, rng)
        assert rec.label is None and len(rec) >= 10
    shake = simulate_non_gesture("shake", user, rng).accel
    still = simulate_non_gesture("still", user, rng).accel
    assert np.diff(shake, axis=0).std() > 3 * np.diff(still, axis=0).std()
    # a wander lasts longer than the other kinds (0.2-2.3 s), but no longer than a gesture may
    wanders = [simulate_non_gesture("wander", random_user(rng), rng) for _ in range(20)]
    durations = [w.duration_s for w in wanders]
    assert min(durations) > 1.8 and max(durations) <= MAX_GESTURE_S and np.ptp(durations) > 2
    assert all(implausible(w) is None for w in wanders)


def _turned_deg(rec) -> float:
    """The largest angle (deg) gravity's direction in the sensor turns from where it was at the start."""
    a = gaussian_filter1d(rec.accel, 3, axis=0)
    d = a / np.linalg.norm(a, axis=1, keepdims=True)
    return float(np.degrees(np.arccos(np.clip(d @ d[0], -1, 1))).max())


def test_a_tilt_turns_gravity_between_the_axes_while_the_hand_stays_in_its_place():
    """The 'tilt' non-gesture (the paper's imu_data.csv is 38 s of them): the wrist turns the glove tens of
    degrees, so gravity moves between the sensor's axes as in a letter, but the hand does not travel, so the
    magnitude of what the sensor feels stays near 1 g, unlike in a letter drawn by the same person."""
    rng = np.random.default_rng(4)
    people = [random_user(rng) for _ in range(20)]
    tilts = [simulate_non_gesture("tilt", u, rng) for u in people]
    letters = [simulate_gesture("S", u, rng) for u in people]
    assert all(t.label is None and implausible(t) is None for t in tilts)
    assert np.median([_turned_deg(t) for t in tilts]) > 25 and min(_turned_deg(t) for t in tilts) > 5

    def spread(r):  # 5th to 95th percentile of |a|, g
        return float(np.ptp(np.percentile(np.linalg.norm(r.accel, axis=1), [5, 95])))
    spreads = [spread(t) for t in tilts]
    assert np.percentile(spreads, 75) < 0.3 and np.median(spreads) < np.median([spread(r) for r in letters]) / 4


def test_parse_line_units_and_garbage():
    a, g, f = parse_line("16384,0,-16384,131,0,0,700")
    np.testing.assert_allclose(a, [1, 0, -1])
    np.testing.assert_allclose(g, [1, 0, 0])
    assert f == 700
    a, g, f = parse_line("0.5,0,1", units="g")
    assert g is None and f is None and a[0] == 0.5
    assert parse_line("1,2") is None and parse_line("1,x,3") is None and parse_line("1,2,3,4,5") is None


def _lines_for(rec, flex=None, pad=25):
    counts = rec.to_raw_counts()
    g = rec.accel.mean(axis=0)
    rest = np.tile(np.round(g / np.linalg.norm(g) * 16384).astype(int), (pad, 1))  # the hand at rest: 1 g
    rows = [(r, 100) for r in rest] + [(r, 900) for r in counts] + [(r, 100) for r in rest]
    return [",".join(map(str, r)) + (f",{fx}" if flex else "") for r, fx in rows]


def test_segmenter_cuts_by_flex_and_by_motion_energy():
    rng = np.random.default_rng(2)
    rec = simulate_gesture("O", random_user(rng), rng)
    for flex in (True, False):
        seg, out = Segmenter(rec.rate_hz), []
        for ln in _lines_for(rec, flex) * 2:
            r = seg.push(*parse_line(ln))
            out += [r] if r is not None else []
        last = seg.flush()
        out += [last] if last is not None else []
        assert len(out) == 2
        if flex:
            assert all(len(r) == len(rec) for r in out)
        else:  # motion energy finds the gesture: most of it, plus at most the segmenter's margins before and
            # after it (pre_s, quiet_s) and 0.3 s of the hand settling into the rest pose of the lines around it
            margin = seg.pre_n + seg.quiet_n + int(0.3 * rec.rate_hz)
            assert all(0.5 * len(rec) < len(r) <= len(rec) + margin for r in out), ([len(r) for r in out], len(rec))


def test_without_a_flex_column_real_letters_are_cut_one_by_one_on_a_noisy_glove_resting_in_new_poses(
        recordings_dir, streams_dir, load_tool):
    """The paper's letters with rests of 1.5-3 s between them: the hand rests where the letter left it, then
    moves to the next letter's start pose, with 0.5, 1 and 2 times the rest noise of the paper's own glove
    stream (its first second and its quiet end). The old segmenter measured the motion from the pose at the
    start and ended a gesture below a fixed 0.05 g: on this glove it never ended, and every stream came out
    as one piece."""
    from painter.gesture import default_model

    # the streams of tools/bench_glove_stream.py, which measures this over more of them
    bench = load_tool("bench_glove_stream")
    noise = bench.rest_noise(streams_dir)
    real, model, read = load_folder(recordings_dir), default_model(), []
    rng = np.random.default_rng(3)
    for k_noise in (0.5, 1.0, 2.0):
        letters = [real[i] for i in rng.choice(len(real), 6, replace=False)]
        samples, spans = bench.stream(letters, noise, k_noise, (1.5, 3.0), rng)
        pieces, cuts = bench.cut(samples)
        for span, rec in zip(spans, letters):
            # in exactly one piece, which holds most of it (a still end, or a slow start, may be left out) and
            # at most 0.5 s of rest with it
            k = bench.piece_of(span, cuts)
            assert k is not None, (k_noise, span, cuts)
            read.append((model.predict([pieces[k]])[0][0], rec.label))
    assert sum(p == t for p, t in read) >= 16, read  # of 18: the shipped model reads the pieces as the letters


def test_a_clasp_held_far_longer_than_a_gesture_comes_out_once_and_whole_then_gestures_are_cut_again():
    from painter.glove import MAX_GESTURE_S

    rng = np.random.default_rng(5)
    user = random_user(rng)
    letters = [simulate_gesture(s, user, rng) for s in "SOSOSOSOSOS"]  # about 20 s of drawing, clasped throughout
    rate = letters[0].rate_hz
    moving = np.vstack([r.to_raw_counts() for r in letters])
    rest = np.tile(np.round(letters[0].accel[0] / np.linalg.norm(letters[0].accel[0]) * 16384).astype(int), (40, 1))
    one = letters[1].to_raw_counts()
    for flex in (True, False):
        rows = ([(r, 100) for r in rest] + [(r, 900) for r in moving] + [(r, 100) for r in rest]
                + [(r, 900) for r in one] + [(r, 100) for r in rest])
        seg, out = Segmenter(rate), []
        for r, fx in rows:
            got = seg.push(*parse_line(",".join(map(str, r)) + (f",{fx}" if flex else "")))
            out += [got] if got is not None else []
        out += [seg.flush()] if seg.active else []
        # not 6-second pieces of the long clasp, each then read as a letter: the clasp once, its whole length
        assert len(out) == 2, [round(r.duration_s, 1) for r in out]
        assert out[0].duration_s > max(MAX_GESTURE_S, 0.9 * len(moving) / rate)
        assert out[1].duration_s < 2 * one.shape[0] / rate  # the gesture after it, cut as before
    # past 10 times the limit the samples are counted, not kept
    seg = Segmenter(rate)
    n = 12 * seg.max_n
    for _ in range(n):
        assert seg.push(np.array([0.0, 0.0, 1.0]), None, 900) is None
    rec = seg.push(np.array([0.0, 0.0, 1.0]), None, 100)
    assert len(rec) == seg.keep_n < n and rec.extra["held_s"] == n / rate


def test_serial_source_through_a_pseudo_terminal():
    rng = np.random.default_rng(4)
    rec = simulate_gesture("L", random_user(rng), rng)
    master, slave = os.openpty()
    lines = _lines_for(rec, flex=True)
    lines.insert(10, "12,zz,1")           # garbled
    lines.insert(40, "123,45")            # partial
    def writer():
        for ln in lines:
            os.write(master, (ln + "\n").encode())
        time.sleep(0.1)
    t = threading.Thread(target=writer)
    with open_glove(f"serial:{os.ttyname(slave)}?baud=115200", idle_timeout_s=0.8) as glove:
        t.start()
        got = list(glove.gestures())
    t.join()
    os.close(master)
    os.close(slave)
    assert len(got) == 1 and len(got[0]) == len(rec)
    np.testing.assert_allclose(got[0].accel, rec.accel)
    assert glove.stats["garbled"] == 2 and glove.stats["gestures"] == 1 and glove.stats["lines"] == len(lines)


def test_udp_source_with_a_real_socket(udp_port):
    rng = np.random.default_rng(5)
    rec = simulate_gesture("S", random_user(rng), rng)
    lines = _lines_for(rec, flex=False, pad=40) + ["not,a,line"]
    with open_glove(f"udp:127.0.0.1:{udp_port}", idle_timeout_s=0.8) as glove:
        def sender():
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                for k in range(0, len(lines), 5):  # several lines per datagram, as a glove batching does
                    s.sendto("\n".join(lines[k:k + 5]).encode(), ("127.0.0.1", udp_port))
                    time.sleep(0.002)
        t = threading.Thread(target=sender)
        t.start()
        got = list(glove.gestures())
        t.join()
    assert len(got) == 1 and glove.stats["garbled"] == 1
    assert abs(len(got[0]) - len(rec)) < 0.5 * len(rec)


def test_replay_folder_and_stream(recordings_dir, streams_dir):
    with open_glove(f"replay:{recordings_dir}", realtime=False) as glove:
        recs = list(glove.gestures())
    assert len(recs) == 49 and glove.stats["gestures"] == 49
    with open_glove(f"replay:{streams_dir / 'imu_data.csv'}", realtime=False) as glove:
        gestures = list(glove.gestures())
    assert glove.stats["lines"] == 2000 and glove.stats["garbled"] == 0
    assert all(len(g) >= 10 for g in gestures)
    start = time.monotonic()
    with open_glove(f"replay:{recordings_dir}", realtime=True) as glove:
        next(iter(glove.gestures()))
    assert time.monotonic() - start > 0.8  # J_1 lasts about 1 s at the recorded rate
    with pytest.raises(InputError):
        open_glove("bluetooth:xx")


def test_record_a_users_gestures_from_a_udp_glove_without_overwriting(tmp_path, udp_port, capsys):
    """`gesture record`: each prompted symbol takes the glove's next gesture (flex-cut, over a real UDP socket)
    and is saved in the paper's format after the numbers already in the folder; a glove that goes silent
    before the last symbol leaves what was recorded and says what is missing (exit 1); a clasp held longer than
    a gesture is not saved, and the symbol is asked for again."""
    from reader.cli import main

    rng = np.random.default_rng(12)
    user = random_user(rng)
    recs = [simulate_gesture(s, user, rng) for s in "SO"]
    # before the O, a clasp held 8 s (longer than any gesture): not saved, the O is asked for again
    held = ImuRecording(accel=np.tile(recs[0].accel[-1], (400, 1)), rate_hz=recs[0].rate_hz)
    lines = [ln for r in (recs[0], held, recs[1]) for ln in _lines_for(r, flex=True)] + ["garbled,line"]
    out = tmp_path / "me"
    out.mkdir()
    (out / "s_1.csv").write_text("1,2,3\n")  # an earlier session's S, whatever its case

    def sender():
        time.sleep(0.3)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for k in range(0, len(lines), 5):
                s.sendto("\n".join(lines[k:k + 5]).encode(), ("127.0.0.1", udp_port))
                time.sleep(0.002)

    t = threading.Thread(target=sender)
    t.start()
    rc = main(["gesture", "record", "--glove", f"udp:127.0.0.1:{udp_port}", "--letters", "SOS", "--out", str(out),
               "--idle-timeout", "1.5", "--json"])
    t.join()
    stdout, stderr = capsys.readouterr()
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert rc == 1 and summary["missing"] == ["S"] and summary["garbled_lines"] == 1
    assert [Path(p).name for p in summary["recorded"]] == ["S_2.csv", "O_1.csv"]
    assert (out / "s_1.csv").read_text() == "1,2,3\n"
    for rec, path in zip(recs, summary["recorded"]):
        back = load_recording(path)
        assert back.label == rec.label and len(back) == len(rec)
        np.testing.assert_allclose(back.accel, rec.accel, atol=1 / 16384)
    assert "draw S (3 of 3)" in stderr and stderr.strip().splitlines()[-1].endswith("1 of 3 not recorded (S)")
    assert "not a gesture (8.0 s, longer than a gesture (6 s)), not saved: draw O again" in stderr


def test_an_uneven_pace_retimes_the_same_path_a_slow_start_leaving_more_of_the_way_for_later():
    """`_change_pace` keeps the path and its duration and moves the speed: with a positive drift the first
    half of the time covers well under half of the way (a careful start, a fast finish), with a negative one
    well over half; a retimed letter that would need more than the effort limit is drawn more slowly."""
    from painter.glovesim import _change_pace, _peak_accel, _power_law

    th = np.linspace(0, 2 * np.pi, 200)  # a circle of 20 cm drawn from rest to rest in 2 s, at 250 Hz
    circle = _power_law(np.column_stack([0.1 * np.cos(th), np.zeros_like(th), 0.1 * np.sin(th)]), 2.0, 250.0)

    def way_by_half_time(xyz):
        way = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))])
        return way[len(way) // 2] / way[-1]

    assert abs(way_by_half_time(circle) - 0.5) < 0.02
    for drift, lo, hi in ((0.7, 0.15, 0.4), (-0.7, 0.6, 0.85)):
        out = _change_pace(circle, drift, np.random.default_rng(0), 250.0)
        assert abs(len(out) - len(circle)) <= 2
        # the same path: every retimed point lies on the (slightly rounded) circle
        np.testing.assert_allclose(np.linalg.norm(out[:, [0, 2]], axis=1), 0.1, atol=3e-3)
        assert lo < way_by_half_time(out) < hi, (drift, way_by_half_time(out))
    fast = _change_pace(circle, 0.7, np.random.default_rng(0), 250.0)
    limit = 0.5 * _peak_accel(fast, 250.0)
    slowed = _change_pace(circle, 0.7, np.random.default_rng(0), 250.0, max_accel=limit)
    # within 20 %: the retimed path is interpolated linearly between its 250 Hz samples, and the kinks that
    # leaves add a little acceleration (the arm's low-pass after it smooths them: under 3 mg in a recording)
    assert _peak_accel(slowed, 250.0) <= 1.2 * limit and len(slowed) > 1.3 * len(fast)


def test_a_share_of_users_draw_at_an_uneven_pace_each_with_a_habit_per_symbol(monkeypatch):
    """About UNEVEN_PACE_P of simulated people have a pace habit; a person's habit for a symbol is the same
    at every recording and differs between symbols; with the share set to 0 nobody has one."""
    from painter import glovesim as GS

    rng = np.random.default_rng(11)
    users = [GS.random_user(rng) for _ in range(400)]
    habits = [GS._pace_habit(u, "S") for u in users]
    share = np.mean([h is not None for h in habits])
    assert abs(share - GS.UNEVEN_PACE_P) < 0.07, share
    for u, h in zip(users, habits):
        if h is not None:
            assert GS._pace_habit(u, "S") == h and abs(h) <= GS.PACE_DRIFT
            assert GS._pace_habit(u, "L") is not None and GS._pace_habit(u, "L") != h
    monkeypatch.setattr(GS, "UNEVEN_PACE_P", 0.0)
    assert all(GS._pace_habit(u, "S") is None for u in users)
