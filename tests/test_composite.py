"""The long exposure: a rendered flight composites into the planned strokes where the camera sees them."""
from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from painter.drones import FlightLog
from painter.errors import InputError
from painter.plan import plan_text
from reader.camera import Camera
from reader.cli import main
from reader.composite import Compositor, composite, video_frames
from reader.render import render_frames, write_video

CAM = Camera(width=320, height=240, hfov_deg=40)
BRIGHT, DARK = 100, 40


@pytest.fixture(scope="module")
def flight():
    """The plan of 'X' flown exactly (two strokes, LED off on the pen-up move between them)."""
    plan = plan_text("X")
    return FlightLog(plan.t, plan.xyz, plan.rgb, "plan")


@pytest.fixture(scope="module")
def video(flight, tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "x.mp4"
    write_video(render_frames(flight, CAM, scene="city", seed=2), path, CAM.fps)
    return path


def level(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Brightest channel in the 3x3 neighbourhood of each pixel point."""
    g = cv2.dilate(img.max(axis=2), np.ones((3, 3), np.uint8))
    x, y = np.round(uv).astype(int).T
    return g[y, x]


def on_and_off_points(log: FlightLog, cam: Camera = CAM, clearance_px: float = 10.0):
    """Projected LED-on points, and LED-off points at least `clearance_px` from every LED-on point."""
    uv, ok = cam.project(log.xyz)
    inside = ok & (uv[:, 0] > 2) & (uv[:, 0] < cam.width - 3) & (uv[:, 1] > 2) & (uv[:, 1] < cam.height - 3)
    on = uv[log.led_on & inside]
    off = uv[~log.led_on & inside]
    d = np.linalg.norm(off[:, None, :] - on[None, :, :], axis=2).min(axis=1)
    return on, off[d > clearance_px]


def test_composite_shows_the_strokes_where_the_camera_projects_the_plan(flight, video):
    img = composite(video_frames(video), "lighten-bg")
    on, _ = on_and_off_points(flight)
    assert len(on) > 300
    assert np.mean(level(img, on) > BRIGHT) > 0.97


def test_led_off_moves_leave_no_trail(flight, video):
    img = composite(video_frames(video), "lighten-bg")
    _, off = on_and_off_points(flight)
    assert len(off) > 30  # the pen-up move of X crosses open sky
    assert np.mean(level(img, off) < DARK) > 0.98


def test_lighten_bg_removes_the_fixed_city_lights_that_lighten_keeps(video):
    plain = composite(video_frames(video), "lighten")
    bg = composite(video_frames(video), "lighten-bg")
    city = slice(int(0.82 * CAM.height), CAM.height)
    assert plain[city].max(axis=2).mean() > 3 * max(bg[city].max(axis=2).mean(), 1.0)
    assert bg.max() > 200  # the trail survives


def test_mean_is_dimmer_than_lighten_and_comet_fades_old_strokes(flight, video):
    frames = [f for _, f in video_frames(video)]
    light, mean = composite(frames, "lighten"), composite(frames, "mean")
    assert np.all(mean <= light)
    assert mean.astype(float).mean() < light.astype(float).mean()
    comet = composite(frames, "comet", comet_s=0.7, fps=CAM.fps)
    first, last = strokes(flight)[0], strokes(flight)[-1]
    old = first[flight.t[-1] - first_times(flight)[0] > 4.0]
    recent = last[-40:-5]
    assert len(old) > 10 and np.all(level(light, old) > BRIGHT)
    assert np.all(level(comet, old) < 0.5 * level(light, old))  # faded to the sky
    assert np.mean(level(comet, recent) > BRIGHT) > 0.8


def strokes(log: FlightLog) -> list[np.ndarray]:
    """Projected points of each LED-on stretch, in painting order."""
    uv, _ = CAM.project(log.xyz)
    edges = np.flatnonzero(np.diff(log.led_on.astype(int))) + 1
    return [uv[a:b] for a, b in zip(np.r_[0, edges], np.r_[edges, len(uv)]) if log.led_on[a]]


def first_times(log: FlightLog) -> list[np.ndarray]:
    edges = np.flatnonzero(np.diff(log.led_on.astype(int))) + 1
    return [log.t[a:b] for a, b in zip(np.r_[0, edges], np.r_[edges, len(log.t)]) if log.led_on[a]]


def test_sliding_window_keeps_only_the_last_seconds_at_a_fixed_number_of_blocks(flight, video):
    comp = Compositor("lighten-bg", window_s=1.5, fps=CAM.fps, blocks=5)
    for _, f in video_frames(video):
        comp.add(f)
        assert len(comp.ring) <= 5
    img = comp.result()
    t_end = flight.t[-1]
    uv, _ = CAM.project(flight.xyz)
    recent = uv[(flight.t > t_end - 1.3) & flight.led_on]
    lately = uv[(flight.t > t_end - 2.2) & flight.led_on]
    old = uv[(flight.t < t_end - 2.0) & flight.led_on]
    old = old[np.linalg.norm(old[:, None] - lately[None], axis=2).min(axis=1) > 6]  # not where X crosses
    assert len(recent) > 10 and len(old) > 50
    assert np.mean(level(img, recent) > BRIGHT) > 0.95
    assert np.mean(level(img, old) < DARK) > 0.98


def fast_dots():
    """A fast LED filmed with a short shutter: dots with dark gaps between them."""
    t = np.arange(0, 0.4 + 1e-9, 0.005)
    x = -1.5 + 7.5 * t  # 7.5 m/s: 18 px between frames
    log = FlightLog(t, np.column_stack([x, 0 * t, 1.5 + 0.3 * x]), np.ones((len(t), 3)), "test")
    cam = Camera(width=320, height=240, hfov_deg=40, shutter_s=1 / 2000)
    return log, cam


def test_gap_filling_joins_the_dots_of_a_fast_led():
    log, cam = fast_dots()
    frames = list(render_frames(log, cam, scene="night", seed=0, led=20000.0))  # bright: a 1/2000 s shutter
    uv, _ = cam.project(log.xyz[(log.t > 0.05) & (log.t < 0.35)])
    dotted = composite(frames, "lighten")
    filled = composite(frames, "lighten", fill_gaps=True)
    assert np.mean(level(dotted, uv) > BRIGHT) < 0.6
    assert np.mean(level(filled, uv) > BRIGHT) > 0.95
    added = np.argwhere((filled.max(axis=2) > BRIGHT) & ~(dotted.max(axis=2) > BRIGHT))[:, ::-1]
    dense, _ = cam.project(log.xyz)
    assert len(added) > 0
    assert np.linalg.norm(added[:, None] - dense[None], axis=2).min(axis=1).max() < 4  # drawn on the path only


def test_frame_iterators_and_time_ranges(video):
    frames = [f for _, f in video_frames(video)]
    assert len(frames) == 196  # 6.5 s at 30 fps
    pairs = list(video_frames(iter(frames), fps=30))
    assert [round(t * 30) for t, _ in pairs] == list(range(len(frames)))
    assert np.array_equal(composite(iter(frames)), composite(video_frames(video)))
    part = list(video_frames(video, start_s=2.0, end_s=3.0))
    assert round(part[0][0] * 30) == 60 and round(part[-1][0] * 30) == 90
    assert np.array_equal(part[0][1], frames[60])
    stopped = video_frames(video)  # a consumer may stop early; the decoder thread must not hang
    next(stopped)
    stopped.close()


def read_all(path):
    """Frames that could be read from `path`, or None when it gave a clear InputError."""
    try:
        return [f for _, f in video_frames(path)]
    except InputError:
        return None


def test_truncated_videos_give_an_error_or_the_frames_that_could_be_read(tmp_path, video):
    data = video.read_bytes()
    (tmp_path / "cut.mp4").write_bytes(data[: len(data) * 2 // 3])
    got = read_all(tmp_path / "cut.mp4")
    assert got is None or 0 < len(got) < 196
    avi = tmp_path / "x.avi"
    n = write_video((f for _, f in video_frames(video, end_s=3.0)), avi, 30)
    raw = avi.read_bytes()
    (tmp_path / "cut.avi").write_bytes(raw[: len(raw) // 2])
    got = read_all(tmp_path / "cut.avi")
    assert got is not None and 0 < len(got) < n  # MJPEG frames before the cut are still there
    assert all(f.shape == (240, 320, 3) for f in got)


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="the h264 writer needs the ffmpeg command")
def test_a_truncated_h264_recording_still_plays_up_to_the_cut(tmp_path, video):
    path = tmp_path / "x264.mp4"
    n = write_video((f for _, f in video_frames(video, end_s=4.0)), path, 30, codec="h264")
    assert len(read_all(path)) == n == 121
    raw = path.read_bytes()
    (tmp_path / "cut.mp4").write_bytes(raw[: len(raw) // 2])
    got = read_all(tmp_path / "cut.mp4")
    assert got is not None and 20 < len(got) < n  # whole one-second fragments before the cut


def test_garbage_or_damaged_videos_never_crash(tmp_path, video):
    rng = np.random.default_rng(0)
    (tmp_path / "garbage.mp4").write_bytes(rng.integers(0, 256, 100_000, dtype=np.uint8).tobytes())
    with pytest.raises(InputError, match="garbage.mp4"):
        list(video_frames(tmp_path / "garbage.mp4"))
    data = bytearray(video.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 4000] = rng.integers(0, 256, 4000, dtype=np.uint8).tobytes()
    (tmp_path / "damaged.mp4").write_bytes(bytes(data))
    got = read_all(tmp_path / "damaged.mp4")
    assert got is None or len(got) > 0
    (tmp_path / "empty.mp4").write_bytes(b"")
    for bad in (tmp_path / "empty.mp4", tmp_path / "missing.mp4", "http://127.0.0.1:9/none.mp4"):
        with pytest.raises(InputError):
            list(video_frames(bad))


def test_compositor_rejects_bad_modes_and_mismatched_frames():
    with pytest.raises(InputError, match="mode"):
        Compositor("brighten")
    with pytest.raises(InputError, match="window"):
        Compositor("comet", window_s=2.0)
    c = Compositor("lighten")
    c.add(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputError, match="shape"):
        c.add(np.zeros((12, 10, 3), np.uint8))
    with pytest.raises(InputError, match="no frames"):
        Compositor("mean").result()


def test_cli_render_then_composite(tmp_path, flight, capsys):
    flight.save(tmp_path / "flight.json")
    CAM.save(tmp_path / "cam.json")
    assert main(["render", "--log", str(tmp_path / "flight.json"), "--out", str(tmp_path / "v.mp4"), "--camera",
                 str(tmp_path / "cam.json"), "--scene", "night", "--distractors", "1", "--fps", "15", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["frames"] == 98 and (res["width"], res["height"]) == (320, 240)
    assert main(["composite", str(tmp_path / "v.mp4"), "--out", str(tmp_path / "c.png"), "--mode", "lighten-bg",
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["frames"] == 98
    img = cv2.imread(str(tmp_path / "c.png"))
    on, _ = on_and_off_points(flight)
    assert np.mean(level(img, on) > BRIGHT) > 0.9


def test_cli_bad_video_is_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all" * 100)
    assert main(["composite", str(tmp_path / "junk.mp4"), "--out", str(tmp_path / "c.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "junk.mp4" in err
    assert not (tmp_path / "c.png").exists()


@pytest.mark.parametrize("mode", ["lighten", "mean"])
def test_sliding_window_equals_the_brute_force_composite_of_its_frames(mode):
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (6, 8, 3), dtype=np.uint8) for _ in range(23)]
    comp = Compositor(mode, window_s=1.0, fps=10, blocks=5)  # blocks of 2 frames
    for i, f in enumerate(frames, 1):
        comp.add(f)
        k = comp.count + len(comp.ring) * comp.block_frames  # frames the window holds now
        assert 10 <= k <= 12 or k == i
        last = np.stack(frames[i - k:i]).astype(np.float64)
        want = last.max(axis=0) if mode == "lighten" else last.mean(axis=0)
        assert np.abs(comp.result().astype(np.float64) - want).max() <= (0 if mode == "lighten" else 0.51)


def test_a_slow_consumer_of_a_live_source_gets_the_newest_frames(video):
    import time

    got = []
    for t, _ in video_frames(video, prefetch=2, drop_late=True):
        got.append(round(t * 30))
        time.sleep(0.01 if len(got) < 3 else 0.0)
        if len(got) == 3:
            time.sleep(0.5)  # the decoder runs on meanwhile; stale frames are dropped
    assert len(got) < 196 and got[-1] == 195  # fewer frames, still up to the end
    assert all(b > a for a, b in zip(got, got[1:]))
    assert len(list(video_frames(video, prefetch=2))) == 196  # a file waits for its reader by default
