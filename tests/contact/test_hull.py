"""Object models from two silhouettes (howtransfer/contact/hull.py): a crafted object on the table,
its masks rendered in two calibrated views, gets a box of its size and orientation — including
the flat and lying objects (a tool, an eraser) whose mask-area sphere has its centre below the
table and gave no model before."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from howtransfer.contact.hull import HullParams, ObjectMasks, fit_box
from howtransfer.geometry.camera import CameraModel
from howtransfer.geometry.so3 import quat_to_matrix

W, H, SCALE = 640, 480, 0.5
UP = np.array([0.0, 0.0, 1.0])


def camera(name: str, az_deg: float, el_deg: float, dist_m: float = 0.75) -> CameraModel:
    """A pinhole view of the table centre from azimuth / elevation [deg], OpenCV axes."""
    az, el = np.deg2rad(az_deg), np.deg2rad(el_deg)
    c = dist_m * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    z = -c / np.linalg.norm(c)
    x = np.cross(z, UP)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.stack([x, np.cross(z, x), z], axis=1), c
    K = np.array([[600.0, 0, (W - 1) / 2], [0, 600.0, (H - 1) / 2], [0, 0, 1]])
    return CameraModel(name, K, np.zeros(5), T, (W, H))


def box_corners(centre, half, yaw_deg: float) -> np.ndarray:
    R = np.array([[np.cos(np.deg2rad(yaw_deg)), -np.sin(np.deg2rad(yaw_deg)), 0],
                  [np.sin(np.deg2rad(yaw_deg)), np.cos(np.deg2rad(yaw_deg)), 0], [0, 0, 1]])
    s = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return (s * half) @ R.T + centre


def lying_cylinder_points(centre, radius, half_length, yaw_deg: float) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring = np.c_[np.zeros_like(a), radius * np.cos(a), radius * np.sin(a)]
    p = np.concatenate([ring + [-half_length, 0, 0], ring + [half_length, 0, 0]])
    y = np.deg2rad(yaw_deg)
    R = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return p @ R.T + centre


def mask(cam: CameraModel, points_world: np.ndarray) -> np.ndarray:
    """The silhouette (convex hull of the projected points) at SCALE of the full image."""
    uv = (cam.project(points_world) + 0.5) * SCALE - 0.5
    m = np.zeros((int(H * SCALE), int(W * SCALE)), np.uint8)
    cv2.fillConvexPoly(m, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    return m.astype(bool)


def fit(points_world: np.ndarray, cams) -> object:
    obj = ObjectMasks(40, {c.name: mask(c, points_world) for c in cams}, {c.name: 30 for c in cams}, SCALE)
    centroid = points_world.mean(axis=0) - [0, 0, 0.03]  # the mask-area sphere's centre, off and low
    return fit_box(obj, {c.name: c for c in cams}, centroid, UP, 0.0, HullParams())


def yaw_error_deg(box, yaw_deg: float) -> float:
    x = quat_to_matrix(box.quat_xyzw)[:, 0]
    d = abs(np.rad2deg(np.arctan2(x[1], x[0])) - yaw_deg) % 180
    return min(d, 180 - d)


CAMS = (camera("left", -20, 45), camera("right", 70, 40))


# tolerance on the full extents: two views over-estimate a compact object (the cones' wedges,
# module docstring of howtransfer/contact/hull.py), less so a long flat one
@pytest.mark.parametrize("half, yaw, tol", [((0.08, 0.012, 0.01), 25.0, 0.01),   # a flat tool-like bar lying on the table
                                            ((0.03, 0.018, 0.006), -60.0, 0.02),  # an eraser
                                            ((0.03, 0.03, 0.05), 0.0, 0.02)])      # an upright box
def test_a_box_on_the_table_gets_its_size_orientation_and_place(half, yaw, tol):
    half = np.asarray(half)
    centre = np.array([0.02, -0.01, half[2]])
    box = fit(box_corners(centre, half, yaw), CAMS)
    assert box is not None
    assert np.all(box.half_extents_m > 0.002)  # not degenerate
    # sizes within tol (full extents), the bottom on the table, the centre within 1 cm
    assert np.abs(2 * box.half_extents_m - 2 * half).max() < tol, (box.half_extents_m, half)
    assert abs(box.centre_world_m[2] - box.half_extents_m[2]) < 1e-9
    assert np.linalg.norm(box.centre_world_m[:2] - centre[:2]) < 0.01
    R = quat_to_matrix(box.quat_xyzw)
    assert R[:, 2] @ UP == pytest.approx(1.0)  # box z is the table normal
    if half[0] > 1.3 * half[1]:
        assert yaw_error_deg(box, yaw) < 10.0


def test_a_lying_cylinder_is_a_low_long_box():
    centre = np.array([0.0, 0.02, 0.013])
    box = fit(lying_cylinder_points(centre, 0.013, 0.075, 40.0), CAMS)
    assert box is not None
    assert 2 * box.half_extents_m[0] == pytest.approx(0.15 + 0.0, abs=0.012)
    assert 2 * box.half_extents_m[2] == pytest.approx(0.026, abs=0.008)
    assert yaw_error_deg(box, 40.0) < 10.0


def test_masks_that_do_not_meet_give_no_model():
    a = box_corners(np.array([0.1, 0.0, 0.02]), np.array([0.02, 0.02, 0.02]), 0.0)
    b = box_corners(np.array([-0.1, 0.05, 0.02]), np.array([0.02, 0.02, 0.02]), 0.0)
    obj = ObjectMasks(40, {"left": mask(CAMS[0], a), "right": mask(CAMS[1], b)}, {"left": 30, "right": 30}, SCALE)
    assert fit_box(obj, {c.name: c for c in CAMS}, np.array([0.0, 0.0, 0.02]), UP, 0.0, HullParams()) is None
