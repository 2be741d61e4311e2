"""The camera station on real rendered videos: one alarm per SOS, the alarm reaching a subscriber, the
sign alarmed at once and updated with its digits, distractor lights ignored, bad frames skipped, restarts idempotent."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import cv2
import pytest

from reader.alarms import read_alarms
from reader.cnn import default_reader
from reader.station import EVIDENCE_CAPTION, EVIDENCE_GAP, EVIDENCE_TILE, Station
from station_support import MOSQUITTO, Broker, Subscriber, flight_video

DRONELIGHT = [sys.executable, "-m", "reader.cli"]


@pytest.fixture(scope="module")
def sos_video(tmp_path_factory):
    """SOS painted in front of a blinking beacon, passing headlights and a flickering street light."""
    return flight_video("SOS", tmp_path_factory.mktemp("sos") / "sos.mp4", distractors=3, seed=3)


def _watch(video, alarms, evidence, mqtt, station="test-station"):
    p = subprocess.run(DRONELIGHT + ["watch", "--source", str(video), "--alarms", str(alarms), "--evidence",
                                     str(evidence), "--mqtt", mqtt, "--topic", "test/alarms", "--station", station,
                                     "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


@pytest.mark.skipif(not os.path.exists(MOSQUITTO), reason="mosquitto is not installed")
def test_watch_raises_one_sos_alarm_that_reaches_a_subscriber(sos_video, tmp_path):
    video, last_stroke = sos_video
    broker = Broker(tmp_path)
    sub = None
    try:
        sub = Subscriber(broker.host, broker.port, "test/alarms", "rescue-team")
        alarms = tmp_path / "alarms.jsonl"
        summary = _watch(video, alarms, tmp_path / "evidence", f"{broker.host}:{broker.port}")
        assert set(summary) >= {"frames", "alarms", "messages", "seconds"}
        assert summary["messages"] == ["SOS"] and summary["alarms"] == 1 and summary["frames"] > 100
        logged = read_alarms(alarms)
        assert len(logged) == 1
        a = logged[0]
        assert (a.message, a.rule, a.station) == ("SOS", "SOS", "test-station")
        assert 0 < a.time - last_stroke <= 1.0, "the alarm must come within 1 s of the last stroke"
        img = cv2.imread(a.evidence)
        assert img is not None and img.max() > 100  # the composite that was read
        # each character cut out and side by side (the drone paints them all in one place), readable
        t, g = EVIDENCE_TILE, EVIDENCE_GAP
        reader = default_reader()
        tiles = [img[g:g + t, g + i * (t + g):g + i * (t + g) + t] for i in range(3)]
        assert [reader.read(tile).symbol for tile in tiles] == ["S", "O", "S"]
        assert img[g + t + EVIDENCE_CAPTION:].max() > 100  # and below them the whole view
        assert a.evidence.startswith("/")  # absolute, so a desk elsewhere can find it
        got = sub.wait_for(1)
        assert [m["id"] for m in got] == [a.id] and got[0]["message"] == "SOS"
        # a restarted station on the same video raises nothing new, on disk or on the broker
        _watch(video, alarms, tmp_path / "evidence", f"{broker.host}:{broker.port}")
        assert read_alarms(alarms) == logged
        assert len(sub.wait_for(2, timeout=2.0)) == 1
    finally:
        if sub is not None:
            sub.close()
        broker.stop()


def test_sign_alarms_at_once_its_digits_follow_as_an_update_and_bad_frames_are_skipped(tmp_path):
    from reader.composite import video_frames

    video, last_stroke = flight_video("X3", tmp_path / "x3.mp4", seed=5)
    lines = []
    st = Station(default_reader(), station="s", source=str(video), log=lines.append)
    t = 0.0
    for i, (t, frame) in enumerate(video_frames(video)):
        st.feed(t, None if i == 40 else frame)  # one frame lost by the decoder
    st.finish(t)
    assert st.skipped == 1 and any("skipped" in line for line in lines)
    assert [m.text for m in st.messages] == ["X 3"]
    # the sign alarms at once; when the digits follow, one update carries the whole message
    assert [(a.message, a.rule) for a in st.alarms] == [("X", "X"), ("X 3", "X")]
    first, update = st.alarms
    assert first.updates is None and update.updates == first.id and update.id != first.id
    assert [len(m.chars) for m in st.messages] == [2]
    ch, digit = st.messages[0].chars
    assert ch.reading.symbol == "X" and ch.t1 < digit.t0
    assert ch.t1 < first.time <= ch.t1 + 1.0 and first.time < digit.t0  # before the digit was painted
    assert update.time > last_stroke


def test_a_doubtful_light_just_before_the_painting_does_not_join_the_message(tmp_path):
    """A light wiggling for 0.7 s (a lamp on a moving car) 3 s before V is painted: it is followed like
    any light, read as nothing or only doubtfully, and dropped: the message is V and V alarms (not "IV")."""
    import cv2
    import numpy as np

    from reader.composite import video_frames

    video, _ = flight_video("V", tmp_path / "v.mp4", seed=4)
    lines = []
    st = Station(default_reader(), station="s", source=str(video), log=lines.append)
    t = 0.0
    for t, frame in video_frames(video):
        if 2.0 <= t < 2.7:
            k = (t - 2.0) / 0.7
            cv2.circle(frame, (int(80 + 60 * k), int(280 + 25 * np.sin(14 * k))), 3, (255, 255, 255), -1)
        st.feed(t, frame)
    st.finish(t)
    # read only doubtfully or confidently as nothing painted, or dropped as lit up moving: not a character
    assert any(ln.startswith(("light at 2.0", "light at 2.1")) and ("not taken as a character" in ln or "lit up moving"
                                                                  in ln) for ln in lines), lines
    assert [m.text for m in st.messages] == ["V"] and [a.message for a in st.alarms] == ["V"]


def _film_and_feed(st: Station, log, cam, start_s: float | None = None, **render) -> Station:
    """Film `log` through `cam` (`reader.render.render_frames` options in `render`, its `start_s` too) and
    feed frame i to the station at video time (start_s or 0) + i / fps; then finish."""
    from reader.render import render_frames

    t = t0 = start_s or 0.0
    for i, frame in enumerate(render_frames(log, cam, start_s=start_s, **render)):
        t = t0 + i / cam.fps
        st.feed(t, frame)
    st.finish(t)
    return st


@pytest.mark.parametrize("case", ["6 at 10.6 m", "1 at 12 m"])
def test_a_far_painting_light_that_starts_slowly_is_not_taken_for_a_fixed_lamp(case):
    """11 m away the LED crosses only a few pixels in a stroke's first half second (it starts from rest):
    it must not be dismissed as a fixed lamp, which would black out its spot and lose the character.
    A 1 begins with its short flag, up and back: at 12 m through a 90 deg lens its light stays within 8 px
    of where it lit for the first 1.5 s (a lamp's stays within 1-2 px)."""
    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.camera import Camera

    if case == "6 at 10.6 m":  # a round trip of the hard conditions (evaluate --seed 0, trial 146) once missed
        log = SimDrone(wind_mps=0.41, seed=108886106).fly(plan_text("6", height=0.89))
        cam = Camera(width=960, height=540, hfov_deg=76.6, position=(0.91, -10.57, 1.47), fps=27.9, shutter_s=0.036)
        scene = dict(scene="night", distractors=1, seed=1178060164, noise=4.66)
    else:
        log = SimDrone(wind_mps=0.3, seed=2).fly(plan_text("1", height=0.8))
        cam = Camera(width=960, height=540, hfov_deg=90, position=(0, -12, 1.5), look_at=(0, 0, 1.5), fps=25.0)
        scene = dict(scene="night", distractors=0, noise=3.0, seed=3)
    lines = []
    st = _film_and_feed(Station(default_reader(), station="s", source="far", log=lines.append), log, cam, **scene)
    assert not any("fixed light" in ln for ln in lines), lines
    assert len(st.messages) == 1 and len(st.messages[0].chars) == 1


def _beacon_scene(text: str, start_s: float = 0.0, end_s: float | None = None, **station):
    """`text` painted 6 m away, filmed at 60 fps in a city scene with an aircraft beacon crossing above the
    letter: its dim glow between flashes makes each flash a light of about 0.3 s (the render options of
    `tools/bench_reader.py`'s random-conditions-0, where the station once misread I N X)."""
    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.camera import Camera

    log = SimDrone(wind_mps=0.25, seed=5).fly(plan_text(text))
    cam = Camera(width=640, height=360, hfov_deg=75.26, distortion=(-0.1968, 0.0326, -0.00045, 0.00144),
                 position=(0.985, -5.705, 1.562), look_at=(0.209, 0.0, 1.596), fps=60.0, shutter_s=0.01573)
    st = _film_and_feed(Station(default_reader(), station="s", **station), log, cam, start_s, scene="city",
                        distractors=1, noise=4.01, gain=1.885, shot=0.696, hot_pixels=44.8, led=1214.8, moon=True,
                        stars=0.57, codec_quality=79, seed=1833516013, end_s=end_s)
    return [(round(c.t0, 1), round(c.t1, 1), c.reading.symbol) for m in st.messages for c in m.chars], st


@pytest.mark.parametrize("threshold", [None, 40])
def test_beacon_flashes_in_the_gap_between_characters_do_not_join_them(threshold):
    """A flash far from the letter, in the dark between I and N, once kept the character open: I and N
    were composited together, read as N, and the ICAO sign N ("no") alarmed on a message that was IN.
    At a threshold of 40 the beacon's glow between flashes comes and goes: pieces of 0.4-0.7 s along its
    line, each long enough to be a stroke, until each is seen to carry on from the one before."""
    chars, st = _beacon_scene("IN", threshold=threshold)
    assert [c[2] for c in chars] == ["I", "N"], chars
    assert chars[0][0] >= 5.4  # the character starts when the LED lights (5.5 s), not at a flash before it
    assert not st.alarms


def test_the_next_stroke_lit_just_before_the_gap_ends_keeps_the_character_open():
    """X's pen-up lasts 1.45 s here; its second stroke counts only after shining 0.2 s, by when 1.6 s of
    dark have passed: the station must see the stroke already lit and not cut the X into two strokes."""
    chars, _ = _beacon_scene("X")
    assert [c[2] for c in chars] == ["X"], chars


def _ease(u):
    """Minimum-jerk progress 0..1 of a stroke from rest to rest, as the drone paints it."""
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def _drawn_spans(lights_at, seconds: float = 7.5, fps: float = 30.0) -> tuple[list, list]:
    """Feed a station 640x360 frames with a small white light at each point `lights_at(t)` gives; return
    the span (t0, t1) of every light it cut (logged whatever the reader made of it) and its log lines."""
    import numpy as np

    lines = []
    st = Station(default_reader(), station="s", message_gap_s=1e9, log=lines.append)
    for i in range(int(seconds * fps)):
        t = i / fps
        f = np.zeros((360, 640, 3), np.uint8)
        for x, y in lights_at(t):
            cv2.circle(f, (int(x), int(y)), 3, (255, 255, 255), -1)
        st.feed(t, f)
    st.finish(seconds)
    spans = [tuple(float(v) for v in m.groups()) for ln in lines if (m := re.search(r" at ([\d.]+)-([\d.]+)s ", ln))]
    return spans, lines


@pytest.mark.parametrize("glide", [(2.9, 3.8), (3.0, 4.3)])
def test_a_glow_that_lights_up_moving_beside_the_letter_is_not_a_stroke(glide):
    """A passing aircraft's dim glow rises over the threshold beside the letter, already moving, for 0.9 or
    1.3 s in the dark between two characters (the bench's yaw35-8m video once joined T, U, V and W so).
    Longer than a flash, it would have held the character open; the drone starts every stroke at rest."""
    def lights(t):
        out = []
        if 1.0 <= t <= 2.5:  # the first stroke: down a line
            out.append((300, 120 + 120 * _ease((t - 1.0) / 1.5)))
        if glide[0] <= t <= glide[1]:  # the glow, gliding left above the letter at 40 px/s
            out.append((360 - 40 * (t - glide[0]), 100))
        if 4.6 <= t <= 6.1:  # the next character's stroke: across
            out.append((250 + 120 * _ease((t - 4.6) / 1.5), 180))
        return out

    spans, lines = _drawn_spans(lights)
    assert spans == [(1.0, 2.5), (4.6, 6.1)], lines
    assert any("lit up moving" in ln for ln in lines), lines


@pytest.mark.parametrize("flash", [(3.3, 3.55), (2.7, 2.95)])  # well into the gap; just after the stroke
def test_a_flash_beside_the_letter_in_the_gap_is_not_part_of_the_character(flash):
    """A beacon crossing just above a letter flashed 0.23 s right beside M, in the dark before N, and
    joined M and N into one character read as M (random-conditions-0 of tools/bench_reader.py). Here the
    same in drawn frames: a stroke, a 0.25 s flash beside it, then a stroke 2 s after the first. A light
    that is gone within 0.5 s and did not carry on from where the painting light was last seen is a flash:
    it neither ends the gap nor enters the composite."""
    def lights(t):
        out = []
        if 1.0 <= t <= 2.5:  # the first stroke: down a line (from rest to rest, as the drone paints)
            out.append((300, 120 + 120 * _ease((t - 1.0) / 1.5)))
        if flash[0] <= t <= flash[1]:  # the flash, beside the top of the line
            out.append((330, 110))
        if 4.5 <= t <= 6.0:  # the next character's stroke: across
            out.append((250 + 120 * _ease((t - 4.5) / 1.5), 180))
        return out

    spans, lines = _drawn_spans(lights)
    assert spans == [(1.0, 2.5), (4.5, 6.0)], lines


def _two_characters_and(other_lights) -> tuple[list, list]:
    """`_drawn_spans` of two one-stroke characters 1.8 s apart (down a line at 3.4-4.9 s, across at
    6.7-8.2 s) and the lights `other_lights(t)` gives."""
    def lights(t):
        out = list(other_lights(t))
        if 3.4 <= t <= 4.9:
            out.append((300, 120 + 120 * _ease((t - 3.4) / 1.5)))
        if 6.7 <= t <= 8.2:
            out.append((250 + 120 * _ease((t - 6.7) / 1.5), 180))
        return out

    return _drawn_spans(lights, seconds=9.5)


@pytest.mark.parametrize("first_shone", [(0.2, 1.6), (0.2, 2.4)])  # too short to be judged a lamp; judged one
def test_a_star_jittering_with_a_shaking_camera_that_lights_again_is_no_stroke(first_shone):
    """A camera swaying a pixel makes a star beside the letter rise over the threshold for a second, fall
    under it, and rise again seconds later at the same spot, a pixel off. Lit again in the dark after an S,
    it held the character open and SOS was read as SD (night sky, 1 px rms of sway). A light that shone
    unmoved at a spot (or was judged a lamp there) is now remembered there for 30 s, and a light lit there
    again is that lamp until it moves."""
    import numpy as np

    jitter = np.random.default_rng(0)

    def star(t):
        if first_shone[0] <= t <= first_shone[1] or 5.6 <= t <= 6.4:  # beside the letter
            return [(330 + jitter.uniform(-1.5, 1.5), 100 + jitter.uniform(-1.5, 1.5))]
        return []

    spans, lines = _two_characters_and(star)
    assert [s for s in spans if s[0] > 3] == [(3.4, 4.9), (6.7, 8.2)], lines


def test_a_star_of_the_background_that_a_swaying_view_lifts_over_the_threshold_is_no_stroke():
    """A star beside the letter is in the station's background from the start. When the view sways by a
    pixel or two, the star's edge stands over the threshold, a new light each time, though none shone
    there before (clear sky, 1 px rms of sway: SOS read as S). A light lit where the background already
    holds one does not join the character until it moves."""
    import numpy as np

    jitter = np.random.default_rng(1)

    def star(t):  # shining all along; the view sways in the gap
        dx, dy = (jitter.uniform(-1, 1, 2) if 5.4 <= t <= 6.3 else (0, 0))
        return [(330 + dx, 100 + dy)]

    spans, lines = _two_characters_and(star)
    assert spans == [(3.4, 4.9), (6.7, 8.2)], lines


@pytest.mark.parametrize("seed", [3, 5, 7])
def test_a_star_swaying_about_one_place_through_the_gap_does_not_join_two_characters(seed):
    """A camera swaying 2 px (rms; `render --shake`'s sway) makes a star beside the letter rise over the
    threshold while the first character is painted and stay over it, wandering about its place by more
    than a lamp may, through the dark between the characters and on. It held the gap open until it was
    judged a lamp, too late: the next character's light had joined the first, and SOS in the night sky
    was read as one B. Counting only the lights that went somewhere (their path averaged over half a
    second), the gap ends the first character. (Seeds 0-9: the code before kept the gap in 3, this in 9;
    the one left, the star lit at 6.6 s, starts the second character 0.1 s early.)"""
    import numpy as np

    from reader.render import camera_shake

    sway = camera_shake(300, 30.0, 2.0, np.random.default_rng(seed))

    def star(t):
        if 4.0 <= t <= 7.6:
            dx, dy = sway[int(round(t * 30))]
            return [(330 + dx, 100 + dy)]
        return []

    spans, lines = _two_characters_and(star)
    assert [s for s in spans if s[0] > 3] == [(3.4, 4.9), (6.7, 8.2)], lines


def test_lights_that_joined_a_character_below_it_do_not_widen_where_the_message_is_painted():
    """A car's lamps, lit at rest below the letter and driving off, joined the first S of SOS (city sky,
    0.5 px of sway, seed 3 of tools/bench_shake.py), and the region where the message is painted, the
    union of that character's lights, reached the frame's bottom edge. Another lamp moving there in the
    dark after the O then joined it, held the gap open, and O and S were read as one D. The region is now
    where the reader found each symbol."""
    def lights(t):
        out = []
        for start in (1.0, 4.1, 7.2):  # three characters, down a line each, 1.6 s apart
            if start <= t <= start + 1.5:
                out.append((300, 100 + 120 * _ease((t - start) / 1.5)))
        if 1.3 <= t <= 2.3:  # a lamp below the letter, lit at rest, moving off
            out.append((300 - 50 * _ease((t - 1.3) / 1.0), 330))
        if 5.4 <= t <= 7.6:  # another, through the gap after the second character
            out.append((420 - 80 * _ease((t - 5.4) / 2.2), 335))
        return out

    spans, lines = _drawn_spans(lights, seconds=10.5)
    assert spans == [(1.0, 2.5), (4.1, 5.6), (7.2, 8.7)], lines


def test_the_next_stroke_may_start_a_stroke_length_away_from_the_strokes_so_far():
    """E's first stroke here is its middle bar; the next starts at the top, half the letter's height away.
    Judged a lone light (0.5 s to count), it came too late: the bar was cut off as a character of its own
    (random conditions of tools/bench_reader.py, rng 11, third camera)."""
    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.camera import Camera

    log = SimDrone(wind_mps=0.25, seed=5).fly(plan_text("E"))
    cam = Camera(width=640, height=360, hfov_deg=30.84, distortion=(-0.202, 0.0498, 0.00277, 0.00164),
                 position=(-1.1255, -5.9013, 1.566), look_at=(-0.0992, 0.0, 1.3743), fps=60.0, shutter_s=0.00564)
    lines = []
    _film_and_feed(Station(default_reader(), station="s", log=lines.append), log, cam, scene="night",
                   distractors=2, noise=4.38, gain=2.05, shot=0.385, hot_pixels=31.7, led=540.9, moon=True,
                   stars=0.33, codec_quality=51, seed=47365408)
    chars = [ln for ln in lines if ln.startswith("character")]
    # one character from the bar (lit at 4.5-4.6 s, a frame either way) to the last stroke, read as E
    assert len(chars) == 1 and re.match(r"character 1 at 4\.[56]-11\.4s read as E ", chars[0]), lines


def test_a_flickering_lamp_is_known_for_a_lamp_across_its_flickers():
    """A flickering street light is followed as many short lights, none on long enough to be judged fixed;
    beside the letter each joined the character and kept it open. Here (evaluate with
    datasets/conditions/extreme.json, seed 3, trial 65: a 1 painted 10 m away in a city) the character began
    with the lamp at 1.6 s instead of with the LED at 4.8 s. The times of lights that went out unmoved at one
    spot now add up, so the lamp is known for one after its first flickers."""
    import json
    from pathlib import Path

    import numpy as np

    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.conditions import Conditions
    from reader.roundtrip import _watch

    rng = np.random.default_rng([3, 65, 1])  # the trial's own draws, in run_trial's order
    path = Path(__file__).resolve().parent.parent / "datasets" / "conditions" / "extreme.json"
    cond = Conditions.from_json(json.loads(path.read_text())).draw(rng)
    log = SimDrone(wind_mps=cond["wind_mps"], seed=int(rng.integers(2**31))).fly(
        plan_text("1", height=cond["letter_height_m"]))
    station, _ = _watch(log, cond, int(rng.integers(2**31)), False)
    chars = [c for m in station.messages for c in m.chars]
    assert len(chars) == 1 and chars[0].t0 >= 4.5, [(c.t0, c.t1, c.reading.symbol) for c in chars]


def test_a_tall_letter_s_long_stroke_is_not_taken_for_a_passing_light():
    """A T 1.8 m tall: its upright takes 2.7 s at the planner's 1 m/s, longer than the station's 2.5 s
    window for steady movers, and it was dropped as headlights (evaluate with 1.5-2 m letters read 0.67).
    The drone starts every stroke from rest; a passing light comes into view at speed."""
    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.camera import Camera

    log = SimDrone(wind_mps=0.19, seed=4).fly(plan_text("T", height=1.8))
    cam = Camera(width=960, height=540, hfov_deg=59.4, position=(0.3, -5.6, 1.6), look_at=(0, 0, 1.9), fps=29.7)
    lines = []
    st = _film_and_feed(Station(default_reader(), station="s", source="tall", log=lines.append), log, cam,
                        scene="night", distractors=0, noise=3.8, seed=7)
    assert not any("moving steadily" in ln for ln in lines), lines
    assert [m.text for m in st.messages] == ["T"], lines


def test_a_dim_slow_light_whose_centre_jitters_is_still_a_steady_mover():
    """An aircraft's dim glow crossing at 15 px/s (half resolution), filmed at 60 fps: its centroid jitters
    by 0.7 px from frame to frame, more than it moves, so its frame-to-frame path is several times its
    chord. Judged on its mean position per 0.1 s it is a straight, steady line."""
    import numpy as np

    from reader.station import Track

    rng = np.random.default_rng(0)
    ts = np.arange(0, 3.0, 1 / 60)
    xy = np.column_stack([100 + 15 * ts, 50 + 0.1 * ts]) + rng.normal(0, 0.7, (len(ts), 2))
    tr = Track(0.0, xy[0], (0, 0, 1, 1))
    for t, p in zip(ts[1:], xy[1:]):
        tr.add(t, p, (0, 0, 1, 1))
    assert tr.steady_mover(2.5)


def test_a_light_that_flickers_along_a_line_is_judged_with_the_pieces_it_carries_on_from():
    """Pieces of 0.6 s with 0.4 s gaps (a glow about the threshold): none is long enough to judge alone;
    the last, with the pieces before it, is a steady mover. A painted stroke's pieces are not."""
    import numpy as np

    from reader.station import Track

    def pieces(path):
        out, prev = [], None
        for k in range(4):
            ts = np.arange(k * 1.0, k * 1.0 + 0.6, 1 / 30)
            tr = Track(ts[0], path(ts[0]), (0, 0, 1, 1))
            for t in ts[1:]:
                tr.add(t, path(t), (0, 0, 1, 1))
            tr.prev, prev = prev, tr
            out.append(tr)
        return out

    line = pieces(lambda t: (100 + 20 * t, 60.0))
    assert not any(tr.prev is None and tr.steady_mover(2.5) for tr in line)
    assert line[-1].span_s == pytest.approx(3.6, abs=0.05) and line[-1].steady_mover(2.5)
    curve = pieces(lambda t: (100 + 30 * np.cos(t), 60 + 30 * np.sin(t)))  # round, as a letter's strokes are
    assert not curve[-1].steady_mover(2.5)


@pytest.mark.parametrize("case", ["far LED lit at rest", "passer-by lit at speed"])
def test_a_dim_light_lit_at_rest_whose_centre_wanders_did_not_light_up_moving(case):
    """A stroke 24 m away moves about 7 half-resolution px/s; standing still for its first 0.3 s its dim
    centre wanders 0.6 px from frame to frame, so its first steps of 0.1 s look as fast as half its later
    speed (the far probe's N was dropped whole as a light that lit up moving). A light that comes into view at
    speed moves several pixels per step."""
    import numpy as np

    from reader.station import Track

    rng = np.random.default_rng(3)
    ts = np.arange(0, 3.0, 1 / 30)
    if case == "far LED lit at rest":
        x = np.where(ts < 0.3, 0.0, 7.0 * (ts - 0.3))
    else:
        x = 40.0 * ts
    xy = np.column_stack([200 + x, 100 + 0 * x]) + rng.normal(0, 0.6, (len(ts), 2))
    tr = Track(0.0, xy[0], (0, 0, 1, 1))
    for t, p in zip(ts[1:], xy[1:]):
        tr.add(t, p, (0, 0, 1, 1))
    assert tr.lit_at_speed() == (case == "passer-by lit at speed")


@pytest.mark.parametrize("start", ["at speed mid-frame", "from rest"])
def test_a_light_on_a_long_straight_line_is_a_mover_unless_it_started_from_rest(start):
    import numpy as np

    from reader.station import Track

    fps, v = 30.0, 60.0  # half-resolution px per second
    ts = np.arange(0, 3.0, 1 / fps)
    if start == "from rest":  # a stroke's start: speed ramps up over 0.5 s, then cruises
        x = np.where(ts < 0.5, v * ts**2, v * (ts - 0.25))
    else:
        x = v * ts
    tr = Track(0.0, (200 + x[0], 100.0), (0, 0, 1, 1))
    for t, xi in zip(ts[1:], x[1:]):
        tr.add(t, (200 + xi, 100.0), (0, 0, 1, 1))
    assert tr.steady_mover(2.5) == (start == "at speed mid-frame")


def test_the_automatic_threshold_lets_a_long_lens_station_see_a_far_led(tmp_path, capsys):
    """A V painted 26 m away, filmed through a 22 deg lens: the LED stands only 20-50 above the sky. A fixed
    threshold of 50 (the station's default until 2026-12-15) sees nothing; the automatic one, 8 noise
    spreads of this quiet sky, reads it. (At 19.6 m the threshold of 50 missed it too, until lights were
    found on the brightest of each 2x2 pixels rather than their mean.)"""
    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.camera import Camera
    from reader.cli import main
    from reader.render import render_frames, write_video

    log = SimDrone(wind_mps=0.1, seed=3).fly(plan_text("V"))
    cam = Camera(width=960, height=540, hfov_deg=22.2, position=(0.5, -26.0, 1.6), look_at=(0.0, 0.0, 1.9), fps=30.0)
    video = tmp_path / "far.mp4"
    write_video(render_frames(log, cam, scene="night", noise=3.1, seed=11), video, cam.fps)
    seen = {}
    for thr in ("50", "auto", None):
        alarms = tmp_path / f"alarms-{thr}.jsonl"
        opt = ["--threshold", thr] if thr else []
        assert main(["watch", "--source", str(video), "--alarms", str(alarms), "--json"] + opt) == 0
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        seen[thr] = [a.message for a in read_alarms(alarms)] if alarms.exists() else []
        assert out["alarms"] == len(seen[thr]), out
    assert seen == {"50": [], "auto": ["V"], None: ["V"]}
    for bad in ("0", "255", "3.5", "bright"):
        assert main(["watch", "--source", str(video), "--alarms", str(tmp_path / "x.jsonl"), "--threshold", bad]) == 2
        assert "--threshold must be auto or an integer in 1..254" in capsys.readouterr().err
    assert not (tmp_path / "x.jsonl").exists()


def test_a_cars_second_lamp_lit_beside_the_first_is_part_of_the_passer_by(tmp_path):
    """`tools/bench_reader.py`'s station video: SOS at 1280x720, 30 fps, three distractors. A car comes in
    over the frame's left edge at the bottom; its two lamps part and merge as their light rises and falls,
    and one lit as a new light 60 px in from the edge between S and O. In an intermediate version that
    followed lights on the brightest of their pixels it joined the character and held the gap open (read
    `S`, no alarm). A light that lights beside one passing in from the edge is now taken for part of it."""
    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.camera import Camera
    from reader.composite import video_frames
    from reader.render import render_frames, write_video

    log = SimDrone(wind_mps=0.2, seed=9).fly(plan_text("SOS"))
    cam = Camera(width=1280, height=720, fps=30)
    path = tmp_path / "sos_1280.mp4"
    write_video(render_frames(log, cam, distractors=3, seed=9), path, cam.fps)
    st = Station(default_reader(), station="s")
    t = 0.0
    for t, frame in video_frames(path):
        st.feed(t, frame)
    st.finish(t)
    assert [m.text for m in st.messages] == ["SOS"] and [a.rule for a in st.alarms] == ["SOS"]


def test_a_stroke_lit_beside_a_car_passing_in_from_the_edge_is_painting():
    """A light that lights beside one passing in from the frame's edge may be the car's other lamp; the
    bench's far-11m video lit K's first stroke 15 px from a faint headlight crossing the letter. Taken for
    part of the car, it had to shine the 2.5 s asked of a passer-by and the K read I. A lamp of the car
    moves with it; the LED starts its stroke from rest, and after half a second it is painting."""
    def lights(t):
        out = [(60 * t, 100)]  # the car, from the left edge at 60 px/s, passing above the letter
        if 5.0 <= t <= 6.5:  # the stroke, lit 25 px from the car, down a line
            out.append((320, 115 + 120 * _ease((t - 5.0) / 1.5)))
        return out

    spans, lines = _drawn_spans(lights)
    assert spans == [(5.0, 6.5)], lines
    assert any("does not move with the passer-by" in ln for ln in lines), lines


def test_a_light_lit_off_a_flickering_passer_by_s_line_does_not_carry_on_from_it():
    """A dim passer-by flickers about the threshold along its line (pieces of 0.4 s, 0.3 s apart, each
    carrying on from the one before); its last piece is two frames long and the second is a pixel lower.
    The velocity between those two points heads down at 45 deg. 0.87 s later the LED lights at rest where that
    heading would have taken the glow, 54 px below its line (the bench's far-11m video lost H's first stroke
    so). It carries on from nothing: a passer-by's glow is looked for along the line of its last second."""
    def lights(t):
        out = []
        if t < 2.5 and (t % 0.7) < 0.4:  # the glow, in from the left edge at 60 px/s
            out.append((60 * t, 100))
        elif 2.8 <= t < 2.8 + 1.5 / 30:  # its last piece: two frames, the second a pixel lower
            out.append((60 * t, 100 if t < 2.8 + 0.5 / 30 else 102))
        if 3.7 <= t <= 5.2:  # the stroke, at rest where the two-frame heading points, then down a line
            out.append((60 * (2.8 + 1 / 30) + 52, 154 + 100 * _ease((t - 3.7) / 1.5)))
        return out

    spans, lines = _drawn_spans(lights)
    assert spans == [(3.7, 5.2)], lines


def test_evidence_cuts_out_every_character_read_even_at_the_frame_edge_and_skips_nothing_read():
    """Each character read gets its own tile, its letter in the middle even when its box touches the frame's
    edge; a character read as nothing gets none; with nothing read the evidence is the whole view."""
    import numpy as np

    from reader.cnn import NONE, Reading
    from reader.station import EVIDENCE_MIN_WIDTH, Character, evidence_image

    def char(box, symbol, t0):
        img = np.zeros((360, 640, 3), np.uint8)
        x, y, w, h = box
        img[y:y + h, x:x + w] = 255
        return Character(t0, t0 + 4, img, Reading(symbol, 0.9, ((symbol, 0.9),), box))

    corner, middle = char((0, 0, 50, 50), "S", 1.0), char((300, 150, 40, 60), NONE, 6.0)
    far = char((560, 280, 80, 80), "O", 11.0)
    out = evidence_image([corner, middle, far])
    t, g = EVIDENCE_TILE, EVIDENCE_GAP
    assert out.shape[1] == EVIDENCE_MIN_WIDTH and out.shape[0] == g + t + EVIDENCE_CAPTION + 360
    for i in range(2):  # S, then O: the nothing between them has no tile
        tile = out[g:g + t, g + i * (t + g):g + i * (t + g) + t, 0]
        assert tile[t // 2, t // 2] == 255 and tile[4, 4] == 0 and tile[-4, -4] == 0  # centred, with a margin
        lit = np.argwhere(tile > 128)
        assert abs(lit.mean(0) - t / 2).max() < 3  # the square cut out whole, not shifted by the edge
    assert out[g:g + t, g + 2 * (t + g):].max() == 0  # no third tile
    view = out[g + t + EVIDENCE_CAPTION:]
    assert view[:20, :20].min() == 255 and view[150:210, 300:340].min() == 255  # every character in the view
    nothing = [char((10, 10, 30, 30), NONE, 1.0)]
    assert np.array_equal(evidence_image(nothing), nothing[0].image)


@pytest.mark.parametrize("shake", [0.0, 2.0])
def test_a_city_skyline_swaying_with_the_camera_is_not_taken_for_lights(shake):
    """A camera on a mast in gusts sways its whole view by a pixel or two: every lit window and lamp of a
    skyline then stood above the background somewhere in every frame, and the station followed 210 lights at
    once (a fifth of real time). The view is now moved back onto the background's (a group of its still
    points followed into each frame), and a steady camera is left as it is."""
    import numpy as np

    from painter.drones import FlightLog
    from reader.camera import Camera
    from reader.render import render_frames

    t = np.arange(0, 6, 0.01)
    log = FlightLog(t=t, xyz=np.tile([0, 0, 1.5], (len(t), 1)), rgb=np.zeros((len(t), 3)), backend="sim")
    cam = Camera(width=640, height=360, fps=20.0, shutter_s=1 / 20)
    st = Station(default_reader())
    most = 0
    for i, f in enumerate(render_frames(log, cam, scene="city", seed=4, shake_px=shake)):
        st.feed(i / cam.fps, f)
        most = max(most, len(st.tracks))
    assert most <= 15
    assert (st.stabilised > 0.8 * st.frames) if shake else st.stabilised == 0


def test_a_sign_painted_before_a_swaying_city_raises_its_alarm(tmp_path, capsys):
    """A V before a city skyline, filmed by a camera that sways 2.5 px rms: the alarm is raised, and the
    summary says how many frames were moved back onto the view."""
    from painter.drones.sim import SimDrone
    from painter.plan import plan_text
    from reader.camera import Camera
    from reader.cli import main
    from reader.render import render_frames, write_video

    log = SimDrone(wind_mps=0.1, seed=2).fly(plan_text("V"))
    cam = Camera(width=640, height=360, fps=20.0, shutter_s=1 / 20)
    video = tmp_path / "shaky.mp4"
    write_video(render_frames(log, cam, scene="city", seed=4, distractors=1, shake_px=2.5), video, cam.fps)
    alarms = tmp_path / "alarms.jsonl"
    assert main(["watch", "--source", str(video), "--alarms", str(alarms), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [a.rule for a in read_alarms(alarms)] == ["V"] and out["messages"] == ["V"]
    assert out["stabilised_frames"] > 0.8 * out["frames"]
