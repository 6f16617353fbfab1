"""The evidence stage, pure (paper App. B.3, B.7, B.8): α, μ, ξ, the three branches and the
χ the contacts stage decodes (the ablation switches and the engaged gating applied here, so
the stored χ is the decoded one)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from howtransfer.contact import pipeline as P
from howtransfer.contact.config import EvidenceConfig
from howtransfer.contact.cues import HandCues
from howtransfer.contact.evidence import Evidence
from howtransfer.contact.stages.object_capsule import ObjectTrack
from howtransfer.geometry.camera import CameraModel

EvidenceResult = Evidence  # every field (T,); chi and f_hand as decoded (decoded_chi)


@dataclass(frozen=True)
class EvidenceInputs:
    """fps [Hz]; cams (translations [m]); joints_world_m (T, 21, 3) [m]; hand_cues; the
    bound object track; from scene_geometry per frame (T,): delta (δ, object displaced by the
    hand, in [0, 1]) and z_motion (3D object motion support in [0, 1])."""

    fps: float
    cams: dict[str, CameraModel]
    joints_world_m: np.ndarray
    hand_cues: HandCues
    object_track: ObjectTrack
    delta: np.ndarray
    z_motion: np.ndarray


def run(inputs: EvidenceInputs, cfg: EvidenceConfig) -> EvidenceResult:
    o = inputs.object_track
    ev = P.final_evidence(
        cues=inputs.hand_cues, tracks=o.tracks, ref_area_px=o.ref_area_px, mask_scale=o.mask_scale, cams=inputs.cams,
        joints_world=inputs.joints_world_m, centroid_world=o.centroid_world_m, radius=o.radius_m, ray_gap=o.ray_gap_m,
        delta=inputs.delta, object_motion=inputs.z_motion, fps=inputs.fps, cfg=cfg, coupled=o.coupled)
    f_hand, chi = P.decoded_chi(ev, inputs.fps, cfg)
    return dataclasses.replace(ev, f_hand=np.asarray(f_hand, float), chi=np.asarray(chi, float))
