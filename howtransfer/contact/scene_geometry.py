"""The scene_geometry stage as one pure function (DESIGN §2, paper App. B.6): the capsule's
per-frame object track and the bound grasp candidates in, δ_t, the object / clearance clouds
one cloud per bound object and its object model (the box fitted to its two-view visual hull,
:mod:`howtransfer.contact.hull`) out. ``tasks/scene_geometry.py`` loads the inputs and writes
the table; the method lives in :mod:`howtransfer.contact.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.contact import geometry as geo
from howtransfer.contact import hull as H
from howtransfer.contact import pipeline as P
from howtransfer.contact.config import SceneGeometryConfig
from howtransfer.geometry.camera import CameraModel


@dataclass(frozen=True)
class BoundCandidate:
    """A grasp candidate of the object capsule: its grasp frame t_g, the object it bound at rest
    (centroid world [m], NaN when unknown; radius [m] of the disc of its mask area) and why it
    bound none ("" when it did)."""

    grasp_frame: int
    centroid_world_m: np.ndarray
    radius_m: float
    reason: str


@dataclass(frozen=True)
class SceneGeometryInputs:
    """Everything scene_geometry reads, per frame t = 0 … T−1 of the demo.

    centroid_world_m (T, 3), ray_gap_m (T,), radius_m (T,): the capsule's triangulated object
    track (NaN unknown); interaction_delta (T,): δ_int of the grasp candidates;
    wrist_position_world_m (T, 3) smoothed wrist (NaN unknown); fps_hz; the table plane
    n·x = table_height_m with unit normal table_normal_world (3,); the bound candidates, their
    masks at rest (object_masks, by grasp frame) and the calibrated views (cameras, world [m])."""

    centroid_world_m: np.ndarray
    ray_gap_m: np.ndarray
    radius_m: np.ndarray
    interaction_delta: np.ndarray
    wrist_position_world_m: np.ndarray
    fps_hz: float
    table_normal_world: np.ndarray
    table_height_m: float
    candidates: tuple[BoundCandidate, ...]
    object_masks: tuple[H.ObjectMasks, ...] = ()
    cameras: dict[str, CameraModel] | None = None


@dataclass(frozen=True)
class SceneGeometryResult:
    """δ_t and the clouds of the whole-demo track (``geometry``) and one cloud per bound
    grasp candidate at its rest place (``bound``, grasp-frame order of the candidates) and,
    per bound cloud with masks whose hull is not empty, its box (``models``, same order)."""

    geometry: geo.ObjectGeometry
    bound: tuple[geo.BoundObjectCloud, ...]
    models: tuple[H.BoxModel, ...] = ()


def run(inputs: SceneGeometryInputs, cfg: SceneGeometryConfig) -> SceneGeometryResult:
    """The scene_geometry stage on the triangulated capsule (module docstring)."""
    g = P.scene_geometry(inputs.centroid_world_m, inputs.ray_gap_m, inputs.radius_m, inputs.wrist_position_world_m,
                         inputs.fps_hz, list(inputs.table_normal_world), inputs.table_height_m, cfg,
                         interaction_delta=inputs.interaction_delta)
    bound = geo.bound_object_clouds(list(inputs.candidates), cfg)
    masks = {m.grasp_frame: m for m in inputs.object_masks}
    models = []
    for b in bound:
        if b.grasp_frame in masks and inputs.cameras:
            box = H.fit_box(masks[b.grasp_frame], inputs.cameras, b.centroid_m, inputs.table_normal_world,
                            inputs.table_height_m, cfg.hull_params())
            if box is not None:
                models.append(box)
    return SceneGeometryResult(g, tuple(bound), tuple(models))
