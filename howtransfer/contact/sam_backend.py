"""SAM 2 / SAM 3 proposal backend adapter (DESIGN §5): local checkpoint only, lazy import.

Produces the same :class:`howtransfer.contact.proposals.Proposal` records as the classical
backend: the predictor is prompted with the hand-approach box of each seed frame (a box
around the hand, enlarged by ``approach_roi_rel``), its multimask outputs become proposals,
and masks overlapping the actor hull are suppressed as in the classical path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from howtransfer.contact.config import ObjectProposalsConfig
from howtransfer.errors import BackendUnavailableError


def check_available(cfg: ObjectProposalsConfig) -> None:
    """Raise BackendUnavailableError naming what to install or supply."""
    if not cfg.sam_checkpoint or not Path(cfg.sam_checkpoint).is_file():
        raise BackendUnavailableError(
            "backend.unavailable",
            f"object_proposals.backend=sam needs a local SAM 2/3 checkpoint: set object_proposals.sam_checkpoint "
            f"to the .pt file (got {cfg.sam_checkpoint!r}) and object_proposals.sam_config; nothing is downloaded")
    try:
        import sam2  # noqa: F401
    except ImportError as exc:
        raise BackendUnavailableError(
            "backend.unavailable",
            "object_proposals.backend=sam needs the 'sam2' package (pip install 'git+https://github.com/facebookresearch/sam2') "
            "beside torch; it is not in the locked environment") from exc


def load_predictor(cfg: ObjectProposalsConfig):
    """SAM2ImagePredictor from the local checkpoint (after :func:`check_available`)."""
    check_available(cfg)
    from sam2.build_sam import build_sam2
    from sam2.sam2_image_predictor import SAM2ImagePredictor

    model = build_sam2(cfg.sam_config, cfg.sam_checkpoint, device=cfg.sam_device)
    return SAM2ImagePredictor(model)


def masks_for_box(predictor, rgb: np.ndarray, box_xyxy: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """(mask (H, W) bool, predicted IoU) candidates for one prompt box on one image."""
    predictor.set_image(rgb)
    masks, scores, _ = predictor.predict(box=np.asarray(box_xyxy, dtype=np.float32)[None], multimask_output=True)
    return [(m.astype(bool), float(s)) for m, s in zip(masks, scores)]
