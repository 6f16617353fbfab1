"""Point clouds for DP3: unprojection round trip on a ray-cast plane + box, fusion, crop, FPS, padding."""

from __future__ import annotations

import numpy as np
import pytest

from howtransfer.export import (
    DepthView,
    crop_to_box,
    dp3_point_cloud,
    farthest_point_sample,
    fuse_views,
    pad_points,
    unproject_depth,
)

W, H = 96, 72
K = np.array([[80.0, 0.0, (W - 1) / 2], [0.0, 80.0, (H - 1) / 2], [0.0, 0.0, 1.0]])
BOX_MIN, BOX_MAX = np.array([0.05, 0.02, 0.0]), np.array([0.15, 0.12, 0.08])  # a box on the table z = 0


def look_at(eye, target) -> np.ndarray:
    """T_world_camera of a camera at ``eye`` looking at ``target`` (+z forward, +y down-ish)."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def render(T_world_camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast depth [m] (camera z), rgb (table grey, box red) and the world hit points (H, W, 3)."""
    v, u = np.mgrid[0:H, 0:W]
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    R, o = T_world_camera[:3, :3], T_world_camera[:3, 3]
    d = d_cam @ R.T  # world direction whose camera z component is 1: the ray parameter is the depth
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)
        t1, t2 = (BOX_MIN - o) / d, (BOX_MAX - o) / d  # slab method
        t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit_box = (t_near <= t_far) & (t_near > 0)
    t = np.where(hit_box, np.minimum(t_near, t_plane), t_plane)
    depth = np.where(np.isfinite(t), t, 0.0)
    rgb = np.where(hit_box[..., None] & (t_near <= t_plane)[..., None], [200, 30, 30], [120, 120, 120])
    return depth, rgb.astype(np.uint8), o + d * depth[..., None]


T_A = look_at(np.array([0.0, -0.5, 0.6]), [0.1, 0.07, 0.0])
T_B = look_at(np.array([0.5, 0.4, 0.5]), [0.1, 0.07, 0.0])


def test_unprojection_round_trips_with_projection():
    depth, _, hits = render(T_A)
    xyz, flat = unproject_depth(depth, K, T_A)
    assert len(flat) == H * W  # every ray hits the table or the box
    np.testing.assert_allclose(xyz, hits.reshape(-1, 3)[flat], atol=1e-9)
    # project back: the same pixels, and each point lies on the table or the box surface
    T_cw = np.linalg.inv(T_A)
    p = xyz @ T_cw[:3, :3].T + T_cw[:3, 3]
    uv = (p @ K.T)[:, :2] / p[:, 2:]
    v, u = np.divmod(flat, W)
    np.testing.assert_allclose(uv, np.stack([u, v], 1), atol=1e-9)
    on_table = np.abs(xyz[:, 2]) < 1e-9
    in_box = ((xyz >= BOX_MIN - 1e-9) & (xyz <= BOX_MAX + 1e-9)).all(1)
    assert (on_table | in_box).all() and in_box.sum() > 100
    # the box top is seen at z = 0.08
    assert np.isclose(xyz[in_box, 2].max(), BOX_MAX[2])


def test_no_reading_pixels_are_dropped():
    depth = np.full((4, 5), 1.0)
    depth[0, 0], depth[1, 2], depth[3, 4] = 0.0, np.nan, -1.0
    xyz, flat = unproject_depth(depth, K, np.eye(4))
    assert len(xyz) == 17 and 0 not in flat and 7 not in flat and 19 not in flat
    np.testing.assert_allclose(xyz[:, 2], 1.0)  # identity pose: camera frame = world frame


def test_fusion_crop_and_dp3_cloud():
    views = [DepthView(*render(T)[:2], K, T) for T in (T_A, T_B)]
    pts = fuse_views(views)
    assert pts.shape == (2 * H * W, 6)
    above_table = [0.0, 0.0, 0.01]
    box = crop_to_box(pts, BOX_MIN - 0.005 + above_table, BOX_MAX + 0.005)
    assert len(box) > 200 and (box[:, 3:] == [200, 30, 30]).all()  # only the red box is inside
    cloud = dp3_point_cloud(views, [-0.2, -0.2, -0.01], [0.4, 0.3, 0.2], n_points=1024)
    assert cloud.shape == (1024, 6) and cloud.dtype == np.float32
    assert (cloud[:, 3:] >= 0).all() and (cloud[:, 3:] <= 255).all()
    assert (np.abs(cloud).sum(1) > 0).all()  # enough points: no padding
    np.testing.assert_array_equal(cloud, dp3_point_cloud(views, [-0.2, -0.2, -0.01], [0.4, 0.3, 0.2]))
    sparse = dp3_point_cloud(views, BOX_MIN - 0.005 + above_table, BOX_MAX + 0.005, n_points=4096)
    assert (np.abs(sparse[len(box):]).sum() == 0) and (np.abs(sparse[:len(box)]).sum(1) > 0).all()


def min_pairwise_distance(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    return float(d.min())


def test_fps_spreads_points_and_is_deterministic():
    rng = np.random.default_rng(3)
    # uneven density: a dense blob and a sparse sheet
    xyz = np.concatenate([rng.normal(0, 0.01, (4000, 3)), rng.uniform(-0.3, 0.3, (1000, 3)) * [1, 1, 0.1]])
    idx = farthest_point_sample(xyz, 256, start_index=7)
    assert len(set(idx.tolist())) == 256 and idx[0] == 7
    np.testing.assert_array_equal(idx, farthest_point_sample(xyz, 256, start_index=7))
    fps_d = min_pairwise_distance(xyz[idx])
    rand_d = min_pairwise_distance(xyz[rng.choice(len(xyz), 256, replace=False)])
    assert fps_d > 10 * rand_d, (fps_d, rand_d)
    # every point is within the sample's covering radius of the sample, and that radius is small
    cover = np.linalg.norm(xyz[:, None] - xyz[idx][None], axis=-1).min(1).max()
    assert cover < 0.1
    np.testing.assert_array_equal(farthest_point_sample(xyz[:10], 256), np.arange(10))
    with pytest.raises(ValueError, match="start_index"):
        farthest_point_sample(xyz, 5, start_index=len(xyz))


def test_padding():
    p = np.arange(12, dtype=np.float32).reshape(2, 6)
    out = pad_points(p, 5)
    assert out.shape == (5, 6) and out.dtype == np.float32
    np.testing.assert_array_equal(out[:2], p)
    assert not out[2:].any()
    np.testing.assert_array_equal(pad_points(np.zeros((9, 6)), 4), np.zeros((4, 6)))
    assert dp3_point_cloud([], [0, 0, 0], [1, 1, 1], n_points=8).shape == (8, 6)
