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


PALM_JOINTS = (0, 5, 9, 13, 17)  # wrist and the four finger MCPs: rigid in a hand


def palm_template(joints: np.ndarray, R_world_wrist: np.ndarray, ok: np.ndarray, min_frames: int = 5) -> np.ndarray | None:
    """Median palm shape (5, 3) in the wrist frame [m] over frames where all palm joints exist.

    joints: (T, 21, 3) world [m]; R_world_wrist: (T, 3, 3) per-frame palm frames; ok: (T,) bool.
    Returns None with fewer than ``min_frames`` usable frames. Row 0 (the wrist) is the origin.
    """
    p = np.asarray(joints, dtype=np.float64)[:, list(PALM_JOINTS)]
    use = np.asarray(ok, dtype=bool) & np.isfinite(p).all(axis=(1, 2))
    if use.sum() < min_frames:
        return None
    local = np.einsum("tji,tkj->tki", R_world_wrist[use], p[use] - p[use, :1])  # R^T (p - p0)
    return np.median(local, axis=0)


def _kabsch(obs: np.ndarray, tpl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with R tpl + t ~ obs for one frame; obs, tpl: (N, 3), N >= 3."""
    co, ct = obs.mean(axis=0), tpl.mean(axis=0)
    U, _, Vt = np.linalg.svd((tpl - ct).T @ (obs - co))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, co - R @ ct


def fit_palm(joints: np.ndarray, template: np.ndarray, min_joints: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rigid (Kabsch) fit of the palm template to each frame's triangulated palm joints.

    joints: (T, 21, 3) world [m]; template: (5, 3) from :func:`palm_template`; min_joints: a
    frame with the wrist and at least this many of the five palm joints is fitted on those
    (default 5: all of them).
    Returns (R_world_wrist (T, 3, 3), wrist position (T, 3) [m], ok (T,)); frames with fewer
    palm joints give NaN and ok=False. Averaging five joints lowers the noise of the root joint
    and of the three-point palm frame.
    """
    p = np.asarray(joints, dtype=np.float64)[:, list(PALM_JOINTS)]
    have = np.isfinite(p).all(axis=2)  # (T, 5)
    ok = have.all(axis=1)
    T = len(p)
    R = np.full((T, 3, 3), np.nan)
    t = np.full((T, 3), np.nan)
    if ok.any():
        obs = p[ok]
        c_obs = obs.mean(axis=1)
        c_tpl = template.mean(axis=0)
        H = np.einsum("ki,tkj->tij", template - c_tpl, obs - c_obs[:, None])  # sum tpl^T obs
        U, _, Vt = np.linalg.svd(H)
        d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
        D = np.zeros((len(obs), 3, 3))
        D[:, 0, 0] = D[:, 1, 1] = 1.0
        D[:, 2, 2] = d
        Rk = np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)
        R[ok] = Rk
        t[ok] = c_obs - np.einsum("tij,j->ti", Rk, c_tpl)
    partial = ~ok & have[:, 0] & (have.sum(axis=1) >= max(3, min_joints))
    for f in np.flatnonzero(partial):
        R[f], t[f] = _kabsch(p[f, have[f]], np.asarray(template, dtype=np.float64)[have[f]])
    return R, t, ok | partial
