"""Grasp-stage parameters (paper §3.3, App. C) with their source."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from howtransfer.grasp.cluster import EPS_R_RAD, EPS_T_M, MIN_CLUSTER


class GraspsConfig(BaseModel):
    """Parallel-jaw grasp hypotheses at each contact onset, their modes and propagation."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    backend: Literal["keypoints", "template"] = "keypoints"  # design: offline default from the 3D hand keypoints (HOGraspFlow needs weights we do not have); template = the paper §4.2 baseline
    window_s: float = Field(0.2, gt=0)  # design: hypotheses from every frame of onset … onset + this (the hand settles on the object)
    search_s: float = Field(0.5, ge=0)  # design: with fewer than four hand frames in the window, the nearest ones within ± this of the onset
    eps_t_m: float = Field(EPS_T_M, gt=0)  # paper App. C: ε_t
    eps_r_rad: float = Field(EPS_R_RAD, gt=0)  # paper App. C: ε_r
    min_cluster: int = Field(MIN_CLUSTER, ge=1)  # paper App. C: minimum cluster size
    max_modes: int = Field(3, ge=1)  # design: representative grasps kept per segment (largest support first)
