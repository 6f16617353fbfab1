"""Hand detections exchanged between the backends, the active-hand choice and the fusion.

Keypoints follow the 21-joint order of CORPUS_FORMAT.md (0 wrist; 1-4 thumb CMC, MCP, IP, tip;
5-8 index MCP, PIP, DIP, tip; 9-12 middle; 13-16 ring; 17-20 little), in raw-image pixels with
(0, 0) the centre of the top-left pixel. Handedness is the person's hand ("right" / "left").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

N_KEYPOINTS = 21
MANO_POSE_DIM = 48
MANO_BETAS_DIM = 10


@dataclass(frozen=True)
class HandDetection:
    """One hand found in one frame of one view.

    keypoints_2d: (21, 2) raw pixels; bbox: (4,) x0, y0, x1, y1 [px] or None; mano_pose: (48,)
    MANO theta (global orient + 15 joints, axis-angle) in that camera, or None; mano_betas: (10,)
    or None; wrist_quat_xyzw_camera: (4,) orientation of the CORPUS_FORMAT wrist frame in the
    camera frame (R_camera_wrist), or None; keypoints_3d_hand: (21, 3) metric keypoints [m] in a
    hand-centred frame of the detector's choosing (MediaPipe's world landmarks, WiLoR's
    root-relative joints), or None: only the shape is used (a PnP solve against the 2D keypoints
    gives T_camera_hand, howtransfer/hands/mono.py).
    """

    frame: int
    score: float
    handedness: str
    keypoints_2d: np.ndarray
    bbox: np.ndarray | None = None
    mano_pose: np.ndarray | None = None
    mano_betas: np.ndarray | None = None
    wrist_quat_xyzw_camera: np.ndarray | None = None
    keypoints_3d_hand: np.ndarray | None = None
    # "full": found in the full frame, "roi": in a region of interest (roi.py), "gap": by the second
    # pass on missed frames (gapfill.py)
    source: str = "full"


def bbox_of(keypoints_2d: np.ndarray) -> np.ndarray:
    """(21, 2) pixels -> (4,) tight box x0, y0, x1, y1 [px]."""
    k = np.asarray(keypoints_2d, dtype=np.float64)
    return np.array([k[:, 0].min(), k[:, 1].min(), k[:, 0].max(), k[:, 1].max()])


@dataclass(frozen=True)
class ViewHands:
    """The active hand of one view, dense over the demo's T frames (NaN / False where absent).

    detected: (T,) bool; score: (T,); handedness: (T,) object array of "right"/"left"/None;
    keypoints_2d: (T, 21, 2) raw pixels; bbox: (T, 4) [px]; mano_pose: (T, 48);
    mano_betas: (T, 10); wrist_quat_xyzw_camera: (T, 4) R_camera_wrist; keypoints_3d_hand:
    (T, 21, 3) metric hand-centred keypoints [m] (None: the detector gives none).
    """

    view: str
    detected: np.ndarray
    score: np.ndarray
    handedness: np.ndarray
    keypoints_2d: np.ndarray
    bbox: np.ndarray
    mano_pose: np.ndarray
    mano_betas: np.ndarray
    wrist_quat_xyzw_camera: np.ndarray
    keypoints_3d_hand: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return len(self.detected)

    def hand_3d(self) -> np.ndarray:
        """(T, 21, 3) metric hand-centred keypoints [m], NaN where absent."""
        if self.keypoints_3d_hand is None:
            return np.full((self.n_frames, N_KEYPOINTS, 3), np.nan)
        return np.asarray(self.keypoints_3d_hand, dtype=np.float64).reshape(self.n_frames, N_KEYPOINTS, 3)

    @classmethod
    def from_detections(cls, view: str, n_frames: int, detections: Sequence[HandDetection]) -> ViewHands:
        """Dense arrays from at most one detection per frame (frames outside [0, n_frames) are an error)."""
        T = int(n_frames)
        detected = np.zeros(T, dtype=bool)
        score = np.full(T, np.nan)
        handed = np.full(T, None, dtype=object)
        kp = np.full((T, N_KEYPOINTS, 2), np.nan)
        bbox = np.full((T, 4), np.nan)
        pose = np.full((T, MANO_POSE_DIM), np.nan)
        betas = np.full((T, MANO_BETAS_DIM), np.nan)
        quat = np.full((T, 4), np.nan)
        k3 = np.full((T, N_KEYPOINTS, 3), np.nan)
        for d in detections:
            f = int(d.frame)
            if not 0 <= f < T:
                raise ValueError(f"view {view!r}: detection at frame {f} outside [0, {T})")
            if detected[f]:
                raise ValueError(f"view {view!r}: two detections at frame {f}; choose the active hand first")
            detected[f] = True
            score[f] = d.score
            handed[f] = d.handedness
            kp[f] = np.asarray(d.keypoints_2d, dtype=np.float64).reshape(N_KEYPOINTS, 2)
            bbox[f] = bbox_of(kp[f]) if d.bbox is None else np.asarray(d.bbox, dtype=np.float64)
            if d.mano_pose is not None:
                pose[f] = np.asarray(d.mano_pose, dtype=np.float64).reshape(MANO_POSE_DIM)
            if d.mano_betas is not None:
                betas[f] = np.asarray(d.mano_betas, dtype=np.float64).reshape(MANO_BETAS_DIM)
            if d.wrist_quat_xyzw_camera is not None:
                quat[f] = np.asarray(d.wrist_quat_xyzw_camera, dtype=np.float64).reshape(4)
            if d.keypoints_3d_hand is not None:
                k3[f] = np.asarray(d.keypoints_3d_hand, dtype=np.float64).reshape(N_KEYPOINTS, 3)
        return cls(view, detected, score, handed, kp, bbox, pose, betas, quat, k3)
