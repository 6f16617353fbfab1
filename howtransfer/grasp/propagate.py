"""Propagation of a grasp along the wrist trajectory inside one contact segment (paper §3.3,
"Trajectory Propagation and Smoothing"): after contact the gripper is rigidly coupled to the
wrist, so

    g_t = T_w(t) · T_w(s_k)⁻¹ · g⁰,   t ∈ [s_k, e_k],

with T_w the smoothed wrist pose (world ← wrist, 4x4, [m]) and g⁰ the grasp at the onset s_k
(world ← gripper).
"""

from __future__ import annotations

import numpy as np

from howtransfer.geometry import se3


def propagate_grasp(T_world_wrist: np.ndarray, onset: int, release: int, T_world_grasp_onset: np.ndarray) -> np.ndarray:
    """(release − onset + 1, 4, 4) gripper poses world ← gripper for frames onset…release
    (inclusive) from the wrist poses T_world_wrist (T, 4, 4) and the onset grasp T_world_grasp_onset (4, 4)."""
    T_world_wrist = np.asarray(T_world_wrist, dtype=np.float64)
    if not 0 <= onset <= release < len(T_world_wrist):
        raise ValueError(f"segment [{onset}, {release}] outside the {len(T_world_wrist)}-frame wrist trajectory")
    if not np.isfinite(T_world_wrist[onset : release + 1]).all():
        raise ValueError(f"wrist pose missing inside the segment [{onset}, {release}]")
    T_wrist_grasp = se3.inverse(T_world_wrist[onset]) @ np.asarray(T_world_grasp_onset, dtype=np.float64)  # constant in the segment
    return T_world_wrist[onset : release + 1] @ T_wrist_grasp
