"""Simulated per-view 2D hand detector (the rows of hands_<view>.parquet, CORPUS_FORMAT.md).

Ground-truth keypoints are projected through the view's calibration (with its distortion),
then: Gaussian pixel noise (larger on occluded keypoints), random frame dropouts, dropouts
when the hand is mostly out of view or occluded (a tracked hand is kept down to a lower visible
fraction than a new one needs, like MediaPipe's detect-then-track VIDEO mode), rare gross outliers, and a score that falls
with occlusion. Pixels are raw (distorted) image pixels, (0, 0) the centre of the top-left one.

Metric 3D hand keypoints (``keypoints_3d_hand``, as MediaPipe's world landmarks, issue 14): the
true keypoints in camera-aligned axes around the palm's centroid, scaled by a per-view hand-model
size error (log-normal, ``detector_scale_sd``) times a slow drift (AR(1) in log, sd
``detector_scale_drift``, correlation time ``detector_scale_tau_s``; MediaPipe's measured on the
handpose3d recording: sd 0.15, lag-10-frame autocorrelation 0.3-0.5), plus Gaussian noise
``detector_noise_3d_m`` per coordinate.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from howtransfer.geometry.camera import CameraModel
from howtransfer.synth.config import SynthConfig


@dataclass(frozen=True)
class Detections:
    """One view's detections: M rows; frame (M,) int32, score (M,) float32,
    keypoints_2d (M, 42) float32 [px], bbox (M, 4) float32 (x0, y0, x1, y1) [px];
    keypoints_3d_hand (M, 63) float32 metric hand-centred keypoints [m] or None."""

    frame: np.ndarray
    score: np.ndarray
    keypoints_2d: np.ndarray
    bbox: np.ndarray
    handedness: str = "right"
    keypoints_3d_hand: np.ndarray | None = None


def project_keypoints(cam: CameraModel, keypoints_world: np.ndarray) -> np.ndarray:
    """(T, 21, 3) world keypoints [m] -> (T, 21, 2) raw pixels [px], noise-free (NaN behind)."""
    T = len(keypoints_world)
    return cam.project(keypoints_world.reshape(-1, 3)).reshape(T, 21, 2)


def in_image(cam: CameraModel, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(..., 21) bool: pixel inside the image (with a margin [px])."""
    W, H = cam.image_size
    u, v = uv[..., 0], uv[..., 1]
    with np.errstate(invalid="ignore"):
        return (u >= -0.5 + margin) & (u <= W - 0.5 - margin) & (v >= -0.5 + margin) & (v <= H - 0.5 - margin)


def simulate(
    uv_clean: np.ndarray, visible: np.ndarray, cam: CameraModel, cfg: SynthConfig, rng: np.random.Generator
) -> Detections:
    """Detections of one view from clean projections (T, 21, 2) [px] and per-keypoint
    visibility (T, 21) bool (inside the image and not occluded)."""
    T = len(uv_clean)
    inside = in_image(cam, uv_clean)
    vis_frac = visible.sum(axis=1) / 21.0
    in_view = inside.sum(axis=1) >= cfg.min_in_image
    acquire = in_view & (vis_frac >= cfg.min_visible_fraction)
    track = in_view & (vis_frac >= min(cfg.min_tracked_fraction, cfg.min_visible_fraction))
    ok = rng.random(T) >= cfg.dropout
    # MediaPipe VIDEO mode: the palm detector must find the hand, then the landmark model tracks
    # it from frame to frame and keeps a partly occluded hand (e.g. behind the held object)
    keep = np.zeros(T, dtype=bool)
    for t in range(T):
        keep[t] = ok[t] and (acquire[t] or (t > 0 and keep[t - 1] and track[t]))
    sigma = np.where(visible, cfg.detector_noise_px, cfg.detector_noise_px * cfg.occluded_noise_factor)
    uv = uv_clean + rng.normal(0.0, 1.0, uv_clean.shape) * sigma[..., None]
    outlier = rng.random(T) < cfg.outlier_rate
    for t in np.nonzero(outlier)[0]:
        k = int(rng.integers(0, 21))
        ang = rng.uniform(0, 2 * np.pi)
        uv[t, k] += rng.uniform(*cfg.outlier_shift_px) * np.array([np.cos(ang), np.sin(ang)])
    score = np.clip(0.3 + 0.65 * vis_frac + rng.normal(0.0, 0.03, T), 0.0, 1.0)
    score[outlier] *= 0.9
    idx = np.nonzero(keep & np.isfinite(uv).all(axis=(1, 2)))[0]
    kp = uv[idx].astype(np.float32)
    W, H = cam.image_size
    pad = (
        0.08 * np.maximum(np.ptp(kp[..., 0], axis=1), np.ptp(kp[..., 1], axis=1)) if len(idx) else np.zeros(0)
    )
    lo = np.clip(kp.min(axis=1) - pad[:, None], 0, [W - 1, H - 1]) if len(idx) else np.zeros((0, 2))
    hi = np.clip(kp.max(axis=1) + pad[:, None], 0, [W - 1, H - 1]) if len(idx) else np.zeros((0, 2))
    return Detections(
        frame=idx.astype(np.int32),
        score=score[idx].astype(np.float32),
        keypoints_2d=kp.reshape(len(idx), 42),
        bbox=np.concatenate([lo, hi], axis=1).astype(np.float32),
    )


PALM = (0, 5, 9, 13, 17)


def hand_3d(det: Detections, cam: CameraModel, keypoints_world: np.ndarray, fps: float, cfg: SynthConfig,
            rng: np.random.Generator) -> Detections:
    """``det`` with ``keypoints_3d_hand`` (module docstring) from the true keypoints (T, 21, 3) [m]."""
    T = len(keypoints_world)
    R_cw = cam.T_camera_world[:3, :3]
    centred = keypoints_world - keypoints_world[:, list(PALM)].mean(axis=1, keepdims=True)
    local = centred @ R_cw.T  # camera-aligned axes, like MediaPipe's world landmarks
    a = float(np.exp(-1.0 / (max(cfg.detector_scale_tau_s, 1e-9) * fps)))
    drift = np.empty(T)
    x = rng.normal(0.0, cfg.detector_scale_drift)
    for t in range(T):
        drift[t] = x
        x = a * x + np.sqrt(1.0 - a * a) * rng.normal(0.0, cfg.detector_scale_drift)
    log_s = rng.normal(0.0, cfg.detector_scale_sd) + drift
    X = np.exp(log_s)[:, None, None] * local + rng.normal(0.0, cfg.detector_noise_3d_m, local.shape)
    return replace(det, keypoints_3d_hand=X[det.frame].reshape(len(det.frame), 63).astype(np.float32))
