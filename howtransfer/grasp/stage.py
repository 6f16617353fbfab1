"""The grasps stage, pure (paper §3.3): per contact segment, parallel-jaw grasp modes at the
onset, propagated along the smoothed wrist trajectory over the segment.

Backends: ``keypoints`` (default) — hypotheses from the 3D hand keypoints over a window after
the onset, clustered into SE(3) modes (App. C); ``template`` — the baseline of paper §4.2
(GAT-Grasp / PointPolicy / R+X): one fixed thumb–index grasp at the onset (TCP at the
thumb–index midpoint, closing axis thumb → index, approach from the wrist), no modes.
Poses are T_world_grasp (DESIGN §6 TCP frame) [m], quat_xyzw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.contact.decode import frames
from howtransfer.geometry import se3
from howtransfer.geometry.so3 import quat_from_matrix
from howtransfer.grasp.cluster import GraspMode, grasp_modes, medoid_mode
from howtransfer.grasp.config import GraspsConfig
from howtransfer.grasp.hypotheses import INDEX_TIP, THUMB_TIP, WRIST, gripper_frame, onset_hypotheses
from howtransfer.grasp.propagate import propagate_grasp

NO_HAND = "grasp.no_hand"  # no hand keypoints near the onset: no hypothesis
NO_WRIST = "grasp.no_wrist"  # the wrist track has a gap inside the segment: nothing to propagate with


@dataclass(frozen=True)
class GraspsInputs:
    """fps [Hz]; segments (onset, release) frames inclusive, sorted; joints_world (T, 21, 3)
    [m] (NaN where unknown, short gaps completed); T_world_wrist_seq (T, 4, 4) smoothed [m]."""

    fps: float
    segments: tuple[tuple[int, int], ...]
    joints_world: np.ndarray
    T_world_wrist_seq: np.ndarray


@dataclass(frozen=True)
class SegmentGraspModes:
    """One segment's modes, each a propagated T_world_grasp sequence (e − s + 1, 4, 4)."""

    segment: int
    onset: int
    release: int
    modes: tuple[GraspMode, ...]
    T_world_grasp_seqs: tuple[np.ndarray, ...]
    hypotheses: int
    frames_used: tuple[int, ...]
    medoid: bool
    reason: str

    def to_json(self) -> dict:
        return {"segment": self.segment, "onset": self.onset, "release": self.release, "hypotheses": self.hypotheses,
                "frames": list(self.frames_used),
                "modes": [{"support": m.support, "position": m.position.tolist(), "quat_xyzw": m.quat_xyzw.tolist()}
                          for m in self.modes], "reason": self.reason, "medoid": self.medoid}


@dataclass(frozen=True)
class GraspsResult:
    backend: str
    segments: tuple[SegmentGraspModes, ...]


def _keypoint_modes(inputs: GraspsInputs, s: int, cfg: GraspsConfig) -> tuple[list[GraspMode], int, list[int], bool]:
    p, q, used = onset_hypotheses(inputs.joints_world, inputs.T_world_wrist_seq, s, frames(cfg.window_s, inputs.fps),
                                  frames(cfg.search_s, inputs.fps))
    modes = grasp_modes(p, q, cfg.eps_t_m, cfg.eps_r_rad, cfg.min_cluster)[: cfg.max_modes]
    if not modes and len(p):  # no dense cluster: the most central hypothesis stands for the segment
        return [medoid_mode(p, q, cfg.eps_t_m, cfg.eps_r_rad)], len(p), used, True
    return modes, len(p), used, False


def _template_mode(inputs: GraspsInputs, s: int, cfg: GraspsConfig) -> tuple[list[GraspMode], int, list[int], bool]:
    """The thumb–index grasp of the frame nearest the onset (within search_s) that has the hand
    and the wrist, moved to the onset with the wrist (the grasp is wrist-relative)."""
    J, T_world_wrist = inputs.joints_world, inputs.T_world_wrist_seq
    search = frames(cfg.search_s, inputs.fps)
    for t in sorted(range(s - search, s + search + 1), key=lambda t: (abs(t - s), t)):
        if not (0 <= t < len(J) and np.isfinite(T_world_wrist[t]).all() and np.isfinite(T_world_wrist[s]).all()):
            continue
        g = gripper_frame(J[t, WRIST], J[t, THUMB_TIP], J[t, INDEX_TIP])
        if g is None:
            continue
        T_world_grasp = T_world_wrist[s] @ se3.inverse(T_world_wrist[t]) @ se3.make(g[1], g[0])
        return [GraspMode(T_world_grasp[:3, 3].copy(), quat_from_matrix(T_world_grasp[:3, :3]), 1, np.array([0]))], 1, [t], False
    return [], 0, [], False


def run_segment(k: int, s: int, e: int, inputs: GraspsInputs, cfg: GraspsConfig) -> SegmentGraspModes:
    modes, n, used, medoid = (_template_mode if cfg.backend == "template" else _keypoint_modes)(inputs, s, cfg)
    reason = "" if modes else NO_HAND
    if not np.isfinite(inputs.T_world_wrist_seq[s : e + 1]).all():
        modes, reason = [], NO_WRIST
    seqs = tuple(propagate_grasp(inputs.T_world_wrist_seq, s, e, se3.from_pos_quat(m.position, m.quat_xyzw)) for m in modes)
    return SegmentGraspModes(k, s, e, tuple(modes), seqs, n, tuple(used), medoid, reason)


def run(inputs: GraspsInputs, config: GraspsConfig) -> GraspsResult:
    """Modes of every segment; a segment without hand or wrist gets a reason, the others go on."""
    return GraspsResult(config.backend, tuple(run_segment(k, s, e, inputs, config)
                                              for k, (s, e) in enumerate(sorted(inputs.segments))))


