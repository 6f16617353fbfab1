"""Threshold baseline (paper §4.1, Table 1): contact whenever the thumb and index tips
are closed, i.e. their 3D distance is below ``threshold_ratio`` × palm length.
"""

from __future__ import annotations

import numpy as np

from howtransfer.contact.config import ContactsConfig
from howtransfer.contact.cues import INDEX_TIP, MIDDLE_MCP, THUMB_TIP, WRIST, smooth
from howtransfer.contact.decode import Interval, frames, mask_to_intervals


def thumb_index_ratio(joints_3d: np.ndarray) -> np.ndarray:
    """(T, 21, 3) world joints [m] -> (T,) thumb–index tip distance / palm length (NaN invalid)."""
    j = np.asarray(joints_3d, dtype=np.float64)
    tip = np.linalg.norm(j[:, THUMB_TIP] - j[:, INDEX_TIP], axis=1)
    palm = np.linalg.norm(j[:, MIDDLE_MCP] - j[:, WRIST], axis=1)
    palm_ref = np.nanmedian(palm) if np.isfinite(palm).any() else np.nan
    return tip / palm_ref


def threshold_contacts(joints_3d: np.ndarray, fps: float, cfg: ContactsConfig) -> tuple[list[Interval], np.ndarray]:
    """Baseline contacts and its per-frame score (1 − smoothed ratio / threshold, clipped)."""
    ratio = thumb_index_ratio(joints_3d)
    if not np.isfinite(ratio).any():
        return [], np.zeros(len(ratio))
    r = smooth(ratio, frames(cfg.threshold_window_s, fps))
    closed = np.isfinite(r) & (r < cfg.threshold_ratio)
    spans = [iv for iv in mask_to_intervals(closed) if iv[1] - iv[0] + 1 >= frames(cfg.threshold_min_s, fps)]
    return spans, np.clip(1.0 - r / (2 * cfg.threshold_ratio), 0.0, 1.0)
