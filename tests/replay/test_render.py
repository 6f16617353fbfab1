"""Re-rendering replayed states at calibrated cameras: the gripper and the objects appear where
the camera model projects them, the depth image unprojects onto the table plane, and a
scaled camera sees the same scene at another size."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")

from howtransfer.geometry import se3  # noqa: E402
from howtransfer.replay import gripper as G  # noqa: E402
from howtransfer.replay.render import EpisodeRenderer, RenderCamera, RenderObject  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
ASSETS = REPO / ".cache" / "models" / "robosuite"


@pytest.fixture(scope="module")
def assets() -> Path:
    if not (ASSETS / G.GRIPPER_XML).is_file():
        pytest.skip(f"robot models not installed: {ASSETS / G.GRIPPER_XML} is absent (run `make env`)")
    return ASSETS


def _camera(W=320, H=240):
    """An OpenCV camera 0.8 m above the table origin looking straight down (image x = world x)."""
    K = np.array([[300.0, 0, (W - 1) / 2 + 7], [0, 300.0, (H - 1) / 2 - 5], [0, 0, 1]])
    R = np.diag([1.0, -1.0, -1.0])  # camera z = world −z, camera y = world −y
    return RenderCamera("top", K, se3.make(R, np.array([0.0, 0.0, 0.8])), (W, H))


def _project(cam, p):
    pc = se3.inverse(cam.T_world_camera) @ np.r_[p, 1.0]
    uv = cam.K @ (pc[:3] / pc[2])
    return uv[:2]


def test_objects_and_gripper_appear_where_the_camera_projects_them(assets):
    cam = _camera()
    objs = [RenderObject("cup", "cylinder", (0.03, 0.05))]
    with EpisodeRenderer(assets, [cam], objs, [0.0, 0.0, 1.0], 0.0) as r:
        far_tcp = (np.array([5.0, 5.0, 5.0]), np.array([0.0, 0.0, 0.0, 1.0]))
        r.set_state(*far_tcp, 0.08, np.array([[0.1, -0.05, 0.05, 0, 0, 0, 1.0]]))
        img = r.render("top")
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8 and img.std() > 1
        u, v = _project(cam, np.array([0.1, -0.05, 0.1]))  # the cylinder's top centre
        cup = img[int(round(v)) - 2 : int(round(v)) + 3, int(round(u)) - 2 : int(round(u)) + 3].reshape(-1, 3).mean(0)
        assert cup[0] > cup[2] + 60  # the first object's orange, not the table
        table_px = img[20, 20].astype(int)
        # the hand above the object's place, approach pointing down (+z of the TCP = world −z)
        R = np.diag([1.0, -1.0, -1.0])
        from howtransfer.geometry.so3 import quat_from_matrix

        r.set_state(np.array([-0.1, 0.05, 0.15]), quat_from_matrix(R), 0.04, np.array([[0.1, -0.05, 0.05, 0, 0, 0, 1.0]]))
        img2 = r.render("top")
        u2, v2 = _project(cam, np.array([-0.1, 0.05, 0.25]))  # the hand's back, 10 cm above the TCP
        hand = img2[int(round(v2)), int(round(u2))].astype(int)
        assert np.abs(hand - table_px).sum() > 40  # something other than the table is there now
        assert np.array_equal(img2[int(round(v)), int(round(u))], img[int(round(v)), int(round(u))])  # the cup unchanged


def test_depth_unprojects_onto_the_table_plane_and_scaling_keeps_the_geometry(assets):
    cam = _camera()
    small = RenderCamera("small", cam.K, cam.T_world_camera, cam.image_size).scaled((160, 120))
    with EpisodeRenderer(assets, [cam, small], [], [0.0, 0.0, 1.0], 0.0) as r:
        r.set_state(np.array([5.0, 5.0, 5.0]), np.array([0.0, 0.0, 0.0, 1.0]), 0.08, np.zeros((0, 7)))
        d = r.render("top", depth=True)
        assert d.dtype == np.float32 and d.shape == (240, 320)
        np.testing.assert_allclose(np.median(d), 0.8, atol=0.003)  # the table top is 0.8 m below the camera
        ds = r.render("small", depth=True)
        np.testing.assert_allclose(np.median(ds), 0.8, atol=0.003)
        assert small.K[0, 0] == pytest.approx(150.0) and small.image_size == (160, 120)
