"""Locate finds the painted trail and ignores stars, compact far blobs and straight streaks."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from reader import locate as L
from reader import trainset as TS


def _sky(h=360, w=640, seed=0):
    rng = np.random.default_rng(seed)
    img = np.full((h, w, 3), 12, np.uint8)
    ys, xs = rng.integers(0, h, 80), rng.integers(0, w, 80)
    img[ys, xs] = 255  # stars and hot pixels: isolated points
    return img


def _paint_s(img, x0=260, y0=100, size=120):
    t = np.linspace(0, 2 * np.pi, 80)
    pts = np.column_stack([x0 + size / 2 + 0.3 * size * np.sin(t) * np.sign(np.cos(t / 2)),
                           y0 + size * t / (2 * np.pi)]).astype(np.int32)
    cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, (230, 230, 230), 3, cv2.LINE_AA)
    return pts


def test_nothing_painted_is_none_even_with_stars():
    assert L.locate(_sky()) is None


def test_trail_box_covers_the_trail_and_ignores_a_streak_and_a_far_lamp():
    img = _sky()
    pts = _paint_s(img)
    cv2.line(img, (0, 300), (639, 280), (200, 220, 255), 3, cv2.LINE_AA)  # headlights crossing the frame
    cv2.circle(img, (600, 40), 5, (90, 200, 255), -1)  # a street lamp far from the symbol
    x, y, w, h = L.locate(img)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert x <= lo[0] + 3 and y <= lo[1] + 3 and x + w >= hi[0] - 3 and y + h >= hi[1] - 3
    assert y + h < 270 and x + w < 560  # neither the streak nor the lamp was taken in


def test_a_painted_straight_stroke_is_kept():
    img = _sky()
    cv2.line(img, (320, 100), (320, 240), (230, 230, 230), 3, cv2.LINE_AA)  # the letter I
    x, y, w, h = L.locate(img)
    assert abs(y - 100) <= 4 and abs(y + h - 240) <= 4


def test_crop_is_the_normalised_cnn_input():
    img = _sky()
    _paint_s(img)
    c = L.crop(img, L.locate(img))
    assert c.shape == (L.INPUT_SIZE, L.INPUT_SIZE) and c.dtype == np.float32
    assert c.max() == 1.0 and c.min() >= 0.0
    assert (c[:4] > 0.2).mean() < 0.02 and (c[-4:] > 0.2).mean() < 0.02  # the margin is dark (a star at most)


def test_trail_renderer_is_reproducible_and_draws_the_symbol():
    a = TS.render_composite("A", np.random.default_rng(7))
    b = TS.render_composite("A", np.random.default_rng(7))
    empty = TS.render_composite(None, np.random.default_rng(7))
    assert np.array_equal(a, b)
    assert (a > 0.5).sum() > 3 * max(1, (empty > 0.5).sum())


def _lit_extent(c, axis):
    cols = np.nonzero(c.max(axis=axis) > 0.5)[0]
    return cols[-1] - cols[0] + 1


def test_aspect_normalised_crop_widens_narrow_boxes_but_keeps_their_order():
    img = _sky()
    cv2.line(img, (300, 100), (300, 240), (230, 230, 230), 3, cv2.LINE_AA)  # an I: narrow and tall
    cv2.rectangle(img, (420, 100), (455, 240), (230, 230, 230), 3, cv2.LINE_AA)  # a narrow box letter
    thin, wide = (295, 95, 11, 150), (415, 95, 46, 150)
    square = [_lit_extent(L.crop(img, b), 0) for b in (thin, wide)]
    normed = [_lit_extent(L.crop(img, b, aspect_gamma=0.5), 0) for b in (thin, wide)]
    assert normed[0] > square[0] and normed[1] > square[1]  # the narrow side is widened
    assert normed[0] < normed[1] < 0.9 * L.INPUT_SIZE  # ... but a thinner letter stays thinner
    tall = _lit_extent(L.crop(img, wide, aspect_gamma=0.5), 1)
    assert normed[1] < tall  # and narrower than it is tall


def test_a_streak_crossing_the_trail_is_not_taken_in():
    img = _sky()
    pts = _paint_s(img)
    cv2.line(img, (0, 200), (639, 120), (220, 220, 220), 4, cv2.LINE_AA)  # headlights right across the S
    x, y, w, h = L.locate(img)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert x <= lo[0] + 3 and x + w >= hi[0] - 3 and y <= lo[1] + 3 and y + h >= hi[1] - 3
    assert x >= lo[0] - 12 and x + w <= hi[0] + 12  # the streak's ends, far left and right, are left out


def test_a_faint_thin_trail_in_haze_is_found():
    rng = np.random.default_rng(3)
    img = np.clip(12 + np.abs(rng.normal(0, 9, (360, 640, 3))), 0, 255).astype(np.uint8)  # sensor haze
    t = np.linspace(0, 2 * np.pi, 80)
    pts = np.column_stack([320 + 40 * np.sin(t), 100 + 120 * t / (2 * np.pi)]).astype(np.int32)
    cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, (75, 75, 75), 1, cv2.LINE_AA)  # 1 px, faint
    img[20, 600] = img[300, 40] = 255  # and the brightest things are two hot pixels
    box = L.locate(img)
    assert box is not None
    x, y, w, h = box
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert x <= lo[0] + 4 and x + w >= hi[0] - 4 and y <= lo[1] + 6 and y + h >= hi[1] - 6


def test_a_faint_trail_is_found_beside_a_bright_street_lamp():
    img = _sky()
    t = np.linspace(0, 2 * np.pi, 80)
    pts = np.column_stack([200 + 40 * np.sin(t), 100 + 120 * t / (2 * np.pi)]).astype(np.int32)
    cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, (60, 60, 60), 2, cv2.LINE_AA)  # a faint S
    cv2.circle(img, (520, 250), 11, (255, 255, 255), -1, cv2.LINE_AA)  # the brightest thing: a lamp
    box = L.locate(img)
    assert box is not None
    x, y, w, h = box
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert x <= lo[0] + 4 and x + w >= hi[0] - 4 and y <= lo[1] + 6 and y + h >= hi[1] - 6
    assert x + w < 400  # the lamp is not the symbol, nor taken in


def test_a_straight_letter_wins_over_a_small_lamp():
    img = _sky()
    cv2.line(img, (320, 100), (320, 240), (200, 200, 200), 3, cv2.LINE_AA)  # the letter I
    cv2.circle(img, (120, 60), 6, (255, 255, 255), -1, cv2.LINE_AA)  # a street light, brighter
    x, y, w, h = L.locate(img)
    assert abs(y - 100) <= 4 and abs(y + h - 240) <= 4 and abs(x - 320) <= 6


def test_a_camera_that_sees_none_of_the_symbol_is_drawn_again():
    """Held-out cameras (wide, strongly distorted lenses) can put the whole symbol beyond the lens model's
    valid radius; rendering then crashed on an empty trail. Seed 9794's first camera is such a one."""
    assert TS._render_once("A", np.random.default_rng(9794), TS.HELD_OUT) is None
    img, box = TS.render_composite("A", np.random.default_rng(9794), TS.HELD_OUT, with_box=True)
    x, y, w, h = box
    assert w > 10 and h > 10 and img[y:y + h, x:x + w].max() > 0.5  # the symbol, seen by the next camera


def test_a_faint_lamp_beside_the_symbol_is_not_taken_in():
    """Trial 70 of `evaluate --conditions hard.json`: a dim street light just below a painted 6 joined its box
    and the 6 was read as nothing. Only pieces about as bright as the symbol join it."""
    img = _sky()
    pts = _paint_s(img, x0=300, y0=120, size=60)
    lamp = np.zeros_like(img)
    cv2.circle(lamp, (358, 204), 9, (70, 70, 70), -1, cv2.LINE_AA)
    img = np.maximum(img, cv2.GaussianBlur(lamp, (0, 0), 3))  # a soft dim glow, 26 px across
    x, y, w, h = L.locate(img)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert x <= lo[0] + 3 and y <= lo[1] + 3 and x + w >= hi[0] - 3 and y + h >= hi[1] - 3
    assert y + h < 190  # the lamp's glow (from y 192 down) is left out


@pytest.mark.parametrize("shape", [(16, 16), (1, 500), (1, 1)])
def test_an_all_lit_or_tiny_image_is_read_as_nothing_painted(shape):
    """An all-white frame has no dark pixel to measure a streak's width from (the distance transform is
    infinite there): `read` once failed with an OverflowError."""
    from reader.cnn import NONE, default_reader

    assert default_reader().read(np.full(shape, 255, np.uint8)).symbol == NONE


def test_a_bold_trail_keeps_its_light_across_its_strokes():
    """A near camera, a large LED or bloom paints strokes 15-30 px wide. The background must not take them in:
    the median background alone kept a third of an 18 px stroke's light in its middle, and the reader saw the
    letter's outline."""
    for (h, w), width, size in (((540, 960), 18, 160), ((1080, 1920), 30, 480)):
        img = _sky(h, w)
        mask = np.zeros((h, w), np.uint8)
        pts = _paint_s(mask, x0=w // 3, y0=h // 6, size=size)
        cv2.polylines(mask, [pts.reshape(-1, 1, 2)], False, 255, width)
        img[mask > 0] = 230
        inner = cv2.erode(mask, np.ones((width // 2, width // 2), np.uint8)) > 0  # the strokes' middles
        lit = (230 - 12) / 255
        assert L.foreground(img)[inner].mean() > 0.9 * lit, (h, w)
        x, y, bw, bh = L.locate(img)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        assert x <= lo[0] and y <= lo[1] and x + bw >= hi[0] and y + bh >= hi[1]


@pytest.mark.parametrize("gap,smear", [(30, (6, 12)), (44, (10, 24)), (50, (-8, 20))])
def test_a_painted_letter_is_found_beside_a_car_s_two_lamps(gap, smear):
    """A car's two lamps, each a bold round blob or a short smear as it drives, outweighed a thin painted I
    (a lamp weighed a quarter of its light, a straight stroke a third): `locate` boxed the lamps, in the
    bench's held-out composites 1 in 6 of its misses. Two filled twins side by side are one lamp pair now,
    whether their glows touch (`gap` 30) or not (44, 50), and it weighs least of all."""
    img = _sky()
    cv2.line(img, (320, 100), (320, 180), (210, 210, 210), 2, cv2.LINE_AA)  # the letter I, thin and far
    for cx in (120, 120 + gap):
        cv2.line(img, (cx, 280), (cx + smear[0], 280 + smear[1]), (255, 255, 255), 18, cv2.LINE_AA)
    x, y, w, h = L.locate(img)
    assert abs(y - 100) <= 4 and abs(y + h - 180) <= 4 and abs(x - 320) <= 6


def test_a_bold_short_stroke_beside_one_lamp_is_still_the_letter():
    """The lamp pair rule needs twins: one filled blob beside a bold I of about its own size is not a pair,
    and the I (longer than any lamp's smear) is kept."""
    img = _sky()
    cv2.line(img, (320, 100), (320, 180), (230, 230, 230), 12, cv2.LINE_AA)  # a bold I
    cv2.circle(img, (120, 280), 9, (255, 255, 255), -1, cv2.LINE_AA)
    x, y, w, h = L.locate(img)
    assert abs(x + w / 2 - 320) <= 6 and h >= 70


def test_a_long_streak_passing_beside_the_letter_is_not_taken_in():
    """A headlight's streak that stops inside the frame and passes the letter's box (it runs out beyond it at
    both ends and is far longer than the letter) does not join the letter, though their boxes overlap; a
    broken-off stroke of the letter, which ends inside the letter's box, still does."""
    img = _sky()
    pts = _paint_s(img, x0=300, y0=120, size=60)
    cv2.line(img, (230, 215), (470, 165), (200, 200, 200), 3, cv2.LINE_AA)  # below the S, crossing its box
    x, y, w, h = L.locate(img)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert x <= lo[0] + 3 and x + w >= hi[0] - 3 and y + h <= hi[1] + 6 and x > 260
    img = _sky()
    cv2.line(img, (320, 100), (320, 150), (230, 230, 230), 3, cv2.LINE_AA)  # a P's upright, broken off
    t = np.linspace(-np.pi / 2, np.pi / 2, 30)
    bowl = np.column_stack([326 + 22 * np.cos(t), 118 + 18 * np.sin(t)]).astype(np.int32)
    cv2.polylines(img, [bowl.reshape(-1, 1, 2)], False, (230, 230, 230), 3, cv2.LINE_AA)
    cv2.line(img, (326, 136), (334, 136), (230, 230, 230), 3, cv2.LINE_AA)
    x, y, w, h = L.locate(img)
    assert y + h >= 146


def test_a_streak_that_ends_on_the_letter_is_not_taken_in():
    """A car's headlights that stop on the letter (their streak starts far off and ends inside its box) are
    longer than the letter and lie mostly outside its box: they do not join it, though their boxes overlap."""
    img = _sky()
    pts = _paint_s(img, x0=300, y0=100, size=120)
    cv2.line(img, (150, 290), (372, 190), (200, 200, 200), 3, cv2.LINE_AA)  # ends inside the S's box
    x, y, w, h = L.locate(img)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert x <= lo[0] + 3 and x + w >= hi[0] - 3 and y <= lo[1] + 3 and y + h >= hi[1] - 3
    assert x > 340 and y + h <= hi[1] + 8
