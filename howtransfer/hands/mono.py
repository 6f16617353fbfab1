"""Per-view metric 3D hands: T_camera_hand from a view's 2D keypoints and the detector's metric
hand-centred 3D keypoints (the paper's per-view reconstruction; WiLoR gives it as MANO + camera
translation, MediaPipe as world landmarks).

The 3D keypoints ``X`` (21, 3) [m] give the hand's shape in metres in a frame of the detector's
choosing (MediaPipe: origin near the hand's centre); only the shape is used. A PnP solve against
the 2D keypoints (undistorted normalised coordinates, so any OpenCV distortion is handled;
cv2 SQPnP, then Levenberg-Marquardt refinement) gives ``T_camera_hand`` with
``J_camera = R X + t``: depth follows from the hand's apparent size. A detector hand model that
is s times too large puts the hand s times too far, so per view a ``scale`` measured on frames
both views see (triangulated distance / PnP distance from the camera, median) multiplies the
camera-frame joints: ``J_camera = scale (R X + t)``; the scale drifts on real video, so it is
tracked per frame (:func:`scale_from_stereo`). Better, where the demo has stereo frames: the
palm (wrist and four knuckles) is rigid, and its shape measured in stereo (wrist.palm_template)
has the right size, so the pose is refined by PnP of that template against the view's 2D palm
keypoints and the detector's hand placed on it (:func:`solve_palm_pose`); on the handpose3d
recording with 1 s single-view gaps this lowers the wrist error from 18-20 to 4.6-5.2 (median,
in the recording's calibration units, about 0.16 from the cameras) against the stereo track.

A solve is rejected (that frame of that view has no metric hand) when the input is degenerate
(fewer than ``min_points`` finite keypoints, a hand smaller than 1 cm), when OpenCV fails, when
a keypoint lands behind the camera, or when the median keypoint reprojection error exceeds
``max_reproj_px``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from howtransfer.geometry.camera import CameraModel
from howtransfer.hands.types import N_KEYPOINTS, ViewHands
from howtransfer.hands.wrist import PALM_JOINTS

MIN_HAND_SIZE_M = 0.01  # a metric hand model smaller than this is degenerate
SCALE_RANGE = (0.1, 10.0)  # a stereo-measured scale outside this is not trusted (-> 1): it also absorbs calibration units


@dataclass(frozen=True)
class MonoView:
    """One view's metric hand per frame (T frames).

    ok: (T,) a solve was accepted; T_camera_hand: (T, 4, 4) (NaN where not ok);
    joints_camera: (T, 21, 3) R X + t [m] in the camera frame, before ``scale``;
    reproj_err_px: (T,) median keypoint reprojection error of the solve [px] (NaN where not ok).
    """

    view: str
    ok: np.ndarray
    T_camera_hand: np.ndarray
    joints_camera: np.ndarray
    reproj_err_px: np.ndarray


def solve_hand_pose(cam: CameraModel, uv: np.ndarray, X_hand: np.ndarray, *, max_reproj_px: float = 20.0,
                    min_points: int = 8) -> tuple[np.ndarray | None, float]:
    """(T_camera_hand (4, 4) or None, median reprojection error [px]) of one detection.

    uv: (21, 2) raw pixels; X_hand: (21, 3) metric hand-centred keypoints [m]. Never raises.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    X = np.asarray(X_hand, dtype=np.float64).reshape(-1, 3)
    ok = np.isfinite(uv).all(axis=1) & np.isfinite(X).all(axis=1)
    if ok.sum() < max(4, min_points):
        return None, np.nan
    X, uv = X[ok], uv[ok]
    if np.ptp(X, axis=0).max() < MIN_HAND_SIZE_M:
        return None, np.nan
    try:
        xn = cam.undistort_normalized(uv)
        if not np.isfinite(xn).all():
            return None, np.nan
        obj = np.ascontiguousarray(X.reshape(-1, 1, 3))
        img = np.ascontiguousarray(xn.reshape(-1, 1, 2))
        I3 = np.eye(3)
        found, rvec, tvec = cv2.solvePnP(obj, img, I3, None, flags=cv2.SOLVEPNP_SQPNP)
        if not found:
            return None, np.nan
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, I3, None, rvec, tvec)
        R, _ = cv2.Rodrigues(rvec)
        t = tvec.reshape(3)
        if not (np.isfinite(R).all() and np.isfinite(t).all()):
            return None, np.nan
        Jc = X @ R.T + t
        if not (Jc[:, 2] > 1e-3).all():
            return None, np.nan
        proj, _ = cv2.projectPoints(obj, rvec, tvec, cam.K, cam.dist)
        err = float(np.median(np.linalg.norm(proj.reshape(-1, 2) - uv, axis=1)))
    except cv2.error:
        return None, np.nan
    if not np.isfinite(err) or err > max_reproj_px:
        return None, err
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T, err


def palm_size(palm: np.ndarray) -> float:
    """Mean distance [m] of the five palm joints (5, 3) from their centroid."""
    p = np.asarray(palm, dtype=np.float64)
    return float(np.linalg.norm(p - p.mean(axis=0), axis=1).mean())


def _rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1.0) / 2.0, -1.0, 1.0)))


def _similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) minimising |s R src + t - dst|^2 (Umeyama); src, dst: (N, 3)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - cs, dst - cd
    U, S, Vt = np.linalg.svd(b.T @ a)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    var = float((a * a).sum())
    s = float(np.trace(np.diag(S) @ D)) / var if var > 0 else 1.0
    return s, R, cd - s * R @ cs


def solve_palm_pose(cam: CameraModel, uv_palm: np.ndarray, template: np.ndarray, joints_camera_rough: np.ndarray,
                    *, max_reproj_px: float = 20.0, max_turn_rad: float = 1.0) -> tuple[np.ndarray | None, float]:
    """(T_camera_wrist (4, 4) or None, median reprojection error [px]) from the demo's rigid palm.

    uv_palm: (5, 2) raw pixels of keypoints 0, 5, 9, 13, 17; template: (5, 3) the same joints in
    the wrist frame [m], measured in stereo frames (wrist.palm_template); joints_camera_rough:
    (21, 3) the detector's PnP hand in the camera, whose palm (aligned up to scale) starts the
    Levenberg-Marquardt refinement and picks the side of the near-planar palm's two-fold
    ambiguity; a refined rotation more than ``max_turn_rad`` from it is rejected. The palm is
    rigid, so unlike the detector's hand model its size does not drift with the fingers' pose.
    """
    uv = np.asarray(uv_palm, dtype=np.float64).reshape(-1, 2)
    tpl = np.asarray(template, dtype=np.float64).reshape(-1, 3)
    rough = np.asarray(joints_camera_rough, dtype=np.float64)[list(PALM_JOINTS)]
    if not (np.isfinite(uv).all() and np.isfinite(tpl).all() and np.isfinite(rough).all()):
        return None, np.nan
    k, R0, _ = _similarity(tpl, rough)
    if not np.isfinite(k) or k <= 0:
        return None, np.nan
    t0 = rough.mean(axis=0) / k - R0 @ tpl.mean(axis=0)  # the rough palm's direction, the template's size
    try:
        xn = cam.undistort_normalized(uv)
        if not np.isfinite(xn).all():
            return None, np.nan
        obj = np.ascontiguousarray(tpl.reshape(-1, 1, 3))
        img = np.ascontiguousarray(xn.reshape(-1, 1, 2))
        rvec, _ = cv2.Rodrigues(R0)
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, np.eye(3), None, rvec.copy(), t0.reshape(3, 1).copy())
        R, _ = cv2.Rodrigues(rvec)
        t = tvec.reshape(3)
        if not (np.isfinite(R).all() and np.isfinite(t).all()) or not ((tpl @ R.T + t)[:, 2] > 1e-3).all():
            return None, np.nan
        proj, _ = cv2.projectPoints(obj, rvec, tvec, cam.K, cam.dist)
        err = float(np.median(np.linalg.norm(proj.reshape(-1, 2) - uv, axis=1)))
    except cv2.error:
        return None, np.nan
    if not np.isfinite(err) or err > max_reproj_px or _rotation_angle(R, R0) > max_turn_rad:
        return None, err
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T, err


def mono_view(cam: CameraModel, hands: ViewHands, *, max_reproj_px: float = 20.0, min_points: int = 8,
              frames: np.ndarray | None = None, palm_template: np.ndarray | None = None) -> MonoView:
    """Solve every detected frame of one view that has metric 3D keypoints (or only ``frames``, a
    (T,) bool mask).

    With ``palm_template`` ((5, 3) wrist-frame palm joints [m] from stereo frames) the pose is
    refined on the rigid palm (:func:`solve_palm_pose`) and the detector's hand is placed on it by
    a similarity transform of its palm: joints_camera are then metric in the calibration's units
    (no stereo scale needed) and ``T_camera_hand`` is T_camera_wrist of the template's frame.
    """
    T = hands.n_frames
    X = hands.hand_3d()
    todo = hands.detected & np.isfinite(X).all(axis=(1, 2))
    if frames is not None:
        todo &= np.asarray(frames, dtype=bool)
    ok = np.zeros(T, dtype=bool)
    Ts = np.full((T, 4, 4), np.nan)
    J = np.full((T, N_KEYPOINTS, 3), np.nan)
    err = np.full(T, np.nan)
    P = list(PALM_JOINTS)
    tpl_size = None if palm_template is None else palm_size(palm_template)
    for f in np.flatnonzero(todo):
        Xf = X[f]
        if tpl_size is not None:  # the detector's hand at the size of the demo's palm (a better start)
            Xf = Xf * (tpl_size / palm_size(Xf[P]))
        pose, e = solve_hand_pose(cam, hands.keypoints_2d[f], Xf, max_reproj_px=max_reproj_px,
                                  min_points=min_points)
        err[f] = e
        if pose is None:
            continue
        Jc = Xf @ pose[:3, :3].T + pose[:3, 3]
        if palm_template is not None:
            pose, e = solve_palm_pose(cam, hands.keypoints_2d[f][P], palm_template, Jc,
                                      max_reproj_px=max_reproj_px)
            err[f] = e
            if pose is None:
                continue
            s, R, t = _similarity(Xf[P], palm_template @ pose[:3, :3].T + pose[:3, 3])
            Jc = s * Xf @ R.T + t
        ok[f], Ts[f], J[f] = True, pose, Jc
    err[~ok] = np.nan
    return MonoView(hands.view, ok, Ts, J, err)


def _ratios(mono: MonoView, cam: CameraModel, joints_world: np.ndarray, use: np.ndarray) -> np.ndarray:
    """(T,) triangulated / PnP distance of the hand's centroid from the camera (NaN where not ``use``)."""
    out = np.full(len(use), np.nan)
    for f in np.flatnonzero(use):
        tri = cam.to_camera(joints_world[f])
        pnp = mono.joints_camera[f]
        both = np.isfinite(tri).all(axis=1) & np.isfinite(pnp).all(axis=1)
        if both.sum() >= 4:
            out[f] = np.linalg.norm(tri[both].mean(axis=0)) / np.linalg.norm(pnp[both].mean(axis=0))
    return out


def scale_from_stereo(mono: MonoView, cam: CameraModel, joints_world: np.ndarray, stereo: np.ndarray, *,
                      window: int = 15, tau: float = 30.0, min_frames: int = 5) -> tuple[np.ndarray, float]:
    """Per-frame scale of the view's metric hand, measured where both views see the hand.

    joints_world: (T, 21, 3) triangulated [m]; stereo: (T,) frames measured in stereo; window,
    tau [frames]. The ratio r_t (triangulated / PnP distance of the hand's centroid from the
    camera) is the detector's hand-size error times any scale error of the calibration; on real
    MediaPipe it drifts slowly (log-ratio sd 0.15 over a clip, lag-10 autocorrelation 0.3-0.5 on
    the handpose3d recording), so the scale of a frame is the running median of r over
    +-``window`` stereo frames, interpolated (in log) across single-view gaps, and relaxed towards
    the clip's median with ``exp(-d / tau)`` at d frames from the nearest stereo frame.
    Returns ((T,) scale, the clip's median); ones and 1.0 with fewer than ``min_frames``
    stereo frames or a median outside SCALE_RANGE.
    """
    T = len(stereo)
    use = np.asarray(stereo, dtype=bool) & mono.ok
    r = _ratios(mono, cam, np.asarray(joints_world, dtype=np.float64), use)
    idx = np.flatnonzero(np.isfinite(r) & (r > 0))
    if len(idx) < min_frames:
        return np.ones(T), 1.0
    lr = np.log(r[idx])
    g = float(np.median(lr))
    if not SCALE_RANGE[0] <= np.exp(g) <= SCALE_RANGE[1]:
        return np.ones(T), 1.0
    local = np.array([np.median(lr[max(0, i - window): i + window + 1]) for i in range(len(idx))])
    t = np.arange(T)
    inter = np.interp(t, idx, local)
    d = np.abs(t[:, None] - idx[None, :]).min(axis=1) if T * len(idx) <= 4_000_000 else np.minimum(
        np.abs(t - idx[np.clip(np.searchsorted(idx, t), 0, len(idx) - 1)]),
        np.abs(t - idx[np.clip(np.searchsorted(idx, t) - 1, 0, len(idx) - 1)]))
    w = np.exp(-d / float(tau))
    return np.exp(w * inter + (1.0 - w) * g), float(np.exp(g))


def _local_polynomial_weights(lo: int, hi: int, order: int) -> np.ndarray:
    """Weights w (hi - lo + 1,) with w @ y = the value at offset 0 of the least-squares polynomial of
    degree ``order`` through y at offsets lo..hi (Savitzky-Golay, shrunk near a run's ends)."""
    x = np.arange(lo, hi + 1, dtype=np.float64)
    V = np.vander(x, min(order, len(x) - 1) + 1, increasing=True)
    return np.linalg.pinv(V)[0]


def smooth_keypoints(uv: np.ndarray, detected: np.ndarray, half: int, order: int = 2,
                     frames: np.ndarray | None = None, outlier_px: float = 10.0) -> np.ndarray:
    """(T, 21, 2) keypoints [px], smoothed in time in ``frames`` ((T,) bool; default all): the
    least-squares polynomial of ``order`` over +-``half`` frames of the same run of consecutive
    detected frames, evaluated at the frame (Savitzky-Golay, shrunk at a run's ends).

    A gross frame (its keypoints' median distance from the running median over +-``half``
    frames exceeds ``outlier_px``: a detection that jumped) is neither smoothed nor used for its
    neighbours: it breaks the run, so one wrong frame cannot spread, and the later gates still see
    it. Frames not detected, or in runs too short for the polynomial, are returned unchanged."""
    uv = np.asarray(uv, dtype=np.float64)
    out = uv.copy()
    det = np.asarray(detected, dtype=bool) & np.isfinite(uv).all(axis=(1, 2))
    todo = det if frames is None else det & np.asarray(frames, dtype=bool)
    if half < 1 or not todo.any():
        return out
    T = len(uv)
    start, end = _runs(det)
    gross = np.zeros(T, dtype=bool)
    near = np.flatnonzero(det & (np.convolve(todo, np.ones(4 * half + 1), mode="same") > 0))
    for f in near:  # only frames that can enter a smoothed frame's window
        a, b = max(start[f], f - half), min(end[f], f + half)
        if b - a >= 2:
            med = np.median(uv[a: b + 1], axis=0)
            gross[f] = float(np.median(np.linalg.norm(uv[f] - med, axis=1))) > outlier_px
    start, end = _runs(det & ~gross)
    cache: dict[tuple[int, int], np.ndarray] = {}
    for f in np.flatnonzero(todo & ~gross):
        lo, hi = max(start[f], f - half) - f, min(end[f], f + half) - f
        if hi - lo < order + 1:  # too few frames to smooth with this polynomial
            continue
        w = cache.get((lo, hi))
        if w is None:
            w = cache[(lo, hi)] = _local_polynomial_weights(lo, hi, order)
        out[f] = np.tensordot(w, uv[f + lo: f + hi + 1], axes=1)
    return out


def _runs(on: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) (T,) int: the first and last frame of each frame's run of consecutive ``on``."""
    T = len(on)
    start = np.arange(T)
    end = np.arange(T)
    for t in range(1, T):
        if on[t] and on[t - 1]:
            start[t] = start[t - 1]
    for t in range(T - 2, -1, -1):
        if on[t] and on[t + 1]:
            end[t] = end[t + 1]
    return start, end


def joints_world(mono: MonoView, cam: CameraModel, scale: float | np.ndarray = 1.0) -> np.ndarray:
    """(T, 21, 3) the view's metric hand in the world [m]: T_world_camera (scale J_camera);
    scale: a number or (T,) per frame."""
    J = np.asarray(scale, dtype=np.float64).reshape(-1, 1, 1) * mono.joints_camera
    R, t = cam.T_world_camera[:3, :3], cam.T_world_camera[:3, 3]
    return J @ R.T + t
