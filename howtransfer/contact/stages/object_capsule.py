"""The object_capsule stage, pure (paper App. B.5–B.6): every grasp candidate's object bound
late (interactions.py), the best cross-view proposal pair tracked over the whole demo
(tracking.py), the rigid wrist coupling of displaced objects and the carried object's
arrival on the table (carry.py). No object bound is a result (``bound`` False), not an error."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from howtransfer.contact import pipeline as P
from howtransfer.contact.carry import WristPose, carried_object
from howtransfer.contact.config import ObjectCapsuleConfig, ObjectProposalsConfig
from howtransfer.contact.interactions import Interaction
from howtransfer.contact.proposals import Proposal, ViewModel
from howtransfer.contact.tracking import ViewTrack
from howtransfer.errors import ContactError
from howtransfer.geometry.camera import CameraModel

NO_OBJECT = "contact.no_object"  # no grasp candidate or proposal bound an object (a note, not a failure)


@dataclass(frozen=True)
class ObjectCapsuleInputs:
    """fps [Hz]; cams (translations [m]); joints_world_m (T, 21, 3) [m] (NaN unknown);
    frames_small: per view the T RGB frames at ``proposal_config.scale``; table plane
    n·x = h (table_normal_world as calibrated, table_height_m [m]); hand_cues: closure κ
    (T,), wrist_speed_mps (T,), active_ranges (inclusive frames); the smoothed wrist pose
    wrist_position_world_m (T, 3) [m] and wrist_quat_xyzw_world (T, 4) (R_world_wrist);
    proposals per view (object_proposals) and the proposal config they were made with;
    view_models: the background / table models of exactly these inputs when already built
    (pipeline.view_models, as object_proposals built them; None: built here)."""

    fps: float
    cams: dict[str, CameraModel]
    joints_world_m: np.ndarray
    frames_small: dict[str, Sequence[np.ndarray]]
    table_normal_world: np.ndarray
    table_height_m: float
    closure: np.ndarray
    wrist_speed_mps: np.ndarray
    active_ranges: tuple[tuple[int, int], ...]
    wrist_position_world_m: np.ndarray
    wrist_quat_xyzw_world: np.ndarray
    proposals: dict[str, list[Proposal]]
    proposal_config: ObjectProposalsConfig
    view_models: dict[str, ViewModel] | None = None


@dataclass(frozen=True)
class ObjectCapsuleResult:
    """``capsule``: the tracked object (None when nothing is bound; ``no_object_reason`` says
    why); ``interactions``: every grasp candidate (also when nothing is bound, for diagnosis);
    per frame (T,): interaction_delta δ_int in [0, 1], coupled (bool), carried_rise_m [m] (NaN
    when nothing is carried) and placed (bool) — None when nothing is bound."""

    capsule: P.Capsule | None
    interactions: tuple[Interaction, ...]
    no_object_reason: str
    interaction_delta: np.ndarray | None
    coupled: np.ndarray | None
    carried_rise_m: np.ndarray | None
    placed: np.ndarray | None

    @property
    def bound(self) -> bool:
        return self.capsule is not None


@dataclass(frozen=True)
class ObjectTrack:
    """The bound object as the object_capsule artifact keeps it, over T frames: tracks per view (masks at
    ``mask_scale``), centroid_world_m (T, 3) [m], ray_gap_m (T,) [m], radius_m (T,) [m] (NaN
    unknown), ref_area_px per view [full-res px²], coupled (T,) bool and interaction_delta (T,),
    carried_rise_m (T,) [m] (NaN when not carried), placed (T,) bool."""

    tracks: dict[str, ViewTrack]
    mask_scale: float
    ref_area_px: dict[str, float]
    centroid_world_m: np.ndarray
    ray_gap_m: np.ndarray
    radius_m: np.ndarray
    interaction_delta: np.ndarray
    coupled: np.ndarray
    carried_rise_m: np.ndarray
    placed: np.ndarray


def run(inputs: ObjectCapsuleInputs, cfg: ObjectCapsuleConfig) -> ObjectCapsuleResult:
    pcfg = inputs.proposal_config
    normal, height = inputs.table_normal_world, inputs.table_height_m
    m = P.scene_models(inputs.frames_small, inputs.cams, inputs.joints_world_m, normal, height, pcfg, inputs.view_models)
    wp = WristPose(inputs.wrist_position_world_m, inputs.wrist_quat_xyzw_world, normal)
    cap = None
    try:
        cap = P.object_capsule(
            frames_small=inputs.frames_small, actors=m.actors, vms=m.view_models, proposals=inputs.proposals,
            cams=inputs.cams, joints_world=inputs.joints_world_m, active_ranges=list(inputs.active_ranges),
            table_normal=normal, table_height=height, pcfg=pcfg, cfg=cfg, kappa=inputs.closure, fps=inputs.fps,
            wrist_speed=inputs.wrist_speed_mps, keypoints_px=m.keypoints_px, wrist_pose=wp)
        d_int, coupled = P.interaction_support(cap.interactions, len(inputs.joints_world_m), cfg)
        P.require_object_evidence(cap, coupled, normal, height, cfg)
    except ContactError as exc:
        if exc.code != NO_OBJECT:
            raise
        # nothing to bind (a hand that waves, hovers, closes in the air): the grasp candidates
        # that bound nothing stay in the result for diagnosis
        return ObjectCapsuleResult(None, cap.interactions if cap is not None else (), exc.reason, None, None, None, None)
    rise, placed = carried_object(cap.interactions, wp, inputs.fps, cfg)
    return ObjectCapsuleResult(cap, cap.interactions, "", d_int, coupled, rise, placed)
