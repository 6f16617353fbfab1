"""DP3 point clouds from depth images: unproject, fuse views, crop to the work area, sample.

Conventions (DESIGN §6): metres; cameras look along +z (OpenCV); pixel (0, 0) is the centre of
the top-left pixel; ``T_world_camera`` maps camera to world coordinates. Depth images are
pinhole (undistorted: rendered or rectified) and hold the camera-frame z [m]; 0, negative or
non-finite values mean "no reading". Colours stay 0-255 as DP3 expects (``data/point_cloud``
(T, N, 6) float32: xyz world [m] + rgb).

Farthest-point sampling is plain numpy (O(M·N), ~0.05 s for 20 000 candidates to 1024 points):
DP3 itself samples with pytorch3d on CUDA; ``fpsample`` would be faster but is not a dependency.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DepthView:
    """One camera's depth frame: ``depth_m`` (H, W) z [m]; ``rgb`` (H, W, 3) uint8;
    ``K`` (3, 3) pinhole intrinsics [px]; ``T_world_camera`` (4, 4) camera -> world [m]."""

    depth_m: np.ndarray
    rgb: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray


def unproject_depth(depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) depth [m] -> ((M, 3) world points [m], (M,) flat pixel indices of the valid pixels).

    Pixel (u, v) with depth z maps to the camera point z · K⁻¹ (u, v, 1), then to the world.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be (H, W), got shape {depth.shape}")
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    T = np.asarray(T_world_camera, dtype=np.float64).reshape(4, 4)
    flat = np.flatnonzero(np.isfinite(depth) & (depth > 0))
    v, u = np.divmod(flat, depth.shape[1])
    z = depth.reshape(-1)[flat]
    x = (u - K[0, 2] - K[0, 1] * (v - K[1, 2]) / K[1, 1]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    p_cam = np.stack([x, y, z], axis=1)
    return p_cam @ T[:3, :3].T + T[:3, 3], flat


def fuse_views(views: Sequence[DepthView]) -> np.ndarray:
    """Every valid pixel of every view -> (M, 6) float64: xyz world [m] + rgb 0-255."""
    parts = []
    for view in views:
        rgb = np.asarray(view.rgb)
        if rgb.shape != (*np.shape(view.depth_m), 3):
            raise ValueError(f"rgb {rgb.shape} does not match depth {np.shape(view.depth_m)} + (3,)")
        xyz, flat = unproject_depth(view.depth_m, view.K, view.T_world_camera)
        parts.append(np.concatenate([xyz, rgb.reshape(-1, 3)[flat].astype(np.float64)], axis=1))
    return np.concatenate(parts) if parts else np.zeros((0, 6))


def crop_to_box(points: np.ndarray, box_min_m: Sequence[float], box_max_m: Sequence[float]) -> np.ndarray:
    """Keep the rows of (M, 3+) ``points`` whose xyz lies in the axis-aligned world box (inclusive)."""
    lo, hi = np.asarray(box_min_m, dtype=np.float64), np.asarray(box_max_m, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or (lo > hi).any():
        raise ValueError(f"box must be two (3,) corners with min <= max, got {lo} and {hi}")
    xyz = points[:, :3]
    return points[((xyz >= lo) & (xyz <= hi)).all(axis=1)]


def farthest_point_sample(xyz: np.ndarray, n: int, start_index: int = 0) -> np.ndarray:
    """Indices of ``n`` points of (M, 3) ``xyz`` chosen greedily farthest from those chosen so far.

    Deterministic: starts at ``start_index``; ties go to the lowest index. Returns all M indices
    (in order) when M <= n.
    """
    pts = np.asarray(xyz, dtype=np.float64)
    m = len(pts)
    if m <= n:
        return np.arange(m)
    if not 0 <= start_index < m:
        raise ValueError(f"start_index {start_index} outside 0..{m - 1}")
    x, y, z = (np.ascontiguousarray(pts[:, k]) for k in range(3))  # column arithmetic: ~15x einsum's speed
    chosen = np.empty(n, dtype=np.int64)
    chosen[0] = start_index
    dist2 = (x - x[start_index]) ** 2 + (y - y[start_index]) ** 2 + (z - z[start_index]) ** 2
    for i in range(1, n):
        j = int(np.argmax(dist2))
        chosen[i] = j
        np.minimum(dist2, (x - x[j]) ** 2 + (y - y[j]) ** 2 + (z - z[j]) ** 2, out=dist2)
    return chosen


def pad_points(points: np.ndarray, n: int) -> np.ndarray:
    """(M, C) -> (n, C): the first n rows, zero rows appended when M < n."""
    out = np.zeros((n, points.shape[1]), dtype=points.dtype)
    k = min(n, len(points))
    out[:k] = points[:k]
    return out


def dp3_point_cloud(views: Sequence[DepthView], box_min_m: Sequence[float], box_max_m: Sequence[float],
                    n_points: int = 1024, *, max_candidates: int | None = 20_000, seed: int = 0) -> np.ndarray:
    """One DP3 observation: fuse ``views``, crop to the work-area box, FPS to ``n_points``.

    Returns (n_points, 6) float32, xyz world [m] + rgb 0-255, zero-padded when the box holds fewer
    points. ``max_candidates`` first draws that many points uniformly (seeded) to bound the
    FPS cost; None uses every point. FPS starts at the first candidate.
    """
    pts = crop_to_box(fuse_views(views), box_min_m, box_max_m)
    if max_candidates is not None and len(pts) > max_candidates:
        keep = np.sort(np.random.default_rng(seed).choice(len(pts), max_candidates, replace=False))
        pts = pts[keep]
    sample = pts[farthest_point_sample(pts[:, :3], n_points)] if len(pts) else pts
    return pad_points(sample.astype(np.float32), n_points)
