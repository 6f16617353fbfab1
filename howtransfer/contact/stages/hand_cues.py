"""The hand_cues stage, pure (paper App. B.1): closure κ, visibility ν, wrist speed and the
hand-active ranges of the initial temporal pass (howtransfer.contact.cues)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.contact.config import HandCuesConfig
from howtransfer.contact.cues import HandCues, articulation_for_closure, compute_hand_cues

HandCuesResult = HandCues  # per-frame cues (T,) and the active ranges (inclusive frames)


@dataclass(frozen=True)
class HandCuesInputs:
    """fps [Hz]; valid (T,) bool (every joint known); joints_world_m (T, 21, 3) [m] (NaN where
    unknown, short gaps completed); articulation (T, D) [rad] (or the signed "tips" measure,
    D = 1); wrist_position_world_m (T, 3) [m]."""

    fps: float
    valid: np.ndarray
    joints_world_m: np.ndarray
    articulation: np.ndarray
    wrist_position_world_m: np.ndarray


def run(inputs: HandCuesInputs, cfg: HandCuesConfig) -> HandCuesResult:
    art = articulation_for_closure(inputs.articulation, inputs.joints_world_m, inputs.valid, inputs.fps, cfg)
    return compute_hand_cues(inputs.valid, art, inputs.wrist_position_world_m, inputs.fps, cfg)
