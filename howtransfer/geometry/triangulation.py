"""N-view DLT triangulation in undistorted normalised coordinates (paper App. A).

Each view contributes the two rows ``x P3 - P1`` and ``y P3 - P2`` of its normalised projection
``P = [R | t]`` (world -> camera), so the linear system is in metric-free, well-conditioned units
and lens distortion has already been removed. Reprojection errors are measured in raw pixels
through ``CameraModel.project`` (distortion included).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.geometry.camera import CameraModel


@dataclass(frozen=True)
class Triangulation:
    """Result for P points seen by V views.

    points_world: (P, 3) [m], NaN where fewer than two views observed the point or the solution
    lies behind a camera; reproj_err_px: (P, V) raw-pixel distance between the observation and
    the reprojection, NaN where the view did not observe the point; n_views: (P,) views used;
    positive_depth: (P,) True when the point is in front of every view that observed it.
    """

    points_world: np.ndarray
    reproj_err_px: np.ndarray
    n_views: np.ndarray
    positive_depth: np.ndarray


def dlt_normalized(P_views: np.ndarray, xy_views: np.ndarray) -> np.ndarray:
    """Homogeneous DLT. P_views: (V, 3, 4) world -> normalised camera; xy_views: (V, P, 2)
    undistorted normalised coordinates, NaN = not observed. Returns (P, 3) world points [m],
    NaN where fewer than two views observed the point.
    """
    P_views = np.asarray(P_views, dtype=np.float64)
    xy = np.asarray(xy_views, dtype=np.float64)
    n = xy.shape[1]
    seen = np.isfinite(xy).all(axis=-1)  # (V, P)
    xy0 = np.where(seen[..., None], xy, 0.0)
    rows_x = xy0[..., 0:1] * P_views[:, None, 2, :] - P_views[:, None, 0, :]  # (V, P, 4)
    rows_y = xy0[..., 1:2] * P_views[:, None, 2, :] - P_views[:, None, 1, :]
    w = seen[..., None].astype(np.float64)
    out = np.full((n, 3), np.nan)
    ok = seen.sum(axis=0) >= 2
    # conditioning (and exact frame independence): solve in coordinates centred on the cameras
    # and scaled by their spread, X = s X' + c, i.e. with P' = P [[s I, c], [0, 1]]
    centers = np.stack([-P[:, :3].T @ P[:, 3] for P in P_views])
    c = centers.mean(axis=0)
    s = float(np.mean(np.linalg.norm(centers - c, axis=1))) or 1.0
    H = np.eye(4)
    H[:3, :3] *= s
    H[:3, 3] = c
    rows_x, rows_y = rows_x @ H, rows_y @ H
    A = np.moveaxis(np.concatenate([rows_x * w, rows_y * w], axis=0), 1, 0)  # (P, 2V, 4)
    if ok.any():
        # smallest right singular vector via the 4x4 normal matrix (fast for many points)
        M = np.einsum("pki,pkj->pij", A[ok], A[ok])
        _, vecs = np.linalg.eigh(M)
        X = vecs[..., :, 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            pts = X[:, :3] / X[:, 3:4]
        out[ok] = s * pts + c
    return out


def triangulate(cameras: list[CameraModel], uv_views: np.ndarray) -> Triangulation:
    """Triangulate P points from raw pixel observations.

    cameras: V calibrated views; uv_views: (V, P, 2) raw (distorted) pixels, NaN = not observed.
    """
    uv = np.asarray(uv_views, dtype=np.float64)
    V, n = uv.shape[:2]
    if V != len(cameras):
        raise ValueError(f"uv_views has {V} views, expected {len(cameras)} (one per camera)")
    xy = np.stack([cam.undistort_normalized(uv[v]) for v, cam in enumerate(cameras)])
    P = np.stack([cam.P_normalized for cam in cameras])
    X = dlt_normalized(P, xy)
    seen = np.isfinite(xy).all(axis=-1)
    finite = np.isfinite(X).all(axis=1)
    positive = np.ones(n, dtype=bool)
    err = np.full((n, V), np.nan)
    for v, cam in enumerate(cameras):
        z = cam.to_camera(np.where(finite[:, None], X, 0.0))[:, 2]
        positive &= ~(seen[v] & finite) | (z > 0)
        use = seen[v] & finite
        if use.any():
            proj = cam.project(X[use])
            err[use, v] = np.linalg.norm(proj - uv[v, use], axis=1)
    X = np.where((finite & positive)[:, None], X, np.nan)
    return Triangulation(points_world=X, reproj_err_px=err, n_views=seen.sum(axis=0), positive_depth=positive)
