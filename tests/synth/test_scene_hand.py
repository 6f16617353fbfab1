"""Scene library, hand model and the lens-distortion warp."""

from __future__ import annotations

import cv2
import numpy as np

from howtransfer.geometry.camera import CameraModel
from howtransfer.synth.hand import BONES, keypoints_hand, wrist_frame
from howtransfer.synth.render import distortion_map
from howtransfer.synth.scene import lowest_z, make_object, pose


def test_grasp_type_depends_on_the_object():
    rng = np.random.default_rng(0)
    grasps = {
        k: {make_object(k, "o", rng)[1] for _ in range(30)}
        for k in ("cylinder", "mug", "eraser", "tool", "box", "sphere")
    }
    assert grasps["cylinder"] == grasps["mug"] == grasps["tool"] == {"power"}
    assert grasps["eraser"] == {"lateral"}
    assert "pinch" in grasps["box"] and "pinch" in grasps["sphere"]


def test_rest_pose_sits_on_the_table():
    rng = np.random.default_rng(1)
    for kind in ("box", "cylinder", "sphere", "mug", "tool", "eraser"):
        prims, _, _ = make_object(kind, "o", rng)
        T = pose([0.0, 0.0, 0.0])
        T[2, 3] = -lowest_z(prims, T)
        assert abs(lowest_z(prims, T)) < 1e-12 and T[2, 3] > 0


def test_hand_keeps_bone_lengths_and_wrist_frame_while_closing():
    lengths = []
    for grasp in ("pinch", "power", "lateral", "power_top"):
        for k in np.linspace(0, 1, 6):
            kp = keypoints_hand(k, grasp, 1.0)
            lengths.append([np.linalg.norm(kp[a] - kp[b]) for a, b in BONES])
            np.testing.assert_allclose(wrist_frame(kp[None])[0], np.eye(4), atol=1e-9)  # H is the wrist frame
            assert kp[[4, 8, 12, 16, 20], 2].min() > -0.01  # fingers curl towards the palm side (+z)
    assert np.ptp(np.asarray(lengths), axis=0).max() < 1e-12
    open_, closed = keypoints_hand(0.0, "power", 1.0), keypoints_hand(1.0, "power", 1.0)
    assert np.linalg.norm(closed[12] - closed[0]) < np.linalg.norm(open_[12] - open_[0]) - 0.04


def test_distortion_warp_moves_pixels_where_project_says():
    W, H = 320, 240
    K = np.array([[300.0, 0, 163.0], [0, 300.0, 118.0], [0, 0, 1]])
    cam = CameraModel("v", K, [0.08, -0.03, 0.001, -0.0008, 0.0], np.eye(4), (W, H))
    pts = np.array([[0.25, 0.18, 1.0], [-0.3, -0.2, 1.0], [0.0, 0.0, 1.0]])
    for p in pts:
        pin = K @ p / p[2]
        img = np.zeros((H, W), np.float32)
        cv2.circle(img, (int(round(pin[0] * 8)), int(round(pin[1] * 8))), 24, 1.0, -1, cv2.LINE_AA, shift=3)
        warped = cv2.remap(img, *distortion_map(cam), cv2.INTER_LINEAR)
        ys, xs = np.nonzero(warped > 0)
        w = warped[ys, xs]
        centroid = np.array([xs @ w, ys @ w]) / w.sum()
        assert np.linalg.norm(centroid - cam.project(p[None])[0]) < 0.3
