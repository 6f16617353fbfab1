"""The contacts stage, pure (paper App. B.9): the stored χ decoded into contact segments,
verifier spans, backbone and phases; or the thumb–index threshold baseline (§4.1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.contact import pipeline as P
from howtransfer.contact.config import ContactsConfig
from howtransfer.contact.decode import Decoded
from howtransfer.contact.evidence import Evidence

ContactsResult = Decoded  # inclusive frame intervals


@dataclass(frozen=True)
class ContactsInputs:
    """fps [Hz]. ``method = "threshold"`` reads joints_world_m (T, 21, 3) [m] only; ``"ours"``
    reads the rest: evidence (its χ fused by the evidence stage, with its switches
    use_geometry / use_motion), wrist_speed_mps (T,) [m/s] (hand_cues), wrist_height_m (T,)
    [m] above the table, placed (T,) bool (object_capsule). Fields a method does not read are
    None."""

    fps: float
    joints_world_m: np.ndarray | None
    evidence: Evidence | None
    use_geometry: bool
    use_motion: bool
    wrist_speed_mps: np.ndarray | None
    wrist_height_m: np.ndarray | None
    placed: np.ndarray | None


def run(inputs: ContactsInputs, cfg: ContactsConfig) -> ContactsResult:
    if cfg.method == "threshold":
        return P.threshold_baseline(inputs.joints_world_m, inputs.fps, cfg)[0]
    return P.contacts(inputs.evidence, inputs.fps, cfg, use_geometry=inputs.use_geometry, use_motion=inputs.use_motion,
                      wrist_speed=inputs.wrist_speed_mps, wrist_height=inputs.wrist_height_m, placed=inputs.placed)
