"""Gesture recognition: the paper's features and protocol, rf and strong models, rejection, saving, the CLI."""
import json
import pickle

import numpy as np
import pytest

from painter import glyphs as G
from painter.errors import InputError
from painter.gesture import (REJECT, GestureModel, default_model, evaluate, paper_features, paper_protocol,
                             train_rf, train_strong)
from painter.glove import ImuRecording, load_folder
from painter.glovesim import (random_user, simulate_gesture, simulate_non_gesture, synthetic_dataset,
                              synthetic_non_gestures)

def test_paper_features_are_window_means_of_the_smoothed_signal():
    const = np.tile([0.1, -0.2, 0.9], (57, 1))
    f = paper_features(ImuRecording(accel=const))
    assert f.shape == (30,)
    np.testing.assert_allclose(f.reshape(3, 10), np.repeat(const[:1].T, 10, axis=1), atol=1e-9)
    ramp = np.column_stack([np.arange(100.0), -np.arange(100.0), np.zeros(100)]) / 100
    f = paper_features(ramp).reshape(3, 10)  # a low-pass leaves a ramp alone: means of 10-sample windows
    np.testing.assert_allclose(f[0], (np.arange(10) * 10 + 4.5) / 100, atol=1e-3)
    np.testing.assert_allclose(f[1], -f[0], atol=1e-9)
    with pytest.raises(InputError):
        paper_features(np.zeros((9, 3)))


def test_the_low_pass_of_many_gestures_at_once_is_scipys_filtfilt_of_each(recordings_dir):
    """`_smoothed_many` filters all gestures in one pass each way; every gesture must come out exactly as the
    paper's filtfilt makes it, short ones (whose odd extension is shorter) and real recordings included."""
    from scipy.signal import butter, filtfilt

    from painter.gesture import _smoothed_many, exemplar_sequences, feature_matrix

    rng = np.random.default_rng(4)
    recs = [rng.normal(size=(n, 3)) for n in (10, 11, 12, 13, 14, 57, 120)] + load_folder(recordings_dir)[:6]
    b, a = butter(3, 0.2)
    want = [filtfilt(b, a, getattr(r, "accel", r), axis=0, padlen=min(12, len(getattr(r, "accel", r)) - 1))
            for r in recs]
    for got, ref in zip(_smoothed_many(recs), want):
        np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(feature_matrix(recs), np.vstack([paper_features(r) for r in recs]))
    one = [exemplar_sequences([r])[0] for r in recs]
    np.testing.assert_allclose(exemplar_sequences(recs), one, rtol=0, atol=1e-15)
    pos = np.linspace(0, len(want[-1]) - 1, 32)  # the resampling is np.interp's
    np.testing.assert_allclose(one[-1][:, 0], np.interp(pos, np.arange(len(want[-1])), want[-1][:, 0]), atol=1e-12)
    many = [rng.normal(size=(int(n), 3)) for n in rng.integers(10, 90, 1100)]  # more than one pass holds
    for got, x in zip(_smoothed_many(many), many):
        np.testing.assert_array_equal(got, filtfilt(b, a, x, axis=0, padlen=min(12, len(x) - 1)))
    with pytest.raises(InputError):
        _smoothed_many([np.zeros((20, 3)), np.zeros((9, 3))])


def test_paper_protocol_on_the_shared_recordings(recordings_dir):
    # the paper's grid takes a minute on a busy machine; `gesture paper` and the benchmark run it in full
    res = paper_protocol(load_folder(recordings_dir), seed=0, grid={"n_estimators": [50, 100], "max_depth": [2, 3]})
    assert res["excluded"] == {"J": 1}  # one recording cannot be both trained and tested on
    assert res["classes"] == ["K", "L", "O", "S"] and res["n_train"] + res["n_test"] == 48
    assert res["n_test"] == 20 and np.array(res["confusion"]).sum() == 20
    assert res["best_params"]["n_estimators"] in (50, 100) and res["best_params"]["max_depth"] in (2, 3)
    assert res["accuracy"] >= 0.9 and res["recall"] == pytest.approx(res["accuracy"])


@pytest.fixture(scope="module")
def small_sets():
    train = synthetic_dataset("SOL", users=12, per_user=2, seed=1)
    test = synthetic_dataset("SOL", users=8, per_user=2, seed=99)  # users never seen in training
    neg = synthetic_non_gestures(24, seed=5, symbols="SOL")
    return train, test, neg


def test_rf_learns_simulated_users_and_rejects_non_gestures(small_sets):
    train, test, neg = small_sets
    model = train_rf(train, negatives=neg, n_estimators=60)
    assert REJECT in model.classes and 0 < model.threshold < 1
    res = evaluate(model, test)
    assert res["accuracy"] > 0.6 and res["n"] == len(test)  # chance is 1/3
    assert sum(res["confusion"]["S"].values()) == 16
    new_neg = synthetic_non_gestures(40, seed=77, symbols="SOL")
    rejected = np.mean([lab == REJECT for lab, _ in model.predict(new_neg)])
    assert rejected > res["rejected"] / res["n"]


def test_strong_model_trains_in_seconds_and_round_trips_without_pickle(small_sets, tmp_path):
    train, test, neg = small_sets
    # 36 calibration gestures: with 18 the 5 % quantile is their minimum, and one odd gesture sets the threshold
    calibration = synthetic_dataset("SOL", users=6, per_user=2, seed=42) + synthetic_non_gestures(12, seed=43,
                                                                                                 symbols="SOL")
    model = train_strong(train, negatives=neg, epochs=30, width=16, seed=0, calibration=calibration, frr=0.05)
    assert model.kind == "strong" and model.classes[-1] == REJECT
    assert model.card["n_calibration"] == len(calibration) and model.card["calibration_false_rejection"] <= 0.1
    res = evaluate(model, test)
    assert res["accuracy"] > 0.6
    rejected = np.mean([lab == REJECT for lab, _ in model.predict(synthetic_non_gestures(40, seed=77, symbols="SOL"))])
    assert rejected > res["rejected"] / res["n"]
    path = model.save(tmp_path / "g.safetensors")
    assert path.read_bytes()[8:9] == b"{"  # safetensors: 8-byte length, then a JSON header
    card = json.loads((tmp_path / "g.json").read_text())
    assert card["kind"] == "strong" and card["classes"] == model.classes
    back = GestureModel.load(path)
    a, b = back.predict(test[:5]), model.predict(test[:5])
    assert [x for x, _ in a] == [x for x, _ in b]
    np.testing.assert_allclose([c for _, c in a], [c for _, c in b], rtol=1e-5)
    assert GestureModel.load(tmp_path / "g.json").classes == model.classes  # the card points at its model


def test_an_ensemble_averages_its_members_and_is_calibrated_again(small_sets, tmp_path, capsys):
    from reader.cli import main

    train, test, neg = small_sets
    a = train_strong(train, negatives=neg, epochs=8, width=16, seed=0, context=0)  # members may differ in depth
    b = train_strong(train, negatives=neg, epochs=8, width=16, seed=1, context=2)
    pa, pb = a.save(tmp_path / "a.safetensors"), b.save(tmp_path / "b.safetensors")
    rc = main(["gesture", "combine", str(pa), str(pb), "--out", str(tmp_path / "ab.safetensors"),
               "--calibration-users", "3", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0 and summary["members"] == 2
    both = GestureModel.load(tmp_path / "ab.safetensors")
    mean = (a.predict_proba(test) + b.predict_proba(test)) / 2
    np.testing.assert_allclose(both.predict_proba(test), mean, rtol=1e-4, atol=1e-6)
    assert [m["seed"] for m in both.card["ensemble"]] == [0, 1]
    assert [m["context"] for m in both.card["ensemble"]] == [0, 2]
    assert both.card["n_calibration"] == 3 * 3 + 40  # 3 users x 3 symbols, and the non-gestures
    assert both.threshold == pytest.approx(summary["threshold"], abs=1e-4)
    assert both.threshold not in (a.threshold, b.threshold)  # its own threshold, not a member's
    other = train_strong(synthetic_dataset("SO", users=3, per_user=1, seed=3), epochs=1, width=16)
    po = other.save(tmp_path / "o.safetensors")
    rc = main(["gesture", "combine", str(pa), str(po), "--out", str(tmp_path / "x.safetensors")])
    err = capsys.readouterr().err
    assert rc == 2 and "different symbols" in err and not (tmp_path / "x.safetensors").exists()
    # an ensemble given to combine adds its members: a shipped pair extended by a third network
    c = train_strong(train, negatives=neg, epochs=8, width=16, seed=2)
    pc = c.save(tmp_path / "c.safetensors")
    rc = main(["gesture", "combine", str(tmp_path / "ab.safetensors"), str(pc), "--out", str(tmp_path / "abc.safetensors"),
               "--calibration-users", "3", "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["members"] == 3
    three = GestureModel.load(tmp_path / "abc.safetensors")
    assert [m["seed"] for m in three.card["ensemble"]] == [0, 1, 2]
    mean = (a.predict_proba(test) + b.predict_proba(test) + c.predict_proba(test)) / 3
    np.testing.assert_allclose(three.predict_proba(test), mean, rtol=1e-4, atol=1e-6)
    rc = main(["gesture", "combine", str(pa), "--out", str(tmp_path / "x.safetensors")])
    assert rc == 2 and "at least two" in capsys.readouterr().err and not (tmp_path / "x.safetensors").exists()


def test_an_ensemble_of_models_fitted_to_a_glove_keeps_its_mount(small_sets, tmp_path, capsys):
    """`gesture combine` once dropped `glove_mount`: a user whose board sits turned, who had fitted the mount
    and then combined two models, got a model that read their glove as the paper's again."""
    from scipy.spatial.transform import Rotation

    from reader.cli import main

    train, test, neg = small_sets
    turn = np.round(Rotation.from_euler("z", 180, degrees=True).as_matrix(), 6).tolist()
    paths = []
    for seed in (0, 1):
        m = train_strong(train, negatives=neg, epochs=4, width=16, seed=seed)
        m.card.update(glove_mount=turn, glove_mount_fit={"recordings": 6, "symbols": ["K", "O", "S"]})
        paths.append(m.save(tmp_path / f"m{seed}.safetensors"))
    a, b = (GestureModel.load(p) for p in paths)
    assert a.mount is not None
    rc = main(["gesture", "combine", *map(str, paths), "--out", str(tmp_path / "ab.safetensors"),
               "--calibration-users", "3"])
    assert rc == 0
    both = GestureModel.load(tmp_path / "ab.safetensors")
    np.testing.assert_allclose(both.mount, turn)
    assert both.card["glove_mount_fit"]["recordings"] == 6
    mean = (a.predict_proba(test) + b.predict_proba(test)) / 2  # each member reads through the mount
    np.testing.assert_allclose(both.predict_proba(test), mean, rtol=1e-4, atol=1e-6)
    # models fitted to different gloves are refused, and nothing is written
    c = GestureModel.load(paths[1])
    c.card.pop("glove_mount")
    pc = c.save(tmp_path / "c.safetensors")
    capsys.readouterr()
    rc = main(["gesture", "combine", str(paths[0]), str(pc), "--out", str(tmp_path / "x.safetensors")])
    assert rc == 2 and "glove mounts" in capsys.readouterr().err and not (tmp_path / "x.safetensors").exists()


def test_pickle_and_garbage_model_files_are_refused(tmp_path):
    (tmp_path / "m.pkl").write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(InputError, match="m.pkl"):
        GestureModel.load(tmp_path / "m.pkl")
    with pytest.raises(InputError, match="no such"):
        GestureModel.load(tmp_path / "none.skops")


def test_shipped_model_knows_every_symbol_and_reads_a_simulated_sos():
    model = default_model()
    assert set(model.symbols) == set(G.SYMBOLS)
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(3):
        user = random_user(rng)
        hits += [lab for lab, _ in model.predict([simulate_gesture(s, user, rng) for s in "SOS"])] == list("SOS")
    assert hits >= 2


def test_a_hand_held_still_or_wandering_far_longer_than_a_gesture_is_not_a_gesture():
    from painter.glove import MAX_GESTURE_S, ImuRecording
    from scipy.ndimage import gaussian_filter1d

    model = default_model()
    rng = np.random.default_rng(1)
    pose = np.array([-0.4, 0.05, 0.8])
    still = pose + rng.normal(0, 0.01, (1500, 3))  # 30 s at 50 Hz: the shipped network alone read it as M
    wander = gaussian_filter1d(rng.normal(0, 1, (500, 3)), 5, axis=0)
    wander = pose + 0.3 * wander / wander.std()  # 10 s of a glove moving about: read as N
    long = [ImuRecording(accel=a, rate_hz=50.0) for a in (still, wander)]
    assert [lab for lab, _ in model.predict(long)] == [REJECT, REJECT]
    # the rule is the length alone: a letter of a simulated user is read ...
    user = random_user(np.random.default_rng(3))
    letter = simulate_gesture("O", user, np.random.default_rng(4))
    assert model.predict([letter])[0][0] == "O"
    # ... and the same letter with the hand then held still until past the limit is not
    rest = np.repeat(letter.accel[-1:], int(MAX_GESTURE_S * letter.rate_hz) + 1 - len(letter), axis=0)
    too_long = ImuRecording(accel=np.vstack([letter.accel, rest]), rate_hz=letter.rate_hz)
    assert too_long.duration_s > MAX_GESTURE_S and model.predict([too_long]) == [(REJECT, 1.0)]


def test_a_clasped_hand_drifting_about_for_a_few_seconds_is_not_a_gesture():
    """A wander (the clasped hand drifting about, shapeless, for 2-5.8 s: shorter than MAX_GESTURE_S, so no
    rule of length rejects it) is not a letter, while the letters of the same simulated people are read.
    The model shipped before 2026-12-24, never shown a non-gesture longer than 2.3 s, read 65 % of them as a
    letter (arrow, Z, 7); the shipped one is trained with them."""
    model = default_model()
    rng = np.random.default_rng(11)
    people = [random_user(rng) for _ in range(30)]
    wanders = [simulate_non_gesture("wander", user, rng) for user in people]
    assert min(w.duration_s for w in wanders) > 1.8
    assert np.mean([lab == REJECT for lab, _ in model.predict(wanders)]) >= 0.9
    letters = [simulate_gesture(s, user, rng) for user in people[:10] for s in "SOHELP"]
    assert np.mean([lab == r.label for (lab, _), r in zip(model.predict(letters), letters)]) >= 0.9


def test_a_wrist_tilted_with_the_hand_in_its_place_is_not_a_gesture():
    """A tilt (the wrist turns the glove 20-90 deg, the hand stays about where it is: the paper's
    imu_data.csv is 38 s of them) moves gravity between the sensor's axes as a letter does. The model shipped
    before the simulator had tilts read a quarter of them as a letter, mostly arrow (an ICAO sign); the
    shipped one is trained with them, and still reads the same people's letters."""
    model = default_model()
    rng = np.random.default_rng(12)
    people = [random_user(rng) for _ in range(40)]
    tilts = [simulate_non_gesture("tilt", user, rng) for user in people]
    assert np.mean([lab == REJECT for lab, _ in model.predict(tilts)]) >= 0.9
    letters = [simulate_gesture(s, user, rng) for user in people[:10] for s in "SOHELP"]
    assert np.mean([lab == r.label for (lab, _), r in zip(model.predict(letters), letters)]) >= 0.9


def _turned_board(user, rpy_deg):
    """The same person wearing a glove whose board sits turned by `rpy_deg` from the paper's."""
    import dataclasses
    return dataclasses.replace(user, mount_rpy_deg=tuple(np.add(user.mount_rpy_deg, rpy_deg)))


def test_a_glove_whose_board_sits_turned_is_read_once_its_mount_is_fitted_from_a_few_recordings(tmp_path, capsys):
    """A glove built with its board turned 180 deg (or upside down, or at a slant) is what an open design
    gets. The shipped model reads such a glove's letters as other letters; `gesture mount` finds, from one
    recording each of SOHELP, the turn that reads them, and the model it writes reads the user's other
    gestures as the nominal glove's are read. The recordings and the model's weights are not changed."""
    from painter.glove import write_recording
    from reader.cli import main

    rng = np.random.default_rng(21)
    fit_dir, test = tmp_path / "mine", []
    fit_dir.mkdir()
    for i, rpy in enumerate([(0, 0, 180), (180, 0, 0), (30, -20, 130)]):
        user = _turned_board(random_user(rng), rpy)
        (fit_dir / str(i)).mkdir()
        for s in "SOHELP":
            write_recording(fit_dir / str(i) / f"{s}_1.csv", simulate_gesture(s, user, rng))
        test.append([simulate_gesture(s, user, rng) for s in G.SYMBOLS])
    shipped = default_model()
    for i, recs in enumerate(test):
        assert evaluate(shipped, recs)["accuracy"] < 0.8
        out = tmp_path / f"m{i}.safetensors"
        assert main(["gesture", "mount", "--data", str(fit_dir / str(i)), "--out", str(out), "--json"]) == 0
        res = json.loads(capsys.readouterr().out)
        assert res["accuracy_after"] == 1.0 and res["accuracy_after"] > res["accuracy_before"] and res["angle_deg"] > 20
        fitted = GestureModel.load(out)
        assert np.allclose(fitted.mount, res["glove_mount"]) and fitted.threshold == shipped.threshold
        assert evaluate(fitted, recs)["accuracy"] >= 0.9
    rc = main(["gesture", "mount", "--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.safetensors")])
    assert rc == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1 and not (tmp_path / "x.safetensors").exists()


def test_record_reads_back_what_was_drawn_and_names_gesture_mount_when_the_glove_reads_as_other_letters(
        tmp_path, capsys):
    """After recording, `gesture record` says how the model reads each new recording. A glove whose board is
    turned 180 deg reads as other letters, and the user is pointed to `gesture mount`; a nominal glove is
    read as drawn and nothing is suggested."""
    from painter.glove import write_recording
    from reader.cli import main

    rng = np.random.default_rng(23)
    for rpy, hint in (((0, 0, 180), True), ((0, 0, 0), False)):
        user = _turned_board(random_user(rng), rpy)
        src, out = tmp_path / f"glove{rpy[2]}", tmp_path / f"mine{rpy[2]}"
        src.mkdir()
        for s in "EHLOPS":  # a replayed folder comes in name order
            write_recording(src / f"{s}_1.csv", simulate_gesture(s, user, rng))
        assert main(["gesture", "record", "--glove", f"replay:{src}", "--letters", "EHLOPS", "--out", str(out),
                     "--json"]) == 0
        captured = capsys.readouterr()
        read = json.loads(captured.out.strip().splitlines()[-1])["read_as"]
        right = sum(r == s for r, s in zip(read, "EHLOPS"))
        assert len(read) == 6 and (right < 3 if hint else right >= 5)
        assert ("gesture mount --data" in captured.err) == hint
    rc = main(["gesture", "record", "--glove", f"replay:{src}", "--letters", "S", "--out", str(tmp_path / "none"),
               "--model", str(tmp_path / "missing.safetensors")])
    assert rc == 2 and not (tmp_path / "none").exists()


def test_a_glove_that_sits_as_the_papers_keeps_its_mount():
    """Fitting the mount of a nominal glove changes nothing: the board as it is reads the recordings as well
    as any turn (`MOUNT_KEEP_NATS`), so no rotation is stored and predictions are the same."""
    from painter.gesture import fit_mount

    rng = np.random.default_rng(22)
    shipped = default_model()
    for _ in range(3):
        user = random_user(rng)
        fitted, res = fit_mount(shipped, [simulate_gesture(s, user, rng) for s in "SOHELP"])
        assert res["angle_deg"] == 0 and np.allclose(fitted.mount, np.eye(3))
        recs = [simulate_gesture(s, user, rng) for s in "KXVNY"]
        assert fitted.predict(recs) == shipped.predict(recs)
    with pytest.raises(InputError, match="does not know"):
        fit_mount(shipped, [ImuRecording(accel=np.ones((40, 3)), label="%")])
    with pytest.raises(InputError, match="two different symbols"):
        fit_mount(shipped, [simulate_gesture("S", user, rng) for _ in range(3)])


def test_cli_synth_train_eval_classify(tmp_path, capsys):
    from reader.cli import main  # in-process: one torch import for all the commands

    def run(*args):
        rc = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return rc, out, err

    out = tmp_path / "sim"
    rc, stdout, _ = run("gesture", "synth", "--letters", "SO", "--users", "3", "--per-user", "2", "--out", out,
                        "--seed", "2", "--json")
    assert rc == 0 and json.loads(stdout)["files"] == 12
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["users"]) == 3 and len(manifest["users"][0]["files"]) == 4
    assert sorted(p.name for p in out.glob("S_*.csv"))[:2] == ["S_1.csv", "S_2.csv"]
    model = tmp_path / "m.skops"
    assert run("gesture", "train", "--out", model, "--synthetic-users", "6", "--letters", "SO",
               "--negatives", "30")[0] == 0
    rc, stdout, _ = run("gesture", "eval", "--model", model, "--data", out, "--json")
    res = json.loads(stdout)
    assert rc == 0 and {"accuracy", "n", "rejected", "per_class", "confusion"} <= set(res) and res["n"] == 12
    files = sorted(out.glob("*.csv"))[:3]
    rc, stdout, _ = run("gesture", "classify", "--model", model, *files)
    assert rc == 0 and len(stdout.split()) == 3 and set(stdout.split()) <= {"S", "O", REJECT}
    rc, _, err = run("gesture", "eval", "--model", model, "--data", tmp_path / "nothing")
    assert rc == 2 and len(err.strip().splitlines()) == 1
    rc, _, err = run("gesture", "synth", "--users", "0", "--out", tmp_path / "x")
    assert rc == 2 and "--users" in err
    rc, _, err = run("gesture", "train", "--out", tmp_path / "c.safetensors", "--synthetic-users", "2",
                     "--letters", "SO", "--context", "9")
    assert rc == 2 and "--context" in err and not (tmp_path / "c.safetensors").exists()
    for share in ("1", "-0.1"):
        rc, _, err = run("gesture", "train", "--out", tmp_path / "c.safetensors", "--synthetic-users", "2",
                         "--letters", "SO", "--real-share", share)
        assert rc == 2 and "--real-share" in err and not (tmp_path / "c.safetensors").exists()
    rc, _, _ = run("gesture", "train", "--out", tmp_path / "c.safetensors", "--data", out, "--synthetic-users", "2",
                   "--letters", "SO", "--epochs", "1", "--real-share", "0.5", "--json")
    card = json.loads((tmp_path / "c.json").read_text())  # 12 recordings from files among 2 x 2 x 2 + 100 simulated
    assert rc == 0 and card["real_share"] == 0.5 and card["n_real"] == 12
    assert card["real_weight"] == pytest.approx(0.5 * 108 / (0.5 * 12), abs=1e-3)
    from painter.gestnet import AUG_USER

    assert card["user_augmentation"] == AUG_USER


@pytest.mark.parametrize("n_real,n_sim", [(5, 1250), (49, 285_000), (13, 47_500), (3, 600)])
def test_the_users_recordings_are_drawn_their_share_of_the_time_however_many_simulated(n_real, n_sim):
    """49 recordings beside 6000 simulated users are drawn as often, as a share, as 5 beside 100: with a fixed
    weight of 10 they were 0.17 % of the shipped model's draws and 3.8 % of a 5-letter model's."""
    from painter.gesture import REAL_SHARE, real_weight

    w = real_weight(n_real, n_sim)
    assert n_real * w / (n_real * w + n_sim) == pytest.approx(REAL_SHARE)
    assert real_weight(n_real, n_sim, 0.2) > w


def test_the_users_own_recordings_are_augmented_more_and_the_simulated_ones_as_before(recordings_dir):
    """One recording of a letter must stand for every way its writer draws it (`gestnet.AUG_USER`): a real S
    augmented as the user's varies more in its timing and its length than augmented as a simulated gesture,
    and the simulated gestures of a batch come out the same with or without the user's recordings beside them
    (the random draws do not depend on which rows are the user's)."""
    import torch

    from painter import gestnet

    raw, dur = gestnet.raw_sequences(load_folder(recordings_dir)[:1] * 400)
    raw, dur = torch.from_numpy(raw), torch.from_numpy(dur)

    def draws(user: bool):
        mask = torch.full((len(dur),), user)
        return gestnet.augment(raw, dur, torch.Generator().manual_seed(5), True, mask)

    plain, own = draws(False), draws(True)
    assert torch.equal(plain, gestnet.augment(raw, dur, torch.Generator().manual_seed(5), True))
    spread = lambda x: float(x[:, :3].std(dim=0).mean())  # noqa: E731  the motion channels, draw to draw
    assert spread(own) > 1.3 * spread(plain)
    assert float(own[:, 7, 0].std()) > 2 * float(plain[:, 7, 0].std())  # log duration
    mixed = torch.zeros(len(dur), dtype=torch.bool)
    mixed[::3] = True
    both = gestnet.augment(raw, dur, torch.Generator().manual_seed(5), True, mixed)
    assert torch.equal(both[~mixed], plain[~mixed]) and not torch.equal(both[mixed], plain[mixed])


def test_a_real_recording_never_weighs_less_than_a_simulated_one():
    from painter.gesture import real_weight

    assert real_weight(40, 100) == 1.0  # 40 of 140 is already more than 5 %
    assert real_weight(0, 100) == real_weight(5, 0) == 1.0
    with pytest.raises(ValueError):
        real_weight(5, 100, 1.0)


def test_gravity_frame_puts_the_mean_on_z_and_keeps_every_sample_length():
    import torch

    from painter.gestnet import gravity_frame

    rng = np.random.default_rng(3)
    x = torch.from_numpy(rng.normal(0, 0.3, (4, 3, 40)) + rng.normal(0, 1, (4, 3, 1))).float()
    y = gravity_frame(x)
    m = y.mean(dim=2)
    np.testing.assert_allclose(m[:, :2].numpy(), 0, atol=1e-5)
    np.testing.assert_allclose(m[:, 2].numpy(), x.mean(dim=2).norm(dim=1).numpy(), rtol=1e-5)
    np.testing.assert_allclose(y.norm(dim=1).numpy(), x.norm(dim=1).numpy(), rtol=1e-5)


def test_the_smoothing_knob_keeps_a_letter_s_slow_swing_and_takes_out_a_fast_shake(monkeypatch):
    """gestnet.SMOOTH (an experiment knob of tools/bench_sim_to_real.py) low-passes the network's input
    along time: a 1-cycle swing over the gesture passes, a 20-cycle shake on top of it is taken out, and
    with SMOOTH 0 the input is as it always was."""
    import torch

    from painter import gestnet

    u = torch.linspace(0, 1, gestnet.RAW_LEN)
    slow, fast = torch.sin(2 * torch.pi * u), torch.sin(40 * torch.pi * u)
    raw = torch.stack([slow + fast, torch.zeros_like(u), torch.ones_like(u)])[None]
    dur = torch.ones(1)
    plain = gestnet.network_input(raw, dur)
    monkeypatch.setattr(gestnet, "SMOOTH", 6.0)
    smooth = gestnet.network_input(raw, dur)
    want = torch.sin(2 * torch.pi * torch.linspace(0, 1, gestnet.SEQ_LEN))
    corr = lambda a: float(torch.corrcoef(torch.stack([a, want]))[0, 1])  # noqa: E731
    assert corr(smooth[0, 0]) > 0.98 > 0.9 > corr(plain[0, 0])
    monkeypatch.setattr(gestnet, "SMOOTH", 0.0)
    assert torch.equal(gestnet.network_input(raw, dur), plain)


def test_rejection_is_one_threshold_on_the_best_symbol(small_sets):
    train, test, neg = small_sets
    model = train_rf(train, negatives=neg, n_estimators=30)
    proba = model.predict_proba(test)
    sym = [i for i, c in enumerate(model.classes) if c != REJECT]
    model.threshold = float(np.median(proba[:, sym].max(axis=1)))
    labels = [lab for lab, _ in model.predict(test)]
    below = proba[:, sym].max(axis=1) < model.threshold
    assert [lab == REJECT for lab in labels] == list(below) and 0 < below.sum() < len(test)


def _textbook_dtw(a, b, band):
    n = len(a)
    D = np.full((n + 1, n + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(max(1, i - band), min(n, i + band) + 1):
            D[i, j] = np.linalg.norm(a[i - 1] - b[j - 1]) + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    return D[n, n]


def test_dtw_distances_follow_the_textbook_recurrence():
    from painter.gesture import dtw_distances

    rng = np.random.default_rng(3)
    A, B = rng.normal(size=(4, 20, 3)), rng.normal(size=(6, 20, 3))
    for band in (0, 3, 19):
        want = np.array([[_textbook_dtw(a, b, band) for b in B] for a in A])
        np.testing.assert_allclose(dtw_distances(A, B, band), want, rtol=1e-5)
    # band 0 is the plain sum of pointwise distances; a time-shifted copy is near only with a band
    np.testing.assert_allclose(dtw_distances(A[:1], A[:1], 0), [[0.0]], atol=1e-6)
    shifted = np.concatenate([A[:1, :1], A[:1, :-1]], axis=1)
    assert dtw_distances(shifted, A[:1], 3)[0, 0] < 0.5 * dtw_distances(shifted, A[:1], 0)[0, 0]


def test_a_new_user_with_one_recording_per_letter_beats_the_1nn_baseline(recordings_dir, tmp_path):
    """Item 6: one recording of each letter plus simulated users, tested on the user's other recordings."""
    import re

    from sklearn.neighbors import KNeighborsClassifier

    from painter.gesture import feature_matrix

    real = load_folder(recordings_dir)
    first = [r for r in real if re.search(r"_1\.csv$", r.source)]
    rest = [r for r in real if not re.search(r"_1\.csv$", r.source)]
    knn = KNeighborsClassifier(1).fit(feature_matrix(first), [r.label for r in first])
    baseline = np.mean(knn.predict(feature_matrix(rest)) == np.array([r.label for r in rest]))
    sim = synthetic_dataset("SKOLJ", users=20, per_user=1, seed=5)
    model = train_strong(sim + first, negatives=synthetic_non_gestures(20, seed=6, symbols="SKOLJ"), epochs=10,
                         width=16, seed=0)
    assert model.exemplars is not None and len(model.exemplars[1]) == len(first)
    acc = evaluate(model, rest)["accuracy"]
    assert acc > baseline + 0.03, (acc, baseline)
    back = GestureModel.load(model.save(tmp_path / "user.safetensors"))  # the exemplars travel with the model
    assert [x for x, _ in back.predict(rest)] == [x for x, _ in model.predict(rest)]
    back.exemplars = None
    assert evaluate(back, rest)["accuracy"] < acc  # without them the simulated users alone do worse


def test_the_users_recordings_are_a_second_opinion_only_near_their_gestures():
    """`_exemplar_mix`: near the user's recordings (DTW distance within NEAR scales) the nearest recording's
    symbol wins over a network that leans elsewhere, and a symbol the user never recorded must be 1 /
    UNRECORDED times as likely to the network to win; far from them the network's answer is all but
    unchanged."""
    classes = ["A", "J", "L", "S", REJECT]
    model = GestureModel(None, classes, kind="strong")
    scale = 5.0
    model.exemplars = (np.zeros((3, 32, 3), np.float32), np.array(["J", "L", "S"]), scale)
    proba = np.array([[0.05, 0.3, 0.6, 0.04, 0.01],      # the network leans to L
                      [0.05, 0.3, 0.6, 0.04, 0.01],
                      [0.6, 0.001, 0.39, 0.005, 0.004],   # the network: A, a symbol the user never recorded
                      [0.6, 0.001, 0.39, 0.005, 0.004],   # ... A 1.5 times as likely as L
                      [0.9, 0.001, 0.09, 0.005, 0.004]])  # ... A 10 times as likely as L
    inf = np.inf
    dist = np.array([[inf, 0.8 * scale, 1.2 * scale, 1.5 * scale, inf],   # among the user's own, nearest J
                     [inf, 3.0 * scale, 3.5 * scale, 4.0 * scale, inf],   # far from all of them
                     [inf, 3.0 * scale, 3.1 * scale, 4.0 * scale, inf],
                     [inf, 2.0 * scale, 1.0 * scale, 2.5 * scale, inf],   # near the user's L
                     [inf, 2.0 * scale, 1.0 * scale, 2.5 * scale, inf]])
    out, near = model._exemplar_mix(proba, dist)
    np.testing.assert_allclose(out.sum(axis=1), 1.0)
    assert classes[int(np.argmax(out[0]))] == "J" and near[0] > 0.99
    np.testing.assert_allclose(out[1:3], proba[1:3], atol=1e-4)      # far: unchanged
    assert near[1] < 1e-4 and near[2] < 1e-4
    # near the user's L, the network's A (1.5 times as likely as L) gives way to L; at 10 times it stands
    assert near[3] > 0.99 and classes[int(np.argmax(out[3]))] == "L" and out[3, 2] > 2 * out[3, 0]
    assert classes[int(np.argmax(out[4]))] == "A"
    # the symbol not recorded and "not a gesture" keep their odds but for the prior UNRECORDED^w
    np.testing.assert_allclose(out[3, 0] / out[3, 4], model.UNRECORDED ** near[3] * proba[3, 0] / proba[3, 4])


def test_a_symbol_recorded_once_is_not_outranked_for_having_fewer_recordings_to_be_near():
    """The DTW ranking takes each symbol's distance as if it had as many recordings as the most recorded one
    (`COUNT_EXPONENT`): a gesture a little farther from the user's one J than from the nearest of their 12 L
    is ranked a J; with 12 J it is ranked by the distances as they are (an L)."""
    classes = ["J", "L", "S", REJECT]
    scale = 5.0
    proba = np.array([[0.45, 0.45, 0.05, 0.05]])  # the network cannot tell J from L
    dist = np.array([[1.2 * scale, 1.0 * scale, 3.0 * scale, np.inf]])
    for j_recordings, expected in ((1, "J"), (12, "L")):
        model = GestureModel(None, classes, kind="strong")
        labels = np.array(["J"] * j_recordings + ["L"] * 12 + ["S"] * 12)
        model.exemplars = (np.zeros((len(labels), 32, 3), np.float32), labels, scale)
        out, near = model._exemplar_mix(proba, dist)
        assert near[0] > 0.99
        assert classes[int(np.argmax(out[0]))] == expected, (j_recordings, out)


def test_context_blocks_let_the_network_see_the_whole_gesture():
    import torch

    from painter import gestnet

    def the_middle_sees_the_start(context):
        torch.manual_seed(0)
        net = gestnet.GestureNet(4, width=8, context=context).eval()
        x = torch.randn(1, gestnet.CHANNELS, gestnet.SEQ_LEN)
        y = x.clone()
        y[:, :, :2] += 5.0  # change only the first samples of the gesture
        with torch.no_grad():
            fx, fy = net.features(x), net.features(y)
        mid = fx.shape[-1] // 2
        return not torch.allclose(fx[..., mid], fy[..., mid])

    assert not the_middle_sees_the_start(0)  # the plain blocks see 28 of the 64 points
    assert not the_middle_sees_the_start(1)
    assert the_middle_sees_the_start(2)
    n0 = sum(p.numel() for p in gestnet.GestureNet(39, context=0).parameters())
    n2 = sum(p.numel() for p in gestnet.GestureNet(39, context=2).parameters())
    assert n0 < n2 < 2 * n0
