"""The object_proposals stage, pure (paper App. B.4): class-agnostic mask proposals of every
view, seeded inside the hand-active ranges (howtransfer.contact.proposals)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from howtransfer.contact import pipeline as P
from howtransfer.contact.config import ObjectProposalsConfig
from howtransfer.contact.proposals import Proposal, ViewModel
from howtransfer.geometry.camera import CameraModel


@dataclass(frozen=True)
class ObjectProposalsInputs:
    """cams: calibrated views (translations [m]); joints_world_m (T, 21, 3) [m] (NaN unknown);
    frames_small: per view the T RGB frames at the proposal scale ``cfg.scale`` (only the
    background frames, proposals.background_indices, and the seed frames,
    proposals.seed_frames, are read: the others may be None);
    table_normal_world (3,) unit and table_height_m: the plane n·x = h, world [m];
    active_ranges: hand-active intervals (inclusive frames, hand_cues);
    view_models: the background / table models of exactly these inputs when already built
    (pipeline.view_models; None: built here)."""

    cams: dict[str, CameraModel]
    joints_world_m: np.ndarray
    frames_small: dict[str, Sequence[np.ndarray | None]]
    table_normal_world: np.ndarray
    table_height_m: float
    active_ranges: tuple[tuple[int, int], ...]
    view_models: dict[str, ViewModel] | None = None


@dataclass(frozen=True)
class ObjectProposalsResult:
    """Per view its proposals in index order (masks at the proposal scale); the view models
    they were proposed in (pipeline.view_models: object_capsule builds the same ones)."""

    proposals: dict[str, list[Proposal]]
    view_models: dict[str, ViewModel] | None = None


def run(inputs: ObjectProposalsInputs, cfg: ObjectProposalsConfig) -> ObjectProposalsResult:
    m = P.scene_models(inputs.frames_small, inputs.cams, inputs.joints_world_m, inputs.table_normal_world,
                       inputs.table_height_m, cfg, inputs.view_models)
    return ObjectProposalsResult(P.object_proposals(inputs.frames_small, m.actors, m.keypoints_px, m.view_models,
                                                    list(inputs.active_ranges), cfg), m.view_models)
