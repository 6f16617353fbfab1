"""CameraModel.project gives OpenCV's projectPoints pixels, to the bit, with and without lens
distortion (the undistorted case skips OpenCV for speed), and NaN behind the camera."""

import cv2
import numpy as np
import pytest

from howtransfer.geometry.camera import CameraModel

K = np.array([[623.2062266014909, 0.0, 324.4168304221624], [0.0, 622.0751729745069, 239.95964172079104], [0, 0, 1.0]])


@pytest.mark.parametrize("dist", [np.zeros(5), np.zeros(4), np.array([-0.21, 0.05, 1e-3, -2e-3, 0.0])])
def test_project_matches_opencv_bit_for_bit(dist):
    rng = np.random.default_rng(7)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.3, -0.2, 0.1]))[0]
    T[:3, 3] = [0.2, -0.1, 0.5]
    cam = CameraModel("v", K, dist, T, (640, 480))
    X = rng.normal(size=(20000, 3)) * rng.choice([1e-3, 1.0, 50.0], size=(20000, 1))
    uv = cam.project(X)
    pc = cam.to_camera(X)
    front = pc[:, 2] > 1e-9
    assert front.any() and (~front).any()
    ref, _ = cv2.projectPoints(pc[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, dist)
    np.testing.assert_array_equal(uv[front], ref.reshape(-1, 2))
    assert np.isnan(uv[~front]).all()
