"""Wrist orientation: the palm frame of CORPUS_FORMAT.md, and MANO per-view fusion (paper App. A).

Wrist frame (CORPUS_FORMAT.md, annotations ``wrist``): origin at keypoint 0;
+z = normalize((p5 - p0) x (p17 - p0)) for a right hand (the palm normal, out of the palm),
negated for a left hand; +x = the direction p0 -> p9 made orthogonal to z; +y = z x x.
"""

from __future__ import annotations

import numpy as np

from howtransfer.geometry import so3

_EPS = 1e-9


def palm_frame(joints: np.ndarray, handedness: str) -> tuple[np.ndarray, np.ndarray]:
    """(..., 21, 3) keypoints [m] in any frame A -> (R_A_wrist (..., 3, 3), ok (...,) bool).

    Rows with non-finite or degenerate (collinear) keypoints 0, 5, 9, 17 give NaN and ok=False.
    """
    if handedness not in ("right", "left"):
        raise ValueError(f"handedness must be 'right' or 'left', got {handedness!r}")
    j = np.asarray(joints, dtype=np.float64)
    p0, p5, p9, p17 = j[..., 0, :], j[..., 5, :], j[..., 9, :], j[..., 17, :]
    z = np.cross(p5 - p0, p17 - p0)
    if handedness == "left":
        z = -z
    x = p9 - p0
    zn = np.linalg.norm(z, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = z / zn
        x = x - np.sum(x * z, axis=-1, keepdims=True) * z
        xn = np.linalg.norm(x, axis=-1, keepdims=True)
        x = x / xn
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=-1)
    ok = np.isfinite(R).all(axis=(-1, -2)) & (zn[..., 0] > _EPS) & (xn[..., 0] > _EPS)
    return np.where(ok[..., None, None], R, np.nan), ok


def fuse_view_orientations(R_world_camera: np.ndarray, quat_camera_wrist: np.ndarray) -> np.ndarray:
    """Per-view wrist orientations -> one world orientation per frame (paper Eq. set_avg).

    R_world_camera: (V, 3, 3); quat_camera_wrist: (V, T, 4) quat_xyzw, NaN where a view has none.
    Returns (T, 4) quat_xyzw of R_world_wrist: the sign-aligned normalised mean over the views.
    """
    q_wc = so3.quat_from_matrix(np.asarray(R_world_camera, dtype=np.float64))  # (V, 4)
    q = np.asarray(quat_camera_wrist, dtype=np.float64)
    ok = np.isfinite(q).all(axis=-1)
    q_world = so3.quat_multiply(q_wc[:, None, :], np.where(ok[..., None], q, [0.0, 0.0, 0.0, 1.0]))
    q_world = np.where(ok[..., None], q_world, np.nan)
    return so3.quat_mean_normalized(q_world)
