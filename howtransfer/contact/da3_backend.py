"""Depth Anything 3 adapter for scene_geometry (DESIGN §5): local weights only, lazy import.

Keyframe depth D_t and confidence Γ_t per view; the geometry stage back-projects the masked,
confident pixels (``geometry.backproject``) exactly as for recorded depth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from howtransfer.contact.config import SceneGeometryConfig
from howtransfer.errors import BackendUnavailableError


def check_available(cfg: SceneGeometryConfig) -> None:
    """Raise BackendUnavailableError naming what to install or supply."""
    if not cfg.da3_checkpoint or not Path(cfg.da3_checkpoint).exists():
        raise BackendUnavailableError(
            "backend.unavailable",
            f"scene_geometry.backend=da3 needs local Depth Anything 3 weights: set scene_geometry.da3_checkpoint to the "
            f"model folder (got {cfg.da3_checkpoint!r}); nothing is downloaded")
    try:
        import depth_anything_3  # noqa: F401
    except ImportError as exc:
        raise BackendUnavailableError(
            "backend.unavailable",
            "scene_geometry.backend=da3 needs the 'depth_anything_3' package (github.com/ByteDance-Seed/Depth-Anything-3) "
            "beside torch; it is not in the locked environment") from exc


def load_model(cfg: SceneGeometryConfig):
    check_available(cfg)
    from depth_anything_3.api import DepthAnything3

    return DepthAnything3.from_pretrained(cfg.da3_checkpoint).to(cfg.da3_device)


def depth_and_confidence(model, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(depth (H, W) [m], confidence (H, W)) for one RGB image."""
    pred = model.inference([rgb])
    return np.asarray(pred.depth[0], dtype=np.float64), np.asarray(pred.conf[0], dtype=np.float64)
