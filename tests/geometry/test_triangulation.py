"""N-view DLT in undistorted normalised coordinates."""

import numpy as np
import pytest

from howtransfer.geometry import se3, so3
from howtransfer.geometry.camera import CameraModel
from howtransfer.geometry.triangulation import triangulate

K = np.array([[615.0, 0, 320.0], [0, 615.0, 240.0], [0, 0, 1]])


def _camera(name, center, dist=(0.0, 0.0, 0.0, 0.0, 0.0)):
    z = -np.asarray(center, float) / np.linalg.norm(center)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return CameraModel(name, K, np.array(dist), se3.make(np.stack([x, np.cross(z, x), z], 1), center), (640, 480))


@pytest.fixture(scope="module")
def cams():
    dist = (0.08, -0.15, 0.001, -0.002, 0.03)  # RealSense-like, non-zero to exercise undistortion
    return [_camera("a", [-0.3, -0.5, 0.5], dist), _camera("b", [0.4, -0.45, 0.55], dist),
            _camera("c", [0.0, 0.6, 0.6])]


def test_dlt_recovers_points_exactly_without_noise(cams):
    rng = np.random.default_rng(0)
    X = rng.uniform(-0.15, 0.15, size=(500, 3))
    uv = np.stack([c.project(X) for c in cams])
    for views in ([0, 1], [0, 1, 2]):
        tri = triangulate([cams[i] for i in views], uv[views])
        np.testing.assert_allclose(tri.points_world, X, atol=1e-7)
        assert np.nanmax(tri.reproj_err_px) < 1e-5
        assert tri.positive_depth.all()


def test_missing_views_and_points(cams):
    X = np.array([[0.0, 0.0, 0.0], [0.05, 0.02, -0.03], [0.1, 0.0, 0.0]])
    uv = np.stack([c.project(X) for c in cams])
    uv[1, 0] = np.nan  # point 0 only in views 0 and 2
    uv[1:, 2] = np.nan  # point 2 only in view 0
    tri = triangulate(cams, uv)
    np.testing.assert_allclose(tri.points_world[:2], X[:2], atol=1e-7)
    assert np.isnan(tri.points_world[2]).all()
    assert list(tri.n_views) == [2, 3, 1]
    assert np.isnan(tri.reproj_err_px[0, 1])


def test_points_behind_a_camera_are_rejected():
    a = CameraModel("a", K, np.zeros(5), np.eye(4), (640, 480))
    b = CameraModel("b", K, np.zeros(5), se3.make(so3.exp([0.0, 0.2, 0.0]), [0.3, 0.0, 0.0]), (640, 480))
    X = np.array([[0.05, 0.0, 1.0]])
    uv = np.stack([a.project(X), b.project(X)])
    assert np.isfinite(triangulate([a, b], uv).points_world).all()
    # pixels of a point behind both cameras (pinhole maths without the front check): the DLT
    # solution lies behind the cameras and is rejected
    Xb = np.array([0.05, 0.0, -1.0])
    pix = [(K @ (c.to_camera(Xb[None])[0] / c.to_camera(Xb[None])[0, 2]))[:2][None] for c in (a, b)]
    uvb = np.stack(pix)
    tri = triangulate([a, b], uvb)
    assert not tri.positive_depth[0] and np.isnan(tri.points_world[0]).all()


def test_noise_gives_pixel_level_reprojection_error(cams):
    rng = np.random.default_rng(1)
    X = rng.uniform(-0.1, 0.1, size=(2000, 3))
    uv = np.stack([c.project(X) for c in cams[:2]]) + rng.normal(0, 2.5, (2, 2000, 2))
    tri = triangulate(cams[:2], uv)
    med = np.nanmedian(tri.reproj_err_px)
    assert 0.5 < med < 2.5
    assert np.median(np.linalg.norm(tri.points_world - X, axis=1)) < 0.01
