"""Mask propagation of the bound object with DIS optical flow and re-association
(paper App. B.4: the chosen pair is tracked forward and backward).

Per view, from the seed frame: the previous mask is warped with the dense flow of a local
ROI (object ∪ hand box, padded; only inside hand-active ranges, where things move), then
re-associated with the per-frame object foreground (:func:`proposals.object_foreground`):
components overlapping the warped mask replace it, bounded by ``max_area_growth``.
Without a match the warped mask is kept ("propagated"), e.g. while the hand covers it.

Still frames (design, speed): where the ROI's image has not changed since the last
tracked frame (at most ``still_max_rel`` × mask area pixels differ by more than
``still_level`` gray levels), nothing in it moved, so the mask is kept and the flow is zero
without computing flow or foreground. Comparing with the last *tracked* frame, not the
previous one, means slow motion accumulates until it is seen.

Rigid occlusion model (``occlusion_model="rigid"``, design): the object is rigid, so what
the hand hides is not gone. The last fully visible mask (template) is moved by the median
flow of the visible object part (``hidden_motion``: a wholly hidden object stays, or moves
with the hand);
a partly hidden frame's mask is the visible part ∪ (moved template ∩ actor region), a
wholly hidden one is the moved template. Without it the mask shrinks to the visible
fragment under a grasp, which biases the centroid and weakens proximity.

The same flow gives the raw motion-coupling statistics of the frame (hand-side and
object-side median flow and the object-side support), stored with the capsule (η_t) so
that the evidence stage does not recompute flow.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from howtransfer.contact.config import ObjectCapsuleConfig, ObjectProposalsConfig
from howtransfer.contact.proposals import ViewModel, clean, object_foreground, to_lab

OBSERVED, PROPAGATED, LOST = "observed", "propagated", "lost"
MIN_FLOW_PIXELS = 4  # design: a median flow needs at least this many pixels (fewer is one noisy corner)
REF_AREA_KEEP, REF_AREA_RATE = 0.9, 0.1  # design: the reference area follows observed masks slowly (about 10 frames)


@dataclass(frozen=True)
class ViewTrack:
    """Per-frame track of one view (T entries each, arrays at proposal scale).

    masks: list of (h, w) bool; state: observed | propagated | lost;
    hand_flow, obj_flow: (T, 2) median flow [px/frame, full resolution] from t−1 to t
    (NaN where not computed); obj_support: (T,) fraction of visible object pixels moving
    with obj_flow; obj_visible: (T,) visible (non-actor) object area / reference area;
    actor_overlap: (T,) fraction of the mask inside the actor region.
    """

    view: str
    masks: list[np.ndarray]
    state: list[str]
    hand_flow: np.ndarray
    obj_flow: np.ndarray
    obj_support: np.ndarray
    obj_visible: np.ndarray
    actor_overlap: np.ndarray


def _dis():
    """A fresh DIS instance per flow computation: an instance's result depends on what it
    computed before (measured: 0.015 px after other image sizes), so a reused one — e.g. one
    per thread under the thread runner — made the track depend on scheduling; a shared one
    crashes. Creating one costs ~14 µs."""
    return cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)


def _box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))  # ~10x faster than np.nonzero on a bool mask
    if w == 0 or h == 0:
        return None
    return x, y, x + w, y + h


def _roi(boxes, shape, pad_rel: float) -> tuple[int, int, int, int]:
    bs = [b for b in boxes if b is not None]
    if not bs:
        return 0, 0, shape[1], shape[0]
    x0, y0 = min(b[0] for b in bs), min(b[1] for b in bs)
    x1, y1 = max(b[2] for b in bs), max(b[3] for b in bs)
    pad = int(pad_rel * max(x1 - x0, y1 - y0)) + 4
    h, w = shape
    return max(0, x0 - pad), max(0, y0 - pad), min(w, x1 + pad), min(h, y1 + pad)


def flow_step(gray_prev, gray_cur, roi, max_side: int):
    """Flow from the current frame to the previous one inside roi: (fh, fw, 2) [px].

    The ROI is downsampled to at most ``max_side`` px for DIS, and the flow scaled back."""
    x0, y0, x1, y1 = roi
    a = np.ascontiguousarray(gray_cur[y0:y1, x0:x1])
    b = np.ascontiguousarray(gray_prev[y0:y1, x0:x1])
    if a.shape[0] < 16 or a.shape[1] < 16:
        return np.zeros(a.shape + (2,), np.float32)
    f = min(1.0, max_side / max(a.shape))
    if f < 1.0:
        size = (max(16, int(a.shape[1] * f)), max(16, int(a.shape[0] * f)))
        fl = _dis().calc(cv2.resize(a, size, interpolation=cv2.INTER_AREA), cv2.resize(b, size, interpolation=cv2.INTER_AREA), None)
        fl = cv2.resize(fl, (a.shape[1], a.shape[0]), interpolation=cv2.INTER_LINEAR)
        return fl * np.float32(a.shape[1] / size[0])
    return _dis().calc(a, b, None)


def _warp(mask_prev: np.ndarray, flow_cur_to_prev: np.ndarray, roi) -> np.ndarray:
    x0, y0, x1, y1 = roi
    h, w = flow_cur_to_prev.shape[:2]
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    sub = mask_prev[y0:y1, x0:x1].astype(np.uint8)
    warped_sub = cv2.remap(sub, gx + flow_cur_to_prev[..., 0], gy + flow_cur_to_prev[..., 1], cv2.INTER_NEAREST, borderValue=0)
    out = np.zeros_like(mask_prev)
    out[y0:y1, x0:x1] = warped_sub.astype(bool)
    # object parts outside the ROI cannot move in this model
    outside = mask_prev.copy()
    outside[y0:y1, x0:x1] = False
    return out | outside


def _foreground_roi(vm: ViewModel, rgb: np.ndarray, actor: np.ndarray, roi, pcfg: ObjectProposalsConfig) -> np.ndarray:
    """:func:`proposals.object_foreground` evaluated inside roi only (zeros elsewhere)."""
    x0, y0, x1, y1 = roi
    out = np.zeros(actor.shape, bool)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return out
    sub = ViewModel(vm.background[y0:y1, x0:x1], vm.background_lab[y0:y1, x0:x1], vm.table_bins, vm.bin_width,
                    vm.off_plane[y0:y1, x0:x1], vm.scale)
    out[y0:y1, x0:x1] = object_foreground(sub, to_lab(rgb[y0:y1, x0:x1]), actor[y0:y1, x0:x1], pcfg)
    return out


def still_roi(gray_ref: np.ndarray, gray: np.ndarray, roi, mask_area: float, cfg: ObjectCapsuleConfig) -> bool:
    """True when the image inside roi has not changed between gray_ref and gray (uint8)."""
    if cfg.still_level <= 0:
        return False
    x0, y0, x1, y1 = roi
    d = cv2.absdiff(gray_ref[y0:y1, x0:x1], gray[y0:y1, x0:x1])
    return cv2.countNonZero(cv2.threshold(d, cfg.still_level, 255, cv2.THRESH_BINARY)[1]) <= max(3.0, cfg.still_max_rel * mask_area)


def _shift(mask: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """mask translated by offset (dx, dy) [px], nearest neighbour, zero fill."""
    if not np.any(np.abs(offset) >= 0.5):
        return mask.copy()
    M = np.float32([[1, 0, offset[0]], [0, 1, offset[1]]])
    h, w = mask.shape
    return cv2.warpAffine(mask.astype(np.uint8), M, (w, h), flags=cv2.INTER_NEAREST, borderValue=0).astype(bool)


def _reassociate(warped: np.ndarray, fg: np.ndarray, ref_area: float, cfg: ObjectCapsuleConfig) -> np.ndarray | None:
    n, lab, stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
    if n <= 1 or not warped.any():
        return None
    hits = np.bincount(lab[warped], minlength=n)
    keep = np.zeros(n, bool)
    wa = float(warped.sum())
    for i in range(1, n):
        if hits[i] and hits[i] / min(stats[i, cv2.CC_STAT_AREA], wa) >= cfg.reassoc_min_overlap:
            keep[i] = True
    if not keep.any():
        return None
    m = keep[lab]
    if m.sum() > cfg.max_area_growth * ref_area:
        grow = int(np.sqrt(ref_area) * 0.3) + 1
        m &= cv2.dilate(warped.astype(np.uint8), np.ones((2 * grow + 1, 2 * grow + 1), np.uint8)).astype(bool)
    return m if m.any() else None


def track_view(
    view: str,
    frames_small: Sequence[np.ndarray],
    actor_masks: Sequence[np.ndarray],
    seed_frame: int,
    seed_mask: np.ndarray,
    vm: ViewModel,
    flow_frames: np.ndarray,
    pcfg: ObjectProposalsConfig,
    cfg: ObjectCapsuleConfig,
) -> ViewTrack:
    """Track the seed mask over all frames of one view.

    frames_small: T RGB uint8 frames at proposal scale; actor_masks: T (h, w) bool;
    flow_frames: (T,) bool, frames whose flow to the neighbour is computed.
    """
    T = len(frames_small)
    inv = 1.0 / vm.scale
    masks: list[np.ndarray | None] = [None] * T
    state = [LOST] * T
    hand_flow = np.full((T, 2), np.nan)
    obj_flow = np.full((T, 2), np.nan)
    support = np.zeros(T)
    visible = np.zeros(T)
    overlap = np.zeros(T)
    grays = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames_small]
    ref_area = float(seed_mask.sum())
    masks[seed_frame] = seed_mask.copy()
    state[seed_frame] = OBSERVED
    rigid = cfg.occlusion_model == "rigid"

    def keep(t: int, m: np.ndarray, st: str, actor: np.ndarray) -> None:  # frame t keeps mask m unchanged
        masks[t], state[t] = m, st
        a = float(m.sum())
        overlap[t] = float((m & actor).sum() / a) if a else 0.0
        visible[t] = float((m & ~actor).sum() / max(ref_area, 1.0))

    for order in (range(seed_frame + 1, T), range(seed_frame - 1, -1, -1)):
        prev_t = seed_frame
        # rigid occlusion model: the last fully visible mask (template) and its offset since
        template, offset = seed_mask.copy(), np.zeros(2)
        ref_t = seed_frame  # last frame whose mask was tracked (not kept as still)
        for t in order:
            m_prev = masks[prev_t]
            actor = actor_masks[t]
            use_flow = bool(flow_frames[t] and flow_frames[prev_t])
            warped = m_prev
            step = np.zeros(2)
            if use_flow:
                roi = _roi([_box(m_prev)], m_prev.shape, cfg.roi_pad_rel)
                if state[prev_t] != LOST and still_roi(grays[ref_t], grays[t], roi, float(m_prev.sum()), cfg):
                    x0, y0, x1, y1 = roi
                    if actor[y0:y1, x0:x1].any():
                        hand_flow[t] = 0.0
                    if (m_prev & ~actor).sum() >= MIN_FLOW_PIXELS:
                        obj_flow[t] = 0.0
                    keep(t, m_prev, state[prev_t], actor)
                    prev_t = t
                    continue
                flow = flow_step(grays[prev_t], grays[t], roi, cfg.flow_max_side_px)
                warped = _warp(m_prev, flow, roi)
                # coupling statistics, reported as motion from t-1 to t (full-res px)
                sign = -1.0 if t > prev_t else 1.0
                x0, y0, x1, y1 = roi
                a_sub, o_sub = actor[y0:y1, x0:x1], (warped & ~actor)[y0:y1, x0:x1]
                if a_sub.any():
                    hand_flow[t] = sign * np.median(flow[a_sub], axis=0) * inv
                if o_sub.sum() >= MIN_FLOW_PIXELS:
                    fo = flow[o_sub]
                    med = np.median(fo, axis=0)
                    obj_flow[t] = sign * med * inv
                    tol = max(cfg.flow_min_px * vm.scale, 0.5 * float(np.linalg.norm(med)))
                    moving = np.linalg.norm(med) * inv > cfg.flow_min_px
                    support[t] = float(np.mean(np.linalg.norm(fo - med, axis=1) < tol)) if moving else 0.0
                    step = -med  # the visible object part moves the whole object (small-scale px, prev -> t)
                elif a_sub.any() and cfg.hidden_motion == "hand":
                    step = -np.median(flow[a_sub], axis=0)  # wholly hidden in the hand: it moves with the hand
            offset = offset + step
            if not flow_frames[t] and not use_flow and state[prev_t] != LOST:
                # outside the hand-active ranges nothing moves the object: keep it (speed)
                keep(t, m_prev, state[prev_t] if state[prev_t] == OBSERVED else PROPAGATED, actor)
                prev_t = t
                continue
            ref_t = t
            fg = _foreground_roi(vm, frames_small[t], actor, _roi([_box(warped), _box(m_prev)], m_prev.shape, cfg.roi_pad_rel), pcfg)
            m = _reassociate(warped, fg, ref_area, cfg)
            if rigid:
                moved = _shift(template, offset)
                if m is not None:
                    m = clean(m) | m
                    if m.sum() >= cfg.full_visible_rel * ref_area:
                        template, offset = m.copy(), np.zeros(2)
                    else:  # partly hidden: the hidden part is where the moved template lies under the actor
                        m = m | (moved & actor)
                    masks[t], state[t] = m, OBSERVED
                elif moved.any():
                    masks[t], state[t] = moved, PROPAGATED
                else:
                    masks[t], state[t] = m_prev, LOST
                if m is not None:
                    ref_area = REF_AREA_KEEP * ref_area + REF_AREA_RATE * float(min(m.sum(), cfg.max_area_growth * ref_area))
            elif m is not None:
                masks[t], state[t] = clean(m) | m, OBSERVED
                ref_area = REF_AREA_KEEP * ref_area + REF_AREA_RATE * float(min(m.sum(), cfg.max_area_growth * ref_area))
            elif warped.any():
                masks[t], state[t] = warped, PROPAGATED
            else:
                masks[t], state[t] = m_prev, LOST
            a = float(masks[t].sum())
            overlap[t] = float((masks[t] & actor).sum() / a) if a else 0.0
            visible[t] = float((masks[t] & ~actor).sum() / max(ref_area, 1.0))
            prev_t = t
    a0 = float(masks[seed_frame].sum())
    visible[seed_frame] = 1.0
    overlap[seed_frame] = float((masks[seed_frame] & actor_masks[seed_frame]).sum() / a0) if a0 else 0.0
    return ViewTrack(view, [m for m in masks], state, hand_flow, obj_flow, support, np.clip(visible, 0, 2), overlap)
