"""A small simulated stereo hand scene for the hand tests and the benchmark (fixed seeds).

Not the corpus generator (flows/sample_corpus.py): just enough geometry to check the fusion. The
hand model follows the CORPUS_FORMAT wrist frame (fingers along +x, palm normal +z, a right hand
has its thumb and index finger at -y); two 640x480 cameras with RealSense-like K look at the
workspace from 0.4-1.3 m apart; the detector adds sigma = 2.5 px noise, drops 5 % of the frames
per view and shifts a few frames of one view grossly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.geometry import se3, so3
from howtransfer.geometry.camera import CameraModel
from howtransfer.hands.types import HandDetection

K_REALSENSE = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])
# finger base offsets in the wrist frame [m] (x forward, y across the palm) and bone lengths
_FINGERS = {
    "thumb": ((0.025, -0.025), (0.035, 0.032, 0.028)),
    "index": ((0.090, -0.022), (0.040, 0.025, 0.020)),
    "middle": ((0.095, 0.0), (0.045, 0.028, 0.022)),  # on +x: the wrist frame x axis
    "ring": ((0.088, 0.017), (0.040, 0.026, 0.021)),
    "little": ((0.080, 0.034), (0.032, 0.020, 0.018)),
}


def hand_keypoints(closure: float = 0.0, handedness: str = "right") -> np.ndarray:
    """(21, 3) keypoints in the wrist frame [m]; closure in [0, 1] curls the fingers toward +z."""
    pts = [np.zeros(3)]
    for name, ((bx, by), bones) in _FINGERS.items():
        if name == "thumb":
            base = np.array([bx, by, 0.0])
            pts.append(base)
            d = np.array([0.6, -0.8, 0.0])
            ang = 0.4 * closure
        else:
            pts.append(np.array([bx, by, 0.0]))
            d = np.array([1.0, 0.0, 0.0])
            ang = 1.2 * closure
        p = pts[-1]
        heading = np.arctan2(d[1], d[0])
        bend = 0.0
        for length in bones:
            bend += ang
            step = np.array([np.cos(bend) * np.cos(heading), np.cos(bend) * np.sin(heading), np.sin(bend)])
            p = p + length * step
            pts.append(p)
    k = np.array(pts)
    if handedness == "left":
        k[:, 1] *= -1
    return k


def stereo_cameras(baseline: float = 0.6, distance: float = 0.7, dist=(0.05, -0.1, 0.0, 0.0, 0.0)) -> list[CameraModel]:
    """Two cameras at +-baseline/2 along world x, at ``distance`` from the workspace centre (0, 0, 0),
    both looking at it, image 640x480."""
    cams = []
    for name, sx in (("left", -0.5), ("right", 0.5)):
        c = np.array([sx * baseline, -distance * 0.6, distance * 0.8])
        z = -c / np.linalg.norm(c)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        cams.append(CameraModel(name, K_REALSENSE, np.array(dist), se3.make(np.stack([x, y, z], 1), c), (640, 480)))
    return cams


@dataclass(frozen=True)
class Scene:
    T_world_wrist_seq: np.ndarray  # (T, 4, 4)
    keypoints_world: np.ndarray  # (T, 21, 3)
    closure: np.ndarray  # (T,)
    cameras: list


def trajectory(n_frames: int = 300, fps: float = 30.0, seed: int = 0, handedness: str = "right") -> Scene:
    """Smooth reach-grasp-move motion: sums of sines, 0.1-0.2 m amplitude, up to ~0.5 m/s."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / fps
    pos = np.zeros((n_frames, 3))
    rv = np.zeros((n_frames, 3))
    for _ in range(3):
        f = rng.uniform(0.1, 0.5, size=3)
        ph = rng.uniform(0, 2 * np.pi, size=3)
        pos += rng.uniform(0.03, 0.07, size=3) * np.sin(2 * np.pi * f * t[:, None] + ph)
        rv += rng.uniform(0.1, 0.3, size=3) * np.sin(2 * np.pi * rng.uniform(0.1, 0.4, 3) * t[:, None] + ph)
    R0 = so3.exp(np.array([np.pi * 0.9, 0.0, 0.0]))  # palm facing down-ish, toward the table
    R = R0 @ so3.exp(rv)
    T_seq = se3.make(R, pos + np.array([0.0, 0.0, 0.1]))
    closure = 0.5 + 0.5 * np.sin(2 * np.pi * 0.2 * t)
    kp = np.stack([hand_keypoints(c, handedness) for c in closure])
    kp_world = np.einsum("tij,tkj->tki", T_seq[:, :3, :3], kp) + T_seq[:, None, :3, 3]
    return Scene(T_seq, kp_world, closure, stereo_cameras())


def simulate_detections(scene: Scene, sigma_px: float = 2.5, dropout: float = 0.05, n_gross: int = 4,
                        seed: int = 1, handedness: str = "right", hand_3d_noise_m: float | None = None,
                        hand_3d_scale: float = 1.0) -> dict[str, list[HandDetection]]:
    """Per-view detections: Gaussian pixel noise, random dropout, ``n_gross`` frames per view with
    all keypoints shifted by 40-120 px. With ``hand_3d_noise_m``, each detection also carries
    metric hand-centred keypoints (the true hand in its wrist frame, times ``hand_3d_scale``,
    plus that Gaussian noise [m] per coordinate), as MediaPipe's world landmarks."""
    rng = np.random.default_rng(seed)
    rng3 = np.random.default_rng(seed + 1000)
    T_w = scene.T_world_wrist_seq
    local = np.einsum("tji,tkj->tki", T_w[:, :3, :3], scene.keypoints_world - T_w[:, None, :3, 3])
    out = {}
    T = len(scene.keypoints_world)
    for cam in scene.cameras:
        uv = cam.project(scene.keypoints_world.reshape(-1, 3)).reshape(T, 21, 2)
        uv = uv + rng.normal(0.0, sigma_px, uv.shape)
        gross = set(rng.choice(T, size=n_gross, replace=False).tolist()) if n_gross else set()
        dets = []
        for f in range(T):
            if rng.random() < dropout:
                continue
            k = uv[f].copy()
            if f in gross:
                ang = rng.uniform(0, 2 * np.pi)
                k += rng.uniform(40, 120) * np.array([np.cos(ang), np.sin(ang)])
            k3 = None
            if hand_3d_noise_m is not None:
                k3 = hand_3d_scale * local[f] + rng3.normal(0.0, hand_3d_noise_m, (21, 3))
            dets.append(HandDetection(frame=f, score=0.9, handedness=handedness, keypoints_2d=k, keypoints_3d_hand=k3))
        out[cam.name] = dets
    return out


def write_hands_parquet(detections: list[HandDetection], path) -> None:
    """Write one view's detections as a CORPUS_FORMAT ``hands_<view>.parquet`` (with the optional
    ``keypoints_3d_hand`` column when the detections carry metric 3D keypoints)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = {
        "frame": pa.array([x.frame for x in detections], pa.int32()),
        "score": pa.array([x.score for x in detections], pa.float32()),
        "handedness": pa.array([x.handedness for x in detections]),
        "keypoints_2d": pa.array([x.keypoints_2d.reshape(-1).tolist() for x in detections], pa.list_(pa.float32(), 42)),
    }
    if any(x.keypoints_3d_hand is not None for x in detections):
        cols["keypoints_3d_hand"] = pa.array(
            [None if x.keypoints_3d_hand is None else x.keypoints_3d_hand.reshape(-1).tolist() for x in detections],
            pa.list_(pa.float32(), 63))
    pq.write_table(pa.table(cols), path)
