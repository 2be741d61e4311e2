"""The renderer: the LED as a night camera sees it, the sensor, the scenes, distractors, the video file."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from painter.drones import FlightLog
from painter.errors import InputError
from reader.camera import Camera
from reader.render import camera_shake, render_frames, write_video

CAM = Camera(width=320, height=240, hfov_deg=40)  # 440 px per metre-at-1m: 1 m at 6 m is ~73 px


def hover(xyz=(0.0, 0.0, 1.5), rgb=(1.0, 1.0, 1.0), seconds=0.5) -> FlightLog:
    t = np.arange(0, seconds + 1e-9, 0.01)
    return FlightLog(t, np.tile(xyz, (len(t), 1)), np.tile(rgb, (len(t), 1)), "test")


def sweep(speed=1.0, seconds=1.0, rgb=(1.0, 1.0, 1.0)) -> FlightLog:
    """The LED moving right along x at `speed` m/s, through the middle of the picture."""
    t = np.arange(0, seconds + 1e-9, 0.01)
    x = -speed * seconds / 2 + speed * t
    return FlightLog(t, np.column_stack([x, 0 * t, 0 * t + 1.5]), np.tile(rgb, (len(t), 1)), "test")


def dark(log: FlightLog) -> FlightLog:
    return FlightLog(log.t, log.xyz, 0 * log.rgb, log.backend)


QUIET = dict(scene="night", bank=1, codec_quality=None, moon=False, stars=0.0, hot_pixels=0.0)


def excess(log, cam=CAM, **kw):
    """Frames of `log` minus the same frames with the LED off (same seed, one background): the LED alone."""
    opts = {**QUIET, **kw}
    lit = np.stack(list(render_frames(log, cam, **opts))).astype(np.float32)
    off = np.stack(list(render_frames(dark(log), cam, **opts))).astype(np.float32)
    return lit - off


def test_frames_are_bgr_uint8_one_per_frame_interval_and_repeatable():
    log = sweep(seconds=1.0)
    frames = list(render_frames(log, CAM, seed=3))
    assert len(frames) == 31  # 1 s at 30 fps, both ends
    assert all(f.shape == (240, 320, 3) and f.dtype == np.uint8 for f in frames)
    again = list(render_frames(log, CAM, seed=3))
    other = list(render_frames(log, CAM, seed=4))
    assert all(np.array_equal(a, b) for a, b in zip(frames, again))
    assert not np.array_equal(frames[5], other[5])
    assert len({id(f) for f in frames}) == len(frames)  # a new array each frame


def test_led_brightness_falls_with_the_square_of_distance():
    near = excess(hover(xyz=(0, 0, 1.5)), led=200.0, noise=0.0, shot=0.0)
    far = excess(hover(xyz=(0, 6.0, 1.5)), led=200.0, noise=0.0, shot=0.0)  # 12 m from the camera
    assert near.max() < 250  # not saturated, so the signal is linear
    ratio = near[3:].sum() / far[3:].sum()
    assert 3.2 < ratio < 5.0  # (12 / 6)^2 = 4


def test_led_colour_follows_the_log():
    e = excess(hover(rgb=(1.0, 0.0, 0.0)), led=120.0).sum(axis=(0, 1, 2))  # BGR sums
    assert e[2] > 3 * e[0] and e[2] > 3 * e[1]
    g = excess(hover(rgb=(0.0, 1.0, 0.0)), led=120.0).sum(axis=(0, 1, 2))
    assert g[1] > 3 * g[0] and g[1] > 3 * g[2]


def trail_length_px(frame_excess: np.ndarray) -> float:
    """Length along x of the part of the trail brighter than half its peak."""
    profile = frame_excess.max(axis=(0, 2))
    cols = np.flatnonzero(profile > profile.max() / 2)
    return float(cols.max() - cols.min()) if len(cols) else 0.0


def test_motion_blur_spans_the_path_flown_during_the_shutter():
    lengths = {}
    for shutter in (1 / 30, 1 / 120):
        cam = Camera(width=320, height=240, hfov_deg=40, shutter_s=shutter)
        e = excess(sweep(speed=5.0, seconds=0.6), cam, led=1500.0)
        lengths[shutter] = np.median([trail_length_px(f) for f in e[4:15]])
    flown = 5.0 * (1 / 30 - 1 / 120) * CAM.pixels_per_metre(6.0)  # extra path of the longer exposure, pixels
    assert lengths[1 / 30] - lengths[1 / 120] == pytest.approx(flown, abs=3.0)


def test_bright_led_saturates_blooms_and_turns_white_even_when_red():
    e_dim = excess(hover(rgb=(1, 0, 0)), led=100.0)
    frame = list(render_frames(hover(rgb=(1, 0, 0)), CAM, **QUIET, led=20000.0))[3]
    assert frame[..., 2].max() == 255
    uv, _ = CAM.project([[0.0, 0.0, 1.5]])
    x, y = np.round(uv[0]).astype(int)
    assert frame[y, x, 2] == 255 and frame[y, x, 0] > 150 and frame[y, x, 1] > 150  # the clipped core is white
    bright_px = (frame[..., 2] > 80).sum()
    dim_px = (e_dim[3, ..., 2] > 80).sum()
    assert bright_px > 4 * max(dim_px, 1)  # bloom spreads the saturated light


def trail_width_px(frame_excess: np.ndarray) -> float:
    """Height along y, in rows, of the part of a horizontal trail brighter than half its peak."""
    return trail_length_px(frame_excess.swapaxes(0, 1)) + 1


def test_a_sized_light_paints_a_trail_as_wide_as_it_is_at_its_distance():
    """A Crazyflie's LED ring is ~5 cm across: from 2 m through this lens, 11 px. A point source paints the
    lens's core whatever the distance. (Dim enough not to saturate: the width is the light's, not bloom's.)"""
    cam = Camera(width=320, height=240, hfov_deg=40, position=(0.0, -2.0, 1.5), look_at=(0.0, 0.0, 1.5))
    point = np.median([trail_width_px(f) for f in excess(sweep(speed=2.0, seconds=0.6), cam, led=20.0)[4:15]])
    ring = np.median([trail_width_px(f) for f in excess(sweep(speed=2.0, seconds=0.6), cam, led=20.0,
                                                        led_size_m=0.05)[4:15]])
    assert point <= 6
    assert ring == pytest.approx(0.05 * cam.pixels_per_metre(2.0), abs=3)
    with pytest.raises(InputError, match="LED size"):
        next(render_frames(hover(), CAM, led_size_m=-0.1))


def test_noise_grows_with_gain_and_read_noise():
    log = dark(hover())

    def spread(**kw):
        f = np.stack(list(render_frames(log, CAM, **{**QUIET, "bank": 4, **kw}))).astype(np.float32)
        return float(f[:, :60].std(axis=0).mean())  # frame-to-frame noise in the sky

    assert spread(noise=0.0, shot=0.0) == 0.0
    base = spread(noise=2.0)
    assert spread(noise=6.0) > 2 * base
    assert spread(noise=2.0, gain=4.0) > 2 * base


def test_hot_pixels_stay_put_and_shine():
    frames = list(render_frames(dark(hover()), CAM, **{**QUIET, "hot_pixels": 300.0, "bank": 3}))
    hot = [set(zip(*np.nonzero(f.max(axis=2) > 100))) for f in frames]
    assert len(hot[0]) >= 10
    assert hot[0] == hot[5] == hot[-1]


def test_scenes_city_glows_from_below_and_clear_has_the_most_stars():
    log = dark(hover(seconds=0.1))
    cam = Camera(width=640, height=360)
    city = next(render_frames(log, cam, scene="city", codec_quality=None, noise=0.0, shot=0.0)).astype(float)
    assert city[-60:].mean() > 1.5 * city[:60].mean()

    def stars(scene):
        f = next(render_frames(log, cam, scene=scene, codec_quality=None, noise=0.0, shot=0.0, moon=False,
                               hot_pixels=0.0))
        g = f[:200].max(axis=2).astype(np.int16)
        return int((g - cv2.medianBlur(f[:200].max(axis=2), 5) > 12).sum())

    assert stars("clear") > stars("night") > stars("city")
    moonlit = next(render_frames(log, cam, scene="night", moon=True, noise=0.0, shot=0.0, stars=0.0))
    moonless = next(render_frames(log, cam, scene="night", moon=False, noise=0.0, shot=0.0, stars=0.0))
    assert moonlit.astype(float).mean() > moonless.astype(float).mean() + 1.0


def test_distractors_blink_move_and_flicker():
    log = dark(hover(seconds=6.0))
    quiet = list(render_frames(log, CAM, scene="night", seed=1, distractors=0))
    busy = list(render_frames(log, CAM, scene="night", seed=1, distractors=3))
    still = np.any([f.max(axis=2) > 120 for f in quiet], axis=0)  # bright stars
    bright = [int(((f.max(axis=2) > 120) & ~still).sum()) for f in busy]
    assert max(bright) > 0 and len(set(bright)) > 5  # lights come and go (beacon strobe, flicker, cars)
    beacon = [np.argwhere((f[..., 2] > 120) & (f[..., 0] < 120) & ~still) for f in busy]
    xs = [p[:, 1].mean() for p in beacon if len(p)]
    assert len(xs) >= 2 and max(xs) - min(xs) > 5  # the red strobe moves across


def test_camera_shake_sways_smoothly_at_its_rms():
    sway = camera_shake(20000, 30.0, 4.0, np.random.default_rng(0))
    assert sway.shape == (20000, 2)
    assert np.allclose(sway.std(axis=0), 4.0, rtol=0.1)
    steps = np.abs(np.diff(sway, axis=0)).mean()
    assert 0.2 < steps < 0.8 * 4.0  # a sway, not a new random place every frame
    assert np.array_equal(camera_shake(50, 30.0, 4.0, np.random.default_rng(1)),
                          camera_shake(50, 30.0, 4.0, np.random.default_rng(1)))


def test_a_shaking_camera_moves_the_view_but_not_its_hot_pixels():
    """Frame i of a shaken video is frame i of the steady one moved by the sway (the same seed draws the same
    scene, noise and backgrounds); the sensor's hot pixels stay where they are on the sensor."""
    cam = Camera(width=320, height=240, fps=30)
    log = dark(hover(seconds=1.0))
    opts = dict(scene="clear", seed=5, codec_quality=None, hot_pixels=0.0)
    steady = list(render_frames(log, cam, **opts))
    shaken = list(render_frames(log, cam, **opts, shake_px=3.0))
    sway = camera_shake(len(steady), cam.fps, 3.0, np.random.default_rng([5, 0x5AC]))
    inner = (slice(12, -12), slice(12, -12))
    for i in (3, 17, 29):
        dx, dy = sway[i]
        assert np.hypot(dx, dy) > 0.5
        moved = cv2.warpAffine(steady[i], np.float32([[1, 0, dx], [0, 1, dy]]), (cam.width, cam.height),
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        err = np.abs(shaken[i][inner].astype(float) - moved[inner]).mean()
        assert err < 0.5 * np.abs(shaken[i][inner].astype(float) - steady[i][inner]).mean()
    hot = dict(opts, scene="night", stars=0.0, moon=False, hot_pixels=300.0)
    spots = [set(zip(*np.nonzero(f.max(axis=2) > 100))) for f in render_frames(log, cam, **hot, shake_px=3.0)]
    assert len(spots[0]) >= 10 and spots[0] == spots[7] == spots[-1]


def test_bad_render_options_raise_input_error():
    with pytest.raises(InputError, match="scene"):
        next(render_frames(hover(), CAM, scene="foggy"))
    with pytest.raises(InputError):
        next(render_frames(hover(), CAM, gain=0))
    with pytest.raises(InputError, match="shake"):
        next(render_frames(hover(), CAM, shake_px=-1))
    with pytest.raises(InputError, match="distractor kind"):
        next(render_frames(hover(), CAM, distractors=1, distractor_kinds=("ufo",)))


def test_write_video_writes_every_frame_and_reads_back(tmp_path):
    frames = list(render_frames(sweep(seconds=0.5), CAM))
    n = write_video(iter(frames), tmp_path / "v.mp4", 30)
    cap = cv2.VideoCapture(str(tmp_path / "v.mp4"))
    back = 0
    while cap.read()[0]:
        back += 1
    assert n == len(frames) == back
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


def test_write_video_leaves_nothing_when_the_frames_fail(tmp_path):
    def broken():
        yield from render_frames(sweep(seconds=0.2), CAM)
        raise RuntimeError("camera unplugged")

    with pytest.raises(RuntimeError):
        write_video(broken(), tmp_path / "v.mp4", 30)
    with pytest.raises(InputError, match="no frames"):
        write_video(iter([]), tmp_path / "w.mp4", 30)
    with pytest.raises(InputError, match="frame 1"):
        write_video(iter([np.zeros((240, 320, 3), np.uint8), np.zeros((100, 100, 3), np.uint8)]),
                    tmp_path / "x.mp4", 30)
    assert list(tmp_path.iterdir()) == []


def test_random_conditions_are_valid_cameras_that_see_the_letter():
    from reader.render import random_conditions

    rng = np.random.default_rng(0)
    letter = np.array([[x, 0.0, z] for x in (-0.4, 0.0, 0.4) for z in (1.0, 1.5, 2.0)])
    seen = set()
    for _ in range(20):
        cam, opts = random_conditions(rng, width=320, height=180, min_letter_px=20)
        assert Camera.from_json(cam.to_json()) == cam  # passes the camera file's checks
        uv, ok = cam.project(letter)
        assert ok.all() and np.all((uv >= 0) & (uv < [320, 180]))
        assert np.ptp(uv[:, 1]) >= 20 * 0.8
        seen.add(opts["scene"])
    assert seen == {"clear", "night", "city"}
    frame = next(render_frames(hover(), cam, **opts))
    assert frame.shape == (180, 320, 3)
