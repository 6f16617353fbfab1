"""Parallel-jaw grasp hypotheses from the 3D hand keypoints (offline default backend, design).

The paper retargets with HOGraspFlow (a learned SE(3) flow model); without its weights the
default reads the demonstrated grasp from the hand itself. Each thumb–finger pair (index,
middle) at each frame of the onset window gives one hypothesis, world frame [m]:

- position: the midpoint of the two fingertips (where the jaws close);
- jaw (closing) axis y: thumb tip → finger tip;
- approach axis z: wrist → grasp point, orthogonalised to y (the gripper comes in as the
  hand did);
- x = y × z (right-handed gripper frame, as a MuJoCo/ROS parallel-jaw tool frame).

A pinch and a wider grasp give different hypotheses; :mod:`howtransfer.grasp.cluster`
turns them into modes.
"""

from __future__ import annotations

import numpy as np

from howtransfer.geometry import se3
from howtransfer.geometry.so3 import quat_from_matrix

WRIST, THUMB_TIP, INDEX_TIP, MIDDLE_TIP = 0, 4, 8, 12  # MediaPipe / MANO 21-joint order
PAIRS = ((THUMB_TIP, INDEX_TIP), (THUMB_TIP, MIDDLE_TIP))


def gripper_frame(wrist: np.ndarray, tip_a: np.ndarray, tip_b: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(position (3,) [m], rotation (3, 3) world ← gripper) of a parallel-jaw grasp between two
    fingertips, or None when the points are degenerate."""
    y = tip_b - tip_a
    p = 0.5 * (tip_a + tip_b)
    z = p - wrist
    if np.linalg.norm(y) < 1e-6 or not np.isfinite(np.r_[y, z]).all():
        return None
    y = y / np.linalg.norm(y)
    z = z - (z @ y) * y
    if np.linalg.norm(z) < 1e-6:
        return None
    z = z / np.linalg.norm(z)
    return p, np.stack([np.cross(y, z), y, z], axis=1)


def keypoint_hypotheses(joints_world: np.ndarray, frames: range) -> tuple[np.ndarray, np.ndarray]:
    """Hypotheses (positions (N, 3) [m], quaternions (N, 4) xyzw) from joints_world
    (T, 21, 3) [m] (NaN where unknown) at the given frames; frames without the needed
    joints give none."""
    ps, qs = [], []
    for t in frames:
        if not 0 <= t < len(joints_world):
            continue
        j = joints_world[t]
        for a, b in PAIRS:
            g = gripper_frame(j[WRIST], j[a], j[b])
            if g is not None:
                ps.append(g[0])
                qs.append(quat_from_matrix(g[1]))
    return np.array(ps, float).reshape(-1, 3), np.array(qs, float).reshape(-1, 4)


def onset_hypotheses(joints_world: np.ndarray, T_world_wrist: np.ndarray, onset: int, window: int, search: int,
                     min_frames: int = 4) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Hypotheses expressed at the onset frame: those of frames onset … onset + window, each
    moved by the wrist's motion to the onset (g ← T_w(onset) T_w(t)⁻¹ g: the grasp is
    wrist-relative). When fewer than ``min_frames`` of them have the hand, the nearest frames
    with a hand within ± ``search`` of the onset are added (the hand is often lost as it
    closes on an object). Returns (positions (N, 3) [m], quaternions (N, 4) xyzw, frames used)."""
    T = len(joints_world)
    if not (0 <= onset < T) or not np.isfinite(T_world_wrist[onset]).all():
        return np.zeros((0, 3)), np.zeros((0, 4)), []
    hyp: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def usable(t: int) -> bool:  # the wrist pose and a hypothesis at t (computed once per frame)
        if not (0 <= t < T and np.isfinite(T_world_wrist[t]).all()):
            return False
        if t not in hyp:
            hyp[t] = keypoint_hypotheses(joints_world, range(t, t + 1))
        return len(hyp[t][0]) > 0

    used = [t for t in range(onset, min(T, onset + window + 1)) if usable(t)]
    if len(used) < min_frames:
        near = sorted((t for t in range(onset - search, onset + search + 1) if t not in used), key=lambda t: (abs(t - onset), t))
        for t in near:
            if len(used) >= min_frames:
                break
            if usable(t):
                used.append(t)
    if not used:
        return np.zeros((0, 3)), np.zeros((0, 4)), []
    used.sort()
    ps, qs = [], []
    for t in used:
        p, q = hyp[t]
        g = T_world_wrist[onset] @ se3.inverse(T_world_wrist[t]) @ se3.from_pos_quat(p, q)
        gp, gq = se3.to_pos_quat(g)
        ps.append(gp)
        qs.append(gq)
    return np.concatenate(ps), np.concatenate(qs), used
