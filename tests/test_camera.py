"""The camera model: pinhole geometry, OpenCV lens distortion, pose, JSON file."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from painter.errors import InputError
from reader.camera import Camera


def test_look_at_point_lands_on_the_principal_point_and_axes_point_the_right_way():
    cam = Camera(width=640, height=480, position=(1.0, -5.0, 2.0), look_at=(1.0, 0.0, 2.0))
    uv, ok = cam.project([[1.0, 0.0, 2.0], [1.5, 0.0, 2.0], [1.0, 0.0, 2.5], [1.0, -8.0, 2.0]])
    assert ok.tolist() == [True, True, True, False]  # the last one is behind the camera
    assert np.allclose(uv[0], [320, 240], atol=1e-6)
    assert uv[1, 0] > 320 and abs(uv[1, 1] - 240) < 1e-6  # +x is to the right
    assert uv[2, 1] < 240 and abs(uv[2, 0] - 320) < 1e-6  # +z is up (smaller row)


def test_horizontal_field_of_view_reaches_the_image_edge():
    cam = Camera(width=800, height=600, hfov_deg=70, position=(0, 0, 0), look_at=(0, 1, 0))
    edge = np.tan(np.radians(35.0))
    uv, ok = cam.project([[edge, 1.0, 0.0], [-edge, 1.0, 0.0]])
    assert ok.all()
    assert np.allclose(uv[:, 0], [800, 0], atol=1e-6)
    assert cam.pixels_per_metre(1.0) == pytest.approx(400 / edge)


def test_distortion_follows_opencv_and_inverts_with_undistort_points():
    pts = np.array([[0.8, 0.0, 1.9], [-0.6, 0.0, 1.0], [0.1, 0.0, 1.5]])
    pin = Camera(width=640, height=480)
    barrel = Camera(width=640, height=480, distortion=(-0.25, 0.05, 0.001, -0.001))
    uv0, _ = pin.project(pts)
    uv1, ok = barrel.project(pts)
    assert ok.all()
    c = np.array([320, 240])
    assert np.all(np.linalg.norm(uv1 - c, axis=1) < np.linalg.norm(uv0 - c, axis=1))  # barrel pulls inward
    back = cv2.undistortPoints(uv1.reshape(-1, 1, 2), barrel.K, np.array(barrel.distortion), P=barrel.K)
    assert np.allclose(back.reshape(-1, 2), uv0, atol=0.05)


def test_points_beyond_the_distortion_fold_are_not_valid():
    cam = Camera(width=640, height=480, distortion=(-0.5, 0.0, 0.0, 0.0), position=(0, 0, 0), look_at=(0, 1, 0))
    # the polynomial r (1 - 0.5 r^2) stops growing at r^2 = 2/3: a point at r = 1.2 would fold back
    _, ok = cam.project([[0.3, 1.0, 0.0], [1.2, 1.0, 0.0]])
    assert ok.tolist() == [True, False]


def test_pose_rotation_is_orthonormal_and_looks_along_the_view_direction():
    cam = Camera(position=(3.0, -4.0, 0.5), look_at=(0.0, 0.0, 1.5))
    R = cam.rotation()
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    fwd = np.array([-3.0, 4.0, 1.0]) / np.linalg.norm([-3.0, 4.0, 1.0])
    assert np.allclose(R[2], fwd)
    assert cam.to_camera([cam.look_at])[0, :2] == pytest.approx([0, 0], abs=1e-12)


def test_a_camera_turned_clockwise_sees_a_vertical_line_lean_the_other_way():
    line = [[0.0, 0.0, 1.0], [0.0, 0.0, 2.0]]  # a vertical metre at the look-at point
    level = Camera(width=640, height=480)
    uv0, _ = level.project(line)
    assert abs(uv0[0, 0] - uv0[1, 0]) < 1e-6  # upright in a level camera
    for roll in (10.0, -25.0):
        cam = Camera(width=640, height=480, roll_deg=roll)
        uv, ok = cam.project(line)
        assert ok.all()
        d = uv[1] - uv[0]  # bottom to top, in pixels (y down)
        # the camera's top turned right by `roll`: the world's up turns left (counter-clockwise) by it
        assert np.degrees(np.arctan2(-d[0], -d[1])) == pytest.approx(roll, abs=1e-6)
        assert np.linalg.norm(d) == pytest.approx(np.linalg.norm(uv0[1] - uv0[0]), rel=1e-9)
        R = cam.rotation()
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.allclose(R[2], level.rotation()[2])


def test_camera_json_round_trip(tmp_path):
    cam = Camera(width=1920, height=1080, hfov_deg=45, distortion=(-0.1, 0.01, 0, 0), position=(0.5, -8, 1.2),
                 look_at=(0, 0, 1.6), fps=60, shutter_s=0.01, roll_deg=-7.5)
    path = cam.save(tmp_path / "cam.json")
    assert Camera.load(path) == cam
    assert Camera.from_json({}) == Camera()  # every key is optional
    assert Camera.from_json({"width": 640}).width == 640


@pytest.mark.parametrize("bad, word", [
    ({"widht": 640}, "unknown"),
    ({"width": "wide"}, "width"),
    ({"width": 5}, "width"),
    ({"distortion": [0, 0]}, "distortion"),
    ({"position": [0, 0, "x"]}, "position"),
    ({"hfov_deg": 179}, "hfov_deg"),
    ({"fps": -1}, "fps"),
    ({"roll_deg": 270}, "roll_deg"),
    ({"roll_deg": "level"}, "roll_deg"),
    ({"position": [0, 0, 1], "look_at": [0, 0, 1]}, "differ"),
    ({"fps": 60, "shutter_s": 0.05}, "shutter_s"),
    ([1, 2], "object"),
])
def test_bad_camera_json_names_the_problem(tmp_path, bad, word):
    p = tmp_path / "cam.json"
    p.write_text(json.dumps(bad))
    with pytest.raises(InputError, match=word) as e:
        Camera.load(p)
    assert str(p) in str(e.value)


def test_missing_or_garbled_camera_file(tmp_path):
    with pytest.raises(InputError):
        Camera.load(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{width: 3")
    with pytest.raises(InputError):
        Camera.load(tmp_path / "bad.json")
