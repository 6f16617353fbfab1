"""The trajectories stage, pure (paper §3.3, App. D): per contact segment and grasp mode, the
propagated gripper trajectory (``base``), its contact-aware LTE refinement (``refined``) and
collision-checked augmentations of the refined one (``augmented``).

Frames: every pose is T_world_tcp, the parallel-jaw TCP (DESIGN §6: origin between the pads,
+y closing, +z approach) in the world frame [m]; orientations are the propagated ones,
renormalised (LTE edits positions only).

Refinement: for each mode, the object cloud points between the jaws at the onset give the
contact centre on the closing axis, δ = c − x; δ̄ is their mean over the segment's modes
(App. D); LTE moves the onset by δ̄ and keeps the end. The extent of those points along the
closing axis is the object's width at the grasp (the episodes' gripper opening).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from howtransfer.geometry.so3 import quat_normalize, quat_to_matrix
from howtransfer.traj import lte
from howtransfer.traj.config import TrajectoriesConfig

BASE, REFINED, AUGMENTED = "base", "refined", "augmented"
NO_GRASP = "traj.no_grasp"  # the grasps stage gave this segment no mode (no hand, or a wrist gap)
NO_OBJECT_CLOUD = "traj.no_object_cloud"  # no object point between the jaws of any mode: base kept
TOO_SHORT = "traj.too_short"  # fewer than 5 frames: nothing to augment (LTE needs a centre)


@dataclass(frozen=True)
class GraspTrack:
    """One grasp mode of a segment: frames (n,) and T_world_tcp as position_m (n, 3) [m] and
    quat_xyzw (n, 4), as the grasps stage propagated it along the wrist."""

    mode: int
    support: int
    frames: np.ndarray
    position_m: np.ndarray
    quat_xyzw: np.ndarray


@dataclass(frozen=True)
class SegmentGrasps:
    """A contact segment [onset, release] (frames, inclusive) and its grasp modes."""

    segment: int
    onset: int
    release: int
    modes: tuple[GraspTrack, ...]


@dataclass(frozen=True)
class TrajectoriesInputs:
    """object_cloud_m (N, 3) and clearance_cloud_m (M, 3): scene_geometry's clouds, world [m]."""

    segments: tuple[SegmentGrasps, ...]
    object_cloud_m: np.ndarray
    clearance_cloud_m: np.ndarray


@dataclass(frozen=True)
class Candidate:
    """One trajectory of a (segment, mode): variant 0 is base, 1 refined, 2… augmented."""

    segment: int
    mode: int
    variant: int
    kind: str
    frames: np.ndarray
    position_m: np.ndarray
    quat_xyzw: np.ndarray
    object_width_m: float  # object extent along the closing axis at the onset [m]; NaN when unknown


@dataclass(frozen=True)
class SegmentReport:
    """What happened to one segment: δ̄ [m] (None when not refined), the reason code when
    something was left out, and every augmentation draw's clearance count and verdict."""

    segment: int
    onset: int
    release: int
    modes: int
    delta_bar_m: tuple[float, float, float] | None
    reason: str
    clearance_counts: tuple[int, ...] = ()
    accepted: tuple[bool, ...] = ()

    def to_json(self) -> dict:
        return {"segment": self.segment, "onset": self.onset, "release": self.release, "modes": self.modes,
                "delta_bar_m": None if self.delta_bar_m is None else list(self.delta_bar_m), "reason": self.reason,
                "augmentations_accepted": int(sum(self.accepted)),
                "augmentations_rejected": int(len(self.accepted) - sum(self.accepted)),
                "clearance_counts": list(self.clearance_counts), "accepted": list(self.accepted)}


@dataclass(frozen=True)
class TrajectoriesResult:
    candidates: tuple[Candidate, ...]
    segments: tuple[SegmentReport, ...] = field(default_factory=tuple)


def _onset_span(g: GraspTrack, cloud: np.ndarray, cfg: TrajectoriesConfig) -> tuple[float, float, int] | None:
    """The cloud's extent on mode g's closing axis (+y of the TCP) at the onset."""
    if len(cloud) == 0:
        return None
    y = quat_to_matrix(g.quat_xyzw[0])[:, 1]
    span = lte.jaw_span(cloud, g.position_m[0], y, cfg.jaw_radial_m, cfg.jaw_half_opening_m)
    return span if span is not None and span[2] >= cfg.min_cloud_points else None


def run_segment(seg: SegmentGrasps, inputs: TrajectoriesInputs, cfg: TrajectoriesConfig
                ) -> tuple[list[Candidate], SegmentReport]:
    """Base, refined and augmented candidates of one segment, and its report."""
    if not seg.modes:
        return [], SegmentReport(seg.segment, seg.onset, seg.release, 0, None, NO_GRASP)
    spans = [_onset_span(g, inputs.object_cloud_m, cfg) for g in seg.modes]
    deltas = []
    for g, sp in zip(seg.modes, spans):
        if sp is not None:
            y = quat_to_matrix(g.quat_xyzw[0])[:, 1]
            deltas.append(0.5 * (sp[0] + sp[1]) * y)
    delta_bar = np.mean(deltas, axis=0) if deltas and cfg.refine else None
    reason = "" if deltas else NO_OBJECT_CLOUD
    out: list[Candidate] = []
    counts: list[int] = []
    accepted: list[bool] = []
    for g, sp in zip(seg.modes, spans):
        quat = quat_normalize(g.quat_xyzw)
        width = float(sp[1] - sp[0]) if sp is not None else float("nan")
        out.append(Candidate(seg.segment, g.mode, 0, BASE, g.frames, g.position_m, quat, width))
        X = g.position_m
        if delta_bar is not None:
            X = lte.refine(g.position_m, delta_bar, cfg.lambda_c, cfg.lambda_e, cfg.lambda_p)
            out.append(Candidate(seg.segment, g.mode, 1, REFINED, g.frames, X, quat, width))
        if not cfg.augment:
            continue
        if len(X) < 5:
            reason = reason or TOO_SHORT
            continue
        rng = np.random.default_rng([cfg.seed, seg.segment, g.mode])  # same input, same variants
        augs = lte.augmentations(X, rng, inputs.clearance_cloud_m, cfg.aug_tries, cfg.aug_keep, cfg.lambda_c, cfg.lambda_p,
                                 cfg.aug_r_min, cfg.aug_r_max, cfg.clearance_radius_m, cfg.clearance_max_points)
        for a in augs:
            counts.append(a.clearance_count)
            accepted.append(a.accepted)
        for i, a in enumerate(x for x in augs if x.accepted):
            out.append(Candidate(seg.segment, g.mode, 2 + i, AUGMENTED, g.frames, a.positions_m, quat, width))
    db = None if delta_bar is None else tuple(float(v) for v in delta_bar)
    return out, SegmentReport(seg.segment, seg.onset, seg.release, len(seg.modes), db, reason, tuple(counts), tuple(accepted))


def run(inputs: TrajectoriesInputs, config: TrajectoriesConfig) -> TrajectoriesResult:
    """Candidates of every segment; a segment without grasps or cloud gets a reason, the
    others go on."""
    cands: list[Candidate] = []
    reports: list[SegmentReport] = []
    for seg in inputs.segments:
        c, r = run_segment(seg, inputs, config)
        cands += c
        reports.append(r)
    return TrajectoriesResult(tuple(cands), tuple(reports))
