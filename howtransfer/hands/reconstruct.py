"""Stereo hand reconstruction: triangulated joints -> raw wrist poses -> completed, smoothed track.

Steps (paper App. A):

1. DLT-triangulate every keypoint from all views that saw the active hand (undistorted normalised
   coordinates); per view and frame, the median keypoint reprojection error [px] is recorded.
2. A view whose median error exceeds ``gross_reproj_px`` in a frame counts as missing there (with
   two views a gross frame cannot say which view is wrong, so both drop); the remaining views are
   triangulated again. A single keypoint whose error exceeds ``gross_keypoint_px`` in any view,
   and points behind a camera, are dropped.
3. A frame is *measured* when the wrist, keypoints 5, 9, 17 and at least ``min_keypoints`` joints
   are triangulated. A robust temporal gate (running median over ``outlier_window`` measured
   frames) drops frames whose wrist jumps more than ``outlier_gate_m`` (at 30 fps; x 30 / fps for
   slower videos, whose hand moves further between frames) (e.g. a wrong detection
   along the epipolar line, which triangulates without reprojection error but at a wrong depth).
4. Wrist pose (``root_joint``, the paper): position = triangulated root joint; orientation =
   the 3D palm frame (wrist.py), or with per-view MANO orientations the sign-aligned normalised
   quaternion mean of the views.
   Default ``wrist_estimate="palm_fit"``: a rigid fit of the demo's median palm shape (wrist and
   the four MCPs) to each frame gives both, with less noise.
5. Completion by lerp/slerp inside [first, last measured]; then IEKF-RTS on SE(3) with
   Q = q I6, R = r I6 and the ``motion_model`` (default constant snap; iekf_rts.py; optionally a
   separate translational R), anchored at the first and last valid poses.

Fusion by what is seen (issue 14; ``single_view``): a frame that only one view sees (the other
has no detection) is measured by that view's metric hand (mono.py: PnP of the detector's 3D hand
keypoints, its pose refined on the demo's rigid palm measured in stereo, ``mono_pose="palm"``, or
the detector's hand rescaled to the stereo frames; the view's 2D keypoints smoothed in time over
+-``mono_keypoint_smooth_s`` first), its joints taken into the world; its wrist pose then
comes from steps 4-5 like a stereo frame's, with its own measurement noise in the IEKF (depth
``mono_noise_depth`` along the camera ray, ``mono_noise_lateral`` across). Per frame ``source``
says ``stereo``, ``mono:<view>`` or ``interpolated`` (None outside the valid range). Only when no
view sees the hand is it ``hands.none_detected``; one view alone without metric 3D keypoints
(a precomputed file without ``keypoints_3d_hand``) is ``hands.view_missing``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from howtransfer.errors import HandsError
from howtransfer.geometry import se3, so3
from howtransfer.geometry.camera import CameraModel
from howtransfer.geometry.completion import complete
from howtransfer.geometry.iekf_rts import iekf_rts
from howtransfer.geometry.triangulation import triangulate
from howtransfer.hands import mono
from howtransfer.hands.articulation import flexion_angles, mano_local_pose
from howtransfer.hands.config import WristTrackConfig
from howtransfer.hands.types import N_KEYPOINTS, ViewHands
from howtransfer.hands.wrist import PALM_JOINTS, fit_palm, fuse_view_orientations, palm_frame, palm_template

_PALM_JOINTS = (0, 5, 9, 17)


@dataclass(frozen=True)
class WristTrack:
    """Per-frame wrist trajectory of the active hand (T frames), world frame, metres.

    valid: (T,) inside [first, last measured]; interpolated: (T,) valid but filled by lerp/slerp;
    measured = valid & ~interpolated. pos_raw / quat_xyzw_raw: (T, 3) / (T, 4) the completed
    per-frame poses before smoothing (NaN outside the valid range); pos / quat_xyzw: smoothed;
    joints_3d: (T, 21, 3) triangulated keypoints (NaN where not triangulated); articulation:
    (T, D) closure-cue vector (``articulation_kind`` "mano" D=45 or "flexion" D=15);
    reproj_err_px: {view: (T,) median keypoint reprojection error, NaN where not used};
    view_used: {view: (T,) the view contributed to the frame}; handedness: "right"/"left";
    source: (T,) object "stereo" / "mono:<view>" / "interpolated" / None (outside the valid
    range); mono_reproj_err_px: (T,) median reprojection error of the PnP solve in single-view
    frames [px] (NaN elsewhere); mono_scale: {view: the clip's median scale of its PnP hand};
    mono_metric: what made single-view frames metric ("palm_template": the stereo palm's PnP,
    "detector_hand": the detector's hand model rescaled to the stereo frames).
    """

    frame: np.ndarray
    valid: np.ndarray
    interpolated: np.ndarray
    pos_raw: np.ndarray
    quat_xyzw_raw: np.ndarray
    pos: np.ndarray
    quat_xyzw: np.ndarray
    joints_3d: np.ndarray
    articulation: np.ndarray
    articulation_kind: str
    reproj_err_px: dict[str, np.ndarray]
    view_used: dict[str, np.ndarray]
    handedness: str
    orientation_source: str
    motion_model: str  # the smoother's motion model actually used (see _smooth)
    source: np.ndarray | None = None
    mono_reproj_err_px: np.ndarray | None = None
    mono_scale: dict[str, float] | None = None
    mono_metric: str | None = None  # "palm_template" | "detector_hand" | None (no single-view step)

    @property
    def measured(self) -> np.ndarray:
        return self.valid & ~self.interpolated


def _check_inputs(views: Mapping[str, ViewHands], cameras: Mapping[str, CameraModel],
                  single_view: bool = False) -> list[str]:
    names = list(views)
    missing = [v for v in names if v not in cameras]
    if missing:
        raise HandsError("hands.no_calibration", f"no calibration for view(s) {missing}; have {sorted(cameras)}")
    lengths = {v: views[v].n_frames for v in names}
    if len(set(lengths.values())) > 1:
        raise HandsError("hands.frame_count_mismatch", f"views have different frame counts: {lengths}")
    if not any(views[v].detected.any() for v in names):
        raise HandsError("hands.none_detected", f"no hand detected in any frame of view(s) {names}")
    empty = [v for v in names if not views[v].detected.any()]
    seen = [v for v in names if v not in empty]
    metric = [v for v in seen if np.isfinite(views[v].hand_3d()[views[v].detected]).all(axis=(1, 2)).any()]
    if len(seen) < 2 and not (single_view and metric):
        why = ("wrist_track.single_view is off" if not single_view else
               f"and view(s) {seen} give no metric 3D hand keypoints (keypoints_3d_hand) for a single-view estimate")
        raise HandsError(
            "hands.view_missing",
            f"view(s) {empty} have no hand detection at all; stereo triangulation needs two views "
            f"(detections only in {seen}), {why}",
        )
    return names


def _keypoint_gate(uv: np.ndarray, gate_px: float, gate_frac: float) -> np.ndarray:
    """(T, 1, 1) per frame: max(gate_px, gate_frac x the hand's size [px]: the larger side of its
    keypoints' box, in the view where it is largest) for uv (V, T, 21, 2). The residual of a
    triangulated point is shared between the views, so one gate serves all of them."""
    finite = np.isfinite(uv)  # no nan-reductions: their all-NaN warnings are not thread-safe to silence
    span = np.where(finite, uv, -np.inf).max(axis=2) - np.where(finite, uv, np.inf).min(axis=2)  # (V, T, 2)
    size = span.max(axis=(0, -1))  # (T,), -inf where no view has the hand
    gate = np.fmax(gate_px, gate_frac * size)
    return np.where(np.isfinite(gate), gate, gate_px)[:, None, None]


def _triangulate_frames(cams, uv, T, keypoint_gate_px, keypoint_gate_frac=0.0):
    """uv: (V, T, 21, 2) -> joints (T, 21, 3), per-view median error (V, T); a keypoint with a
    reprojection error above the keypoint gate (:func:`_keypoint_gate`) in any view is dropped (NaN)."""
    tri = triangulate(cams, uv.reshape(len(cams), T * N_KEYPOINTS, 2))
    joints = tri.points_world.reshape(T, N_KEYPOINTS, 3)
    err = tri.reproj_err_px.reshape(T, N_KEYPOINTS, len(cams))
    with np.errstate(invalid="ignore"):
        bad = (err > _keypoint_gate(uv, keypoint_gate_px, keypoint_gate_frac)).any(axis=-1)
    joints[bad] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames (no detection)
        med = np.nanmedian(err, axis=1).T  # (V, T)
    return joints, med


def _temporal_gate(pos: np.ndarray, measured: np.ndarray, window: int, gate_m: float | np.ndarray) -> np.ndarray:
    """Drop measured frames whose position is > gate_m (a number or (T,) per frame) from the
    median of its measured neighbours."""
    gate = np.broadcast_to(np.asarray(gate_m, dtype=np.float64), measured.shape)
    idx = np.flatnonzero(measured)
    keep = measured.copy()
    if len(idx) < 3:
        return keep
    half = window // 2
    P = pos[idx]
    for n, t in enumerate(idx):
        lo, hi = max(0, n - half), min(len(idx), n + half + 1)
        med = np.median(P[lo:hi], axis=0)
        if np.linalg.norm(P[n] - med) > gate[t]:
            keep[t] = False
    return keep


def _depth_plausible(mono_joints: np.ndarray, joints: np.ndarray, stereo: np.ndarray, cam: CameraModel,
                     factor: float) -> np.ndarray:
    """(T,) single-view frames whose wrist depth in ``cam`` lies within [min / factor, max x factor]
    of the wrist depths of the stereo frames (all True without 5 stereo frames): collapsed 2D
    keypoints (a hand the detector sees only as a blob) put a rigid palm metres away."""
    z_st = cam.to_camera(joints[stereo, 0])[:, 2] if stereo.any() else np.zeros(0)
    z_st = z_st[np.isfinite(z_st)]
    if len(z_st) < 5:
        return np.ones(len(stereo), dtype=bool)
    z = np.full(len(stereo), np.nan)
    fin = np.isfinite(mono_joints[:, 0]).all(axis=1)
    z[fin] = cam.to_camera(mono_joints[fin, 0])[:, 2]
    with np.errstate(invalid="ignore"):
        return (z >= z_st.min() / factor) & (z <= z_st.max() * factor)


def _rotation_outliers(quat: np.ndarray, measured: np.ndarray, check: np.ndarray, window: int,
                       gate_rad: float) -> np.ndarray:
    """(T,) frames of ``check`` whose orientation is more than ``gate_rad`` from most of its
    measured neighbours (the median angle to the ``window`` nearest measured frames)."""
    idx = np.flatnonzero(measured)
    out = np.zeros(len(measured), dtype=bool)
    if len(idx) < 3:
        return out
    half = window // 2
    q = quat[idx]
    for n, t in enumerate(idx):
        if not check[t]:
            continue
        nb = np.r_[max(0, n - half):n, n + 1:min(len(idx), n + half + 1)]
        ang = so3.quat_angle(np.repeat(q[n:n + 1], len(nb), axis=0), q[nb])
        out[t] = bool(np.median(ang) > gate_rad)
    return out


def _per_frame_noise(R: np.ndarray, Z: np.ndarray, view_idx: np.ndarray, cams, config: WristTrackConfig,
                     r_t: float) -> np.ndarray:
    """(N, 6, 6) measurement noise in the body tangent: R where ``view_idx`` < 0 (stereo or
    interpolated), else the single-view R of that camera: ``mono_noise_depth`` along the ray from
    the camera to the wrist, ``mono_noise_lateral`` (default r_t) across it, rotated into the
    wrist frame (T = T_hat exp(n): the translational tangent is R_world_wrist^T dp)."""
    N = len(Z)
    out = np.repeat(R[None], N, axis=0)
    lat = r_t if config.mono_noise_lateral is None else config.mono_noise_lateral
    for k in np.flatnonzero(view_idx >= 0):
        ray = Z[k, :3, 3] - cams[view_idx[k]].center_world
        ray = ray / np.linalg.norm(ray)
        S = lat * np.eye(3) + (config.mono_noise_depth - lat) * np.outer(ray, ray)
        Rw = Z[k, :3, :3]
        out[k, :3, :3] = Rw.T @ S @ Rw
    return out


FALLBACK_MOTION_MODEL = "constant_acceleration"
GATE_FPS = 30.0  # the frame rate the temporal gates' distances are given for
RUNAWAY_M = 0.25  # a smoothed pose this far from its (completed) measurement: the smoother ran away


def _smooth(Z: np.ndarray, R: np.ndarray, dt: float, config: WristTrackConfig):
    """IEKF-RTS with the configured motion model; returns (result, model used).

    The jerk/snap models are numerically fragile: on a noisy sequence their covariance can lose
    definiteness and the filter diverges (seen on a 320x240 demo), or it runs away without a
    non-finite value (seen with a flipped single-view pose: metres off). Then the smoother is
    rerun with the constant-acceleration model, which is stable, and the artifact says so.
    """
    models = [config.motion_model]
    if config.motion_model != FALLBACK_MOTION_MODEL:
        models.append(FALLBACK_MOTION_MODEL)
    for i, model in enumerate(models):
        try:
            res = iekf_rts(Z, config.process_noise * np.eye(6), R, dt=dt, motion_model=model,
                           init_twist_var=config.init_twist_var, max_iterations=config.iekf_iterations,
                           innovation_gate=config.innovation_gate)
        except np.linalg.LinAlgError:
            if i + 1 == len(models):
                raise
            continue
        S = res.T_world_wrist_seq
        ok = np.isfinite(S).all() and np.linalg.norm(S[:, :3, 3] - Z[:, :3, 3], axis=1).max() <= RUNAWAY_M
        if ok or i + 1 == len(models):
            return res, model
    raise AssertionError("unreachable")


def short_gaps_dropped(alone: np.ndarray, stereo: np.ndarray, min_frames: int) -> np.ndarray:
    """``alone`` (T,) without its runs shorter than ``min_frames`` that lie between two stereo
    frames: a gap of a few frames inside the stereo track is completed better by lerp/slerp
    (App. A) than measured by one view's metric hand, whose depth comes from the hand's size."""
    out = alone.copy()
    T = len(alone)
    t = 0
    while t < T:
        if not alone[t]:
            t += 1
            continue
        e = t
        while e + 1 < T and alone[e + 1]:
            e += 1
        inside = stereo[:t].any() and stereo[e + 1:].any()
        if inside and e - t + 1 < min_frames:
            out[t : e + 1] = False
        t = e + 1
    return out


def reconstruct_wrist_track(
    views: Mapping[str, ViewHands],
    cameras: Mapping[str, CameraModel],
    fps: float,
    config: WristTrackConfig,
    handedness: str | None = None,
) -> WristTrack:
    """Fuse per-view active-hand detections into one smoothed wrist trajectory (module docstring).

    views: {view: ViewHands} of equal length T; cameras: {view: CameraModel}; fps: frame rate [Hz];
    handedness: the active hand's label, else the majority label of the detections.
    Raises HandsError ``hands.none_detected`` / ``hands.view_missing`` / ``hands.no_valid_frames``.
    """
    names = _check_inputs(views, cameras, config.single_view)
    cams = [cameras[v] for v in names]
    T = views[names[0]].n_frames
    if handedness is None:
        labels = [lab for v in names for lab in views[v].handedness if lab is not None]
        handedness = "left" if labels.count("left") > labels.count("right") else "right"

    uv = np.stack([np.where(views[v].detected[:, None, None], views[v].keypoints_2d, np.nan) for v in names])
    joints, med = _triangulate_frames(cams, uv, T, config.gross_keypoint_px, config.gross_keypoint_frac)
    gross = med > config.gross_reproj_px  # (V, T), False where NaN
    if gross.any():
        uv = np.where(gross[:, :, None, None], np.nan, uv)
        redo = gross.any(axis=0)
        j2, m2 = _triangulate_frames(cams, uv[:, redo], int(redo.sum()), config.gross_keypoint_px,
                                     config.gross_keypoint_frac)
        joints[redo], med[:, redo] = j2, m2
    used = np.isfinite(uv).all(axis=-1).any(axis=-1) & np.isfinite(med)  # (V, T)

    n_ok = np.isfinite(joints).all(axis=-1).sum(axis=-1)
    palm_ok = np.isfinite(joints[:, list(_PALM_JOINTS)]).all(axis=(-1, -2))
    if config.wrist_estimate == "palm_fit" and config.min_palm_joints < 5:  # the wrist and enough knuckles
        have = np.isfinite(joints[:, list(PALM_JOINTS)]).all(axis=-1)
        palm_ok = palm_ok | (have[:, 0] & (have.sum(axis=1) >= config.min_palm_joints))
    measured = palm_ok & (n_ok >= config.min_keypoints)
    stereo = measured.copy()

    mono_view_idx = np.full(T, -1)  # which view measures a single-view frame
    mono_err = np.full(T, np.nan)
    mono_scale: dict[str, float] = {}
    mono_metric = None
    if config.single_view:
        det = np.stack([views[v].detected for v in names])  # (V, T)
        alone = short_gaps_dropped(~stereo & (det.sum(axis=0) == 1), stereo,
                                   max(0, int(round(config.mono_min_gap_s * fps))))
        tpl = None
        if config.mono_pose == "palm" and alone.any():
            R_st, ok_st = palm_frame(joints, handedness)
            tpl = palm_template(joints, R_st, stereo & ok_st)
        mono_metric = "palm_template" if tpl is not None else "detector_hand"
        for i, v in enumerate(names):
            want = det[i] & (alone | (stereo if tpl is None else False))
            if not want.any() or not np.isfinite(views[v].hand_3d()[want]).all(axis=(1, 2)).any():
                continue
            vh = views[v]
            half = int(round(config.mono_keypoint_smooth_s * fps))
            if half >= 2:  # the 2D noise lowered before the non-linear single-view solve (config)
                vh = replace(vh, keypoints_2d=mono.smooth_keypoints(vh.keypoints_2d, vh.detected, half, frames=want,
                                                                  outlier_px=config.gross_keypoint_px))
            mv = mono.mono_view(cams[i], vh, max_reproj_px=config.gross_reproj_px, frames=want,
                                palm_template=tpl)
            take = alone & det[i] & mv.ok
            if not take.any():
                continue
            if tpl is not None:  # metric already: the template was measured in stereo
                scale, mono_scale[v] = np.ones(T), 1.0
            elif config.mono_scale_from_stereo:
                scale, mono_scale[v] = mono.scale_from_stereo(mv, cams[i], joints, stereo,
                                                              window=config.mono_scale_window,
                                                              tau=config.mono_scale_tau)
            else:
                scale, mono_scale[v] = np.ones(T), 1.0
            Jw = mono.joints_world(mv, cams[i], scale)
            take &= _depth_plausible(Jw, joints, stereo, cams[i], config.mono_depth_range)
            joints[take] = Jw[take]
            mono_view_idx[take] = i
            mono_err[take] = mv.reproj_err_px[take]
            used[:, take] = False
            used[i, take] = True
            med[:, take] = np.nan
        measured |= mono_view_idx >= 0

    R_palm, ok_palm = palm_frame(joints, handedness)
    wrist_pos = joints[:, 0].copy()
    if config.wrist_estimate == "palm_fit":
        base = measured & ok_palm
        if (stereo & ok_palm).sum() >= 5:  # the palm's shape from stereo frames where there are enough
            base = stereo & ok_palm
        template = palm_template(joints, R_palm, base)
        if template is not None:
            R_fit, t_fit, ok_fit = fit_palm(joints, template, config.min_palm_joints)
            R_palm[ok_fit], wrist_pos[ok_fit] = R_fit[ok_fit], t_fit[ok_fit]
            ok_palm = ok_palm | ok_fit
    quat = so3.quat_from_matrix(np.where(ok_palm[:, None, None], R_palm, np.eye(3)))
    quat[~ok_palm] = np.nan
    orient_source = "palm"
    q_cam = np.stack([views[v].wrist_quat_xyzw_camera for v in names])  # (V, T, 4)
    q_cam = np.where(used[..., None], q_cam, np.nan)
    if config.orientation != "palm" and np.isfinite(q_cam).all(axis=-1).any():
        fused = fuse_view_orientations(np.stack([c.T_world_camera[:3, :3] for c in cams]), q_cam)
        has = np.isfinite(fused).all(axis=-1)
        quat[has] = fused[has]
        ok_palm = ok_palm | has
        orient_source = "mano"
    elif config.orientation == "mano":
        raise HandsError("hands.no_mano", "orientation='mano' but no view gives MANO wrist orientations")
    measured &= ok_palm
    # the gates are for 30 fps: a hand moves further between the frames of a slower video
    slow = max(1.0, GATE_FPS / float(fps))
    gate = slow * np.where(mono_view_idx >= 0, config.mono_outlier_gate_m, config.outlier_gate_m)
    measured = _temporal_gate(wrist_pos, measured, config.outlier_window, gate)
    if (mono_view_idx >= 0).any():  # a single-view PnP can flip the hand: its orientation is gated too
        measured &= ~_rotation_outliers(quat, measured, mono_view_idx >= 0, config.outlier_window,
                                        config.mono_outlier_gate_rad)
    if not measured.any():
        raise HandsError("hands.no_valid_frames", "hand detected, but no frame triangulated consistently")

    comp = complete(wrist_pos, so3.quat_make_continuous(np.where(measured[:, None], quat, np.nan)), measured)
    pos_s = np.full((T, 3), np.nan)
    quat_s = np.full((T, 4), np.nan)
    rng = np.flatnonzero(comp.valid)
    Z = se3.from_pos_quat(comp.pos[rng], comp.quat_xyzw[rng])
    dt = 1.0 if config.noise_per == "frame" else 1.0 / float(fps)
    r_t = config.measurement_noise if config.measurement_noise_translation is None else config.measurement_noise_translation
    R = np.diag([r_t] * 3 + [config.measurement_noise] * 3)
    is_mono = (mono_view_idx >= 0) & measured
    if is_mono[rng].any():
        R = _per_frame_noise(R, Z, np.where(is_mono[rng], mono_view_idx[rng], -1), cams, config, r_t)
    res, model_used = _smooth(Z, R, dt, config)
    pos_s[rng], quat_s[rng] = se3.to_pos_quat(res.T_world_wrist_seq)

    mano = np.stack([views[v].mano_pose for v in names])
    has_mano = np.isfinite(mano).all(axis=-1).any()
    if config.articulation == "mano" and not has_mano:
        raise HandsError("hands.no_mano", "articulation='mano' but no view gives MANO pose")
    if has_mano and config.articulation != "flexion":
        art, kind = mano_local_pose(np.where(used[..., None], mano, np.nan)), "mano"
    else:
        art, kind = flexion_angles(joints), "flexion"
    art = np.where(measured[:, None], art, np.nan)

    source = np.full(T, None, dtype=object)
    source[comp.valid] = "interpolated"
    source[measured & stereo] = "stereo"
    for i, v in enumerate(names):
        source[is_mono & (mono_view_idx == i)] = f"mono:{v}"
    mono_err[~is_mono] = np.nan

    return WristTrack(
        frame=np.arange(T, dtype=np.int32), valid=comp.valid, interpolated=comp.interpolated,
        pos_raw=comp.pos, quat_xyzw_raw=so3.quat_make_continuous(comp.quat_xyzw),
        pos=pos_s, quat_xyzw=so3.quat_make_continuous(quat_s), joints_3d=joints,
        articulation=art, articulation_kind=kind,
        reproj_err_px={v: np.where(used[i], med[i], np.nan) for i, v in enumerate(names)},
        view_used={v: used[i] for i, v in enumerate(names)}, handedness=handedness,
        orientation_source=orient_source, motion_model=model_used, source=source,
        mono_reproj_err_px=mono_err, mono_scale=mono_scale, mono_metric=mono_metric,
    )
