"""Per-interaction late binding and object-displacement evidence (paper App. B.4–B.6).

A demo can hold several interactions with different objects (multi-stage tasks), and a
held object is mostly hidden by the hand, so one object track over the whole demo is
fragile. Here each *grasp candidate* (a closure episode of the hand cue κ, B.3) binds its
own object, and the object's state is read where it stays observable (design):

- grasp frame t_g: the first frame of the candidate where κ has covered
  ``grasp_rise`` of its rise from the base level to the plateau (the fingers close on the
  object late in the closure); with a noisy κ, the last such rise before the object leaves
  its place;
- grasp point: the centroid of the five fingertips at t_g (world [m]);
- reference frame (per view): the last frame before the candidate whose actor region
  (dilated hand + forearm hull) leaves the grasp point's neighbourhood free, i.e. the
  object is seen at rest and unoccluded;
- reference mask: the object-foreground component (:func:`proposals.object_foreground`)
  of the reference frame that the hand hull covers most at t_g (the hand is on the
  object when it grasps), near the projected grasp point;
- cross-view binding: the two views' mask centroids are triangulated (ray gap ≤
  ``max_ray_distance_rel`` × radius, radii agree within ``max_radius_ratio``); the object
  radius comes from mask area and depth (B.5 hard constraints);
- proximity: nearest fingertip to the bound object's surface around t_g [m];
- displacement V_t ∈ [0, 1] (per frame inside the candidate): the fraction of the
  reference mask's *visible* pixels (outside the actor region at t) whose colour changed
  against the reference frame. A moved object vacates its rest place; an object the
  hand only hovers over or closes near stays. NaN where too little of the place is
  visible.

With a noisy κ (twice the detector noise) an episode can open at the first frame, hold two
grasps, or miss a grasp with a nearly open hand: each episode is tried at its κ rise, every
re-closure and every wrist rest (:func:`grasp_hypotheses`); a second object moved at a later
re-closure splits it (:func:`_split_regrasps`); wrist rests at the table outside moving
episodes are candidates of their own (:func:`_add_rest_candidates`); and the reference mask
keeps only foreground that was there at an earlier free-place frame too (hand parts move).

Everything is at the proposal scale of ``ObjectProposalsConfig.scale``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from howtransfer.contact.binding import (
    MIN_RAY_AXIS_SIN,
    VerticalExtent,
    mask_centroid_area,
    radius_m,
    triangulate_masks,
    vertical_extent,
)
from howtransfer.contact.config import ObjectCapsuleConfig, ObjectProposalsConfig
from howtransfer.contact.cues import FINGERTIPS
from howtransfer.contact.decode import Interval, frames, hysteresis, mask_to_intervals
from howtransfer.contact.proposals import ViewModel, object_coloured, object_foreground, to_lab
from howtransfer.geometry.camera import CameraModel

MIN_GRASP_COVER = 0.05  # design: a reference component must lie at least this much under the grasping hand (else it is a neighbour)

@dataclass(frozen=True)
class Interaction:
    """One grasp candidate and its bound object.

    span: κ episode (inclusive frames); grasp_frame: t_g; ref_frame: per view;
    masks: per view reference mask (h, w) bool at proposal scale (missing view: absent);
    centroid_world (3,) [m] and radius [m] of the object at rest (NaN when unbound);
    ray_gap [m]; proximity_m: nearest fingertip to the object surface around t_g;
    displaced: (T,) V_t in [0, 1], NaN outside the candidate or where unobservable;
    reason: "" when bound, else why not: no_hand, no_reference (the place is never free of
    the hand), no_mask (no object component at the place in some view), ray_inconsistent,
    not_on_table, size_inconsistent, size_implausible, grasp_in_air. These leave V_t, read
    at the place, valid; ``airborne`` (fingertips at t_g above ``max_grasp_height_m``, or
    the bound object's clearance above ``airborne_margin_m``) vetoes the coupling;
    clearance_m: the object's lowest point over the table [m] (:func:`bind_masks`; NaN without
    two masks).
    """

    span: Interval
    grasp_frame: int
    ref_frame: dict[str, int]
    masks: dict[str, np.ndarray]
    centroid_world: np.ndarray
    radius: float
    ray_gap: float
    proximity_m: float
    displaced: np.ndarray
    reason: str
    airborne: bool = False
    clearance_m: float = float("nan")

    @property
    def bound(self) -> bool:
        return not self.reason


def candidate_spans(kappa: np.ndarray, fps: float, cfg: ObjectCapsuleConfig) -> list[Interval]:
    """Closure episodes: hysteresis of κ (T,) at ``candidate_on`` / ``candidate_off``,
    at least ``candidate_min_s`` long."""
    spans = hysteresis(np.nan_to_num(kappa), cfg.candidate_on, cfg.candidate_off, frames(cfg.candidate_gap_s, fps))
    return [(s, e) for s, e in spans if e - s + 1 >= frames(cfg.candidate_min_s, fps)]


def grasp_frame(kappa: np.ndarray, span: Interval, fps: float, cfg: ObjectCapsuleConfig) -> int:
    """t_g: first frame of the span's rise where κ ≥ base + grasp_rise · (plateau − base)."""
    s, e = span
    k = np.nan_to_num(np.asarray(kappa, dtype=np.float64))
    lo = max(0, s - frames(cfg.candidate_lookback_s, fps))
    base = float(k[lo : s + 1].min())
    plateau = float(np.median(k[s : e + 1]))
    level = base + cfg.grasp_rise * (plateau - base)
    below = np.flatnonzero(k[lo : s + 1] < level)  # the rise of *this* episode starts after the last low frame
    start = lo + int(below[-1]) + 1 if len(below) else s
    idx = np.flatnonzero(k[start : e + 1] >= level)
    return int(start + idx[0]) if len(idx) else s


def _disc(shape, center, radius) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    if np.isfinite(center).all():
        cv2.circle(m, (int(round(center[0])), int(round(center[1]))), max(1, int(round(radius))), 1, -1)
    return m.astype(bool)


def _hand_size_px(kp_small: np.ndarray) -> float:
    ok = np.isfinite(kp_small).all(axis=1)
    if ok.sum() < 3:
        return np.nan
    p = kp_small[ok]
    return float(np.linalg.norm(p.max(0) - p.min(0)))


def reference_frame(actors: Sequence[np.ndarray], known: np.ndarray, region: np.ndarray, before: int, after: int = 0) -> int | None:
    """Last frame in [after, before) where the hand is known (``known`` (T,) bool: 3D joints
    valid, so the actor mask is where the hand is) and its actor mask leaves ``region``
    free; else the least covered known frame when it covers < 80 % (the visible part of the
    place is then the reference). ``after``: the end of the previous interaction, which may
    have changed the scene (one that moved an object)."""
    best, best_cov = None, np.inf
    area = max(float(region.sum()), 1.0)
    for t in range(before - 1, max(after, 0) - 1, -1):
        if not known[t]:
            continue
        cov = float((actors[t] & region).sum()) / area
        if cov == 0.0:
            return t
        if cov < best_cov:
            best, best_cov = t, cov
    return best if best is not None and best_cov < 0.8 else None


def cast_shadow(vm: ViewModel, lab: np.ndarray, pcfg: ObjectProposalsConfig) -> np.ndarray:
    """(h, w) bool: pixels that look like a shadow on the background (the arm's shadow moves
    with the hand and "vacates" its place like a lifted object): darker than the background
    model by a lightness ratio in ``shadow_ratio`` with the same chromaticity (a, b within
    ``shadow_chroma``). Saturated objects, and black ones on a light table (ratio below the
    band), are not shadows."""
    L, Lb = lab[..., 0], vm.background_lab[..., 0]
    ratio = L / np.maximum(Lb, 1.0)
    lo, hi = pcfg.shadow_ratio
    chroma = np.hypot(lab[..., 1] - vm.background_lab[..., 1], lab[..., 2] - vm.background_lab[..., 2])
    return (ratio >= lo) & (ratio <= hi) & (chroma < pcfg.shadow_chroma)


def _resting_foreground(vm: ViewModel, rgb: np.ndarray, actor: np.ndarray, pcfg: ObjectProposalsConfig) -> np.ndarray:
    lab = to_lab(rgb)
    return object_foreground(vm, lab, actor, pcfg) & ~cast_shadow(vm, lab, pcfg)


def reference_mask(vm: ViewModel, rgb_ref: np.ndarray, actor_ref: np.ndarray, actor_grasp: np.ndarray, roi: np.ndarray,
                   center: np.ndarray, pcfg: ObjectProposalsConfig, earlier: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray | None:
    """The object component at the reference frame: object foreground inside ``roi`` that
    the hand hull at t_g covers most (ties: nearest to the projected grasp point).
    ``earlier`` (rgb, actor) of an earlier frame with the place free: only foreground that
    is there too (±1 px) counts: an object at rest stays, while hand parts the noisy hand
    hull misses move (they would "vacate" the place as the hand leaves)."""
    fg = _resting_foreground(vm, rgb_ref, actor_ref, pcfg) & roi
    if earlier is not None:
        fg &= cv2.dilate(_resting_foreground(vm, earlier[0], earlier[1], pcfg).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    n, lab, stats, cents = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
    s2 = vm.scale**2
    best, key = None, None
    for i in range(1, n):
        a = stats[i, cv2.CC_STAT_AREA]
        if a < pcfg.min_area_px * s2:
            continue
        comp = lab == i
        cover = float((comp & actor_grasp).sum()) / a
        dist = float(np.hypot(*(cents[i] - center)))
        k = (round(cover, 1), -dist)
        if cover > MIN_GRASP_COVER and (key is None or k > key):
            best, key = comp, k
    return best


def place_ring(mask: np.ndarray, gap_rel: float = 0.25) -> np.ndarray:
    """(h, w) bool: the table around a rest place, a band from ``gap_rel`` to 2 ``gap_rel`` of
    the place's equivalent radius outside the mask (the gap keeps the object's own edge out)."""
    r = float(np.sqrt(mask.sum() / np.pi))
    k = max(1, int(round(gap_rel * r)))
    m = mask.astype(np.uint8)
    inner = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)))
    outer = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (4 * k + 1, 4 * k + 1)))
    return outer.astype(bool) & ~inner.astype(bool)


def displacement(vm: ViewModel, lab_ref: np.ndarray, rgb_t: np.ndarray, actor_t: np.ndarray, mask: np.ndarray,
                 pcfg: ObjectProposalsConfig, min_visible: float, ring: np.ndarray | None = None,
                 ring_max_changed: float = 1.0) -> float:
    """V of one view at one frame: the fraction of the visible rest-place pixels (reference
    mask outside the actor region at t) that changed against the reference frame *to the
    table's colour* (the place is vacated; a hand or another object over it is not table).
    NaN when less than ``min_visible`` of the place is visible, or, with ``ring`` (the table
    around the place, :func:`place_ring`), when more than ``ring_max_changed`` of the ring's
    visible pixels changed too: a lifted object leaves the table around its place as it was,
    something passing in front of the place (another object, a panel, a sleeve outside the
    hand's hull) covers the ring as well, and a table-coloured cover would read as vacated."""
    vis = mask & ~actor_t
    n = int(vis.sum())
    if n < max(4, min_visible * mask.sum()):
        return np.nan
    rv = ring & ~actor_t if ring is not None and ring_max_changed < 1.0 else None
    if rv is not None and rv.sum() < max(4, min_visible * ring.sum()):
        rv = None  # too little of the ring in sight to say
    ys, xs = np.nonzero(vis if rv is None else vis | rv)  # one Lab conversion for the place and its ring
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    lab_t = to_lab(rgb_t[y0:y1, x0:x1])
    ref = lab_ref[y0:y1, x0:x1]
    if rv is not None:
        rsub = rv[y0:y1, x0:x1]
        if float(np.mean(np.linalg.norm(lab_t[rsub] - ref[rsub], axis=-1) > pcfg.change_threshold)) > ring_max_changed:
            return np.nan
    sub = vis[y0:y1, x0:x1]
    d = np.linalg.norm(lab_t[sub] - ref[sub], axis=-1)
    table = ~object_coloured(vm, lab_t)[sub]
    return float(np.mean((d > pcfg.change_threshold) & table))


def reclosures(kappa: np.ndarray, span: Interval, fps: float, cfg: ObjectCapsuleConfig) -> list[tuple[int, int]]:
    """(first low frame, re-closure frame) of each time κ comes back above ``candidate_on``
    inside the span after at least ``reclose_min_s`` below it."""
    s, e = span
    k = np.nan_to_num(np.asarray(kappa, dtype=np.float64)[s : e + 1])
    low = mask_to_intervals(k < cfg.candidate_on)
    return [(s + ls, s + le + 1) for ls, le in low if ls > 0 and le + 1 < len(k) and le - ls + 1 >= frames(cfg.reclose_min_s, fps)]


def grasp_hypotheses(kappa: np.ndarray, wrist_speed: np.ndarray | None, span: Interval, fps: float, cfg: ObjectCapsuleConfig) -> list[int]:
    """Candidate grasp frames of one closure episode, in time order: the κ-based t_g, every
    later re-closure inside the span (κ crossing ``candidate_on`` upwards after at least
    ``reclose_min_s`` below it) and the midpoints of the wrist's rests inside the span (the
    hand dwells at the grasp pose). With a noisy κ an episode can start long before the
    grasp (a half-closed home pose, the first frame) and merge a re-grasp into it. At most
    ``max_hypotheses``; hypotheses within 0.2 s of an earlier one are merged."""
    s, e = span
    hyps = [grasp_frame(kappa, span, fps, cfg)] + [h for _, h in reclosures(kappa, span, fps, cfg)]
    if wrist_speed is not None:
        hyps += [s + (rs + re) // 2 for rs, re in _rests(np.asarray(wrist_speed)[s : e + 1], fps, cfg)]
    out: list[int] = []
    for h in sorted(set(hyps)):
        if not out or h - out[-1] > frames(0.2, fps):
            out.append(h)
    return out[: cfg.max_hypotheses]


def bind_interactions(
    frames_small: dict[str, Sequence[np.ndarray]],
    actors: dict[str, Sequence[np.ndarray]],
    vms: dict[str, ViewModel],
    cams: dict[str, CameraModel],
    joints_world: np.ndarray,
    keypoints_px: dict[str, np.ndarray],
    kappa: np.ndarray,
    fps: float,
    table_normal,
    table_height: float,
    pcfg: ObjectProposalsConfig,
    cfg: ObjectCapsuleConfig,
    wrist_speed: np.ndarray | None = None,
) -> list[Interaction]:
    """Every grasp candidate of the demo with its bound object and V_t.

    joints_world (T, 21, 3) [m]; keypoints_px: per view (T, 21, 2) full-res pixels;
    kappa (T,) closure cue in [0, 1]; table plane n·x = height [m]; wrist_speed (T,) [m/s]
    adds grasp hypotheses at the wrist's rests (:func:`grasp_hypotheses`). Each candidate
    keeps the first hypothesis whose object was bound in both views and displaced (and not
    airborne), else the first displaced one, else the first."""
    T = len(joints_world)
    n = np.asarray(table_normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    tips = joints_world[:, list(FINGERTIPS)]
    ctx = _Ctx(frames_small, actors, vms, cams, joints_world, keypoints_px, kappa, fps, n, float(table_height), pcfg, cfg, wrist_speed,
               tips, np.isfinite(joints_world).all(axis=(1, 2)), tips.mean(axis=1) @ n - float(table_height))
    out: list[Interaction] = []
    prev_end = 0
    spans = candidate_spans(kappa, fps, cfg)
    for ci, span in enumerate(spans):
        # V_t until displacement_pad_s after the candidate (the place shows once the hand has left), not into the next one
        stop = min(span[1] + frames(cfg.displacement_pad_s, fps) + 1, spans[ci + 1][0] if ci + 1 < len(spans) else T)
        chosen = None
        for h in grasp_hypotheses(kappa, wrist_speed, span, fps, cfg):
            it = _bind_one(ctx, span, h, prev_end, stop)
            if chosen is None or (object_moved(it, cfg) and not object_moved(chosen, cfg)):
                chosen = it
            if object_moved(it, cfg) and it.bound:
                chosen = it
                break
        out.append(chosen)
        if object_moved(chosen, cfg):
            out[-1:] = _split_regrasps(ctx, chosen, stop)
        if object_moved(out[-1], cfg):  # only a moved object changed the scene the next reference must show
            prev_end = out[-1].span[1] + 1
    if cfg.rest_candidates and wrist_speed is not None:
        out = _add_rest_candidates(ctx, out)
    return out


def _rests(wrist_speed: np.ndarray, fps: float, cfg: ObjectCapsuleConfig) -> list[Interval]:
    """Wrist rests: speed (T,) [m/s] below ``grasp_rest_speed_mps`` for ≥ ``grasp_rest_min_s``."""
    v = np.nan_to_num(np.asarray(wrist_speed, dtype=np.float64), nan=np.inf)
    return [(rs, re) for rs, re in mask_to_intervals(v < cfg.grasp_rest_speed_mps) if re - rs + 1 >= frames(cfg.grasp_rest_min_s, fps)]


def rest_spans(wrist_speed: np.ndarray, tip_height: np.ndarray, fps: float, cfg: ObjectCapsuleConfig) -> list[Interval]:
    """Wrist rests (:func:`_rests`) with the fingertips within ``max_grasp_height_m`` of the
    table (median over the rest)."""
    out = []
    for rs, re in _rests(wrist_speed, fps, cfg):
        h = tip_height[rs : re + 1]
        if np.isfinite(h).any() and float(np.nanmedian(h)) <= cfg.max_grasp_height_m:
            out.append((rs, re))
    return out


def _add_rest_candidates(c: _Ctx, out: list[Interaction]) -> list[Interaction]:
    """Grasps the closure cue misses (a large object held with a nearly open hand, κ lost in
    noise): a wrist rest at the table outside every closure episode that moved an object is
    a candidate with its grasp at the rest's middle, up to the middle of the next slow run
    (speed < 2 × ``grasp_rest_speed_mps``) after the wrist has left the grasp pose by
    ``rest_move_min_m`` (the place). Kept only when its object is bound in both views and moved."""
    T = len(c.joints_world)
    th = c.joints_world[:, list(FINGERTIPS)] @ c.n
    cnt = np.isfinite(th).sum(axis=1)  # mean over the fingertips that are known (NaN: none)
    tip_h = np.where(cnt > 0, np.nansum(th, axis=1) / np.maximum(cnt, 1), np.nan) - c.table_height
    wrist = c.joints_world[:, 0]
    rests = rest_spans(c.wrist_speed, tip_h, c.fps, c.cfg)
    busy = np.zeros(T, bool)
    for it in out:
        if object_moved(it, c.cfg):  # a closure episode that moved nothing does not own its frames
            busy[it.span[0] : it.span[1] + 1] = True
    added = []
    v = np.nan_to_num(np.asarray(c.wrist_speed, dtype=np.float64), nan=np.inf)
    slow = mask_to_intervals(v < 2.0 * c.cfg.grasp_rest_speed_mps)  # the place: the hand slows down again ...
    for rs, re in rests:
        g = (rs + re) // 2
        away = np.linalg.norm(wrist - np.nanmean(wrist[rs : re + 1], axis=0), axis=1) > c.cfg.rest_move_min_m
        moved = np.flatnonzero(away[re + 1 :])
        if not len(moved):
            continue
        t_away = re + 1 + int(moved[0])
        nxt = [r for r in slow if r[0] > t_away and away[r[0]]]  # ... away from the grasp pose
        if not nxt:
            continue
        end = (nxt[0][0] + nxt[0][1]) // 2
        if busy[rs : end + 1].any():
            continue
        stop = min(T, end + frames(c.cfg.displacement_pad_s, c.fps) + 1)
        prev = max([it.span[1] + 1 for it in out + added if it.span[1] < rs], default=0)
        it = _bind_one(c, (rs, end), g, prev, stop)
        if it.bound and object_moved(it, c.cfg):
            added.append(it)
            busy[rs : end + 1] = True
    return sorted(out + added, key=lambda it: it.span[0])


def object_moved(it: Interaction, cfg: ObjectCapsuleConfig) -> bool:
    """The candidate displaced its object (D_k ≥ displaced_min) and grasped it at the table."""
    return displaced_score(it, cfg) >= cfg.displaced_min and not it.airborne


def _split_regrasps(c: _Ctx, first: Interaction, stop: int) -> list[Interaction]:
    """A noisy κ can hold one episode over two grasps (a re-grasp, the next stage of a
    multi-stage task). A re-closure after the moved grasp that binds, in both views, an
    object resting elsewhere (centroid farther than the larger radius from the first one)
    and moves it too, starts a new interaction; the earlier one ends before its low run."""
    out = [first]
    e = first.span[1]
    for low_start, h in reclosures(c.kappa, first.span, c.fps, c.cfg):
        cur = out[-1]
        if h <= cur.grasp_frame + frames(c.cfg.candidate_split_s, c.fps):
            continue
        for g in grasp_hypotheses(c.kappa, c.wrist_speed, (h, e), c.fps, c.cfg):
            it = _bind_one(c, (h, e), g, cur.grasp_frame, stop)
            far = not np.isfinite(cur.centroid_world).all() or (
                np.linalg.norm(it.centroid_world - cur.centroid_world) > max(it.radius, cur.radius))
            if it.bound and object_moved(it, c.cfg) and far:
                out[-1] = replace(cur, span=(cur.span[0], low_start - 1))
                out.append(it)
                break
    return out


@dataclass(frozen=True)
class _Ctx:
    frames_small: dict
    actors: dict
    vms: dict
    cams: dict
    joints_world: np.ndarray
    keypoints_px: dict
    kappa: np.ndarray
    fps: float
    n: np.ndarray
    table_height: float
    pcfg: ObjectProposalsConfig
    cfg: ObjectCapsuleConfig
    wrist_speed: np.ndarray | None
    tips: np.ndarray  # (T, 5, 3) fingertips, world [m]
    known: np.ndarray  # (T,) bool: every joint triangulated
    tip_height: np.ndarray  # (T,) mean fingertip height over the table [m] (NaN where a tip is missing)


@dataclass(frozen=True)
class MaskBinding:
    """The object of one grasp candidate from its two views' reference masks: centroid
    (3,) world [m], mean radius [m], ray gap [m], clearance_m: how far its lowest point is
    above the table [m] (negative: below), reason: "" when bound, else the first failed check."""

    centroid_world: np.ndarray
    radius: float
    ray_gap: float
    clearance_m: float
    reason: str


def bind_masks(cams: list[CameraModel], masks: list[np.ndarray], scale: float, normal: np.ndarray, table_height: float,
               cfg: ObjectCapsuleConfig, hidden: list[np.ndarray | None] | None = None) -> MaskBinding:
    """Triangulate the reference masks (non-empty, at ``scale``) and check the B.5 hard
    constraints: the centroid rays meet (ray_inconsistent), the object rests on the table
    (not_on_table: a graspable object rests on the table before it is grasped), the views'
    radii agree (size_inconsistent), the radius is a one-hand object's (size_implausible).
    The clearance is the lower of two estimates of the object's lowest point, each too high in
    its own failure: the centroid's height − radius grows with the object's height (a tall
    object standing on the table); the lowest point on the vertical through the centroid
    (:func:`vertical_extent`; ``hidden``: per view the region the mask leaves out because the
    hand may cover the object there) is too high where both masks miss the object's lower part
    (a shaded base the colour model takes for table). An object held in the air is high by both. Where the hand hides the floor in some views but not
    in all (``hidden_centroid``), the centroid and radius come from the views that see it
    (:func:`_centroid_from_seen`)."""
    n = np.asarray(normal, dtype=np.float64)
    X, gap, rs = triangulate_masks(cams, masks, scale)
    r = float(np.mean(rs))
    ext = vertical_extent(cams, masks, scale, X, n, cfg.rest_quantile, hidden)
    clearance = min(ext.floor_m, float(X @ n) - r) - table_height if np.isfinite(ext.floor_m) else float(X @ n) - r - table_height
    if cfg.hidden_centroid and np.isfinite(ext.top_m) and any(ext.floor_seen) and any(ext.floor_hidden):
        X, r = _centroid_from_seen(cams, masks, scale, n, ext, max(ext.floor_m, table_height), X, r)
    reason = ""
    if gap > min(cfg.max_ray_distance_rel * r, cfg.max_ray_distance_m):
        reason = "ray_inconsistent"
    elif clearance > cfg.rest_margin_m:
        reason = "not_on_table"
    elif max(rs) > cfg.max_radius_ratio * min(rs):
        reason = "size_inconsistent"
    elif r > cfg.max_object_radius_m:
        reason = "size_implausible"
    return MaskBinding(X, r, float(gap), float(clearance), reason)


def _centroid_from_seen(cams: list[CameraModel], masks: list[np.ndarray], scale: float, n: np.ndarray, ext: VerticalExtent,
                        floor_m: float, X: np.ndarray, r: float) -> tuple[np.ndarray, float]:
    """Where the hand hides the lower part of the object in some view, that view's mask
    centroid, and so the triangulated one, sits too high (s0019's mug: 4.4 cm): the centroid
    becomes the point of the views that see the floor's mask-centroid rays at mid-height of
    the object's extent (``floor_m`` … ``ext.top_m``), the radius their mean. (X, r) unchanged
    where no such ray reaches that height."""
    mid = 0.5 * (floor_m + ext.top_m)
    pts, rad = [], []
    for cam, m, seen in zip(cams, masks, ext.floor_seen):
        ca = mask_centroid_area(m, scale) if seen else None
        if ca is None:
            continue
        o, d = cam.ray_world(ca[0].reshape(1, 2))
        dn = float(d[0] @ n)
        if abs(dn) < MIN_RAY_AXIS_SIN:
            continue
        p = o + (mid - float(o @ n)) / dn * d[0]
        pts.append(p)
        rad.append(radius_m(cam, ca[1], p))
    if not pts:
        return X, r
    return np.mean(pts, axis=0), float(np.mean(rad))


def _bind_one(c: _Ctx, span: Interval, tg: int, prev_end: int, stop: int) -> Interaction:
    """Bind the object at grasp hypothesis ``tg`` of ``span`` and measure V_t on [tg, stop)."""
    cfg, pcfg, n = c.cfg, c.pcfg, c.n
    views = sorted(c.frames_small)[:2]
    T = len(c.joints_world)
    tips, known = c.tips, c.known
    ok_t = [t for t in range(max(0, tg - 3), min(T, tg + 4)) if np.isfinite(tips[t]).all()]
    disp = np.full(T, np.nan)
    if not ok_t:
        return Interaction(span, tg, {}, {}, np.full(3, np.nan), np.nan, np.nan, np.inf, disp, "no_hand", False)
    tg = min(ok_t, key=lambda t: abs(t - tg))
    gp = tips[tg].mean(axis=0)
    refs, masks, labs, hidden = {}, {}, {}, {}
    for v in views:
        kp = c.keypoints_px[v][tg] * pcfg.scale
        size = _hand_size_px(kp)
        ctr = c.cams[v].project(gp.reshape(1, 3))[0] * pcfg.scale
        if not np.isfinite(size) or not np.isfinite(ctr).all():
            continue
        shape = c.actors[v][0].shape
        region = _disc(shape, ctr, cfg.place_radius_rel * size)
        tr = reference_frame(c.actors[v], known, region, span[0], prev_end)
        if tr is None:
            tr = reference_frame(c.actors[v], known, region, tg, prev_end)  # the episode began long before this grasp
        if tr is None:
            continue
        refs[v] = tr
        roi = _disc(shape, ctr, cfg.search_radius_rel * size)
        t2 = reference_frame(c.actors[v], known, region, tr - frames(cfg.reference_stable_s, c.fps) + 1, prev_end)
        earlier = None if t2 is None else (c.frames_small[v][t2], c.actors[v][t2])
        m = reference_mask(c.vms[v], c.frames_small[v][tr], c.actors[v][tr], c.actors[v][tg], roi, ctr, pcfg, earlier)
        if m is None:
            continue
        masks[v], labs[v] = m, to_lab(c.frames_small[v][tr])
        hidden[v] = c.actors[v][tr] if earlier is None else c.actors[v][tr] | earlier[1]  # what the reference mask leaves out for the hand
    reason = ""
    X, r, gap, clearance = np.full(3, np.nan), np.nan, np.nan, np.nan
    if len(masks) < len(views):
        reason = "no_mask" if refs else "no_reference"
    else:
        mb = bind_masks([c.cams[v] for v in views], [masks[v] for v in views], pcfg.scale, n, c.table_height, cfg, [hidden[v] for v in views])
        X, r, gap, clearance, reason = mb.centroid_world, mb.radius, mb.ray_gap, mb.clearance_m, mb.reason
    prox = np.inf
    if np.isfinite(X).all():
        d = np.linalg.norm(tips[ok_t] - X, axis=-1).min(axis=1) - r
        prox = float(np.min(d))
    if masks:
        rings = {v: place_ring(masks[v]) for v in masks} if cfg.ring_max_changed < 1.0 else {}
        for t in range(tg, min(T, stop)):
            if not known[t]:  # where the hand is unknown, so is the actor region
                continue
            vals = [displacement(c.vms[v], labs[v], c.frames_small[v][t], c.actors[v][t], masks[v], pcfg, cfg.min_visible_rel,
                                 rings.get(v), cfg.ring_max_changed) for v in masks]
            vals = [x for x in vals if np.isfinite(x)]
            if vals:
                disp[t] = float(np.max(vals))
    tg = last_rise_before_move(c.kappa, span, tg, disp, c.fps, cfg, c.tip_height)
    # airborne: the fingers close far above the table, or the bound "object" floats: nothing
    # resting on the table was grasped (a waving hand, a sleeve blob)
    g_h = float(np.mean(tips[tg], axis=0) @ n) - c.table_height if np.isfinite(tips[tg]).all() else float(gp @ n) - c.table_height
    airborne = g_h > cfg.max_grasp_height_m or bool(clearance > cfg.airborne_margin_m)
    if airborne and not reason:
        reason = "grasp_in_air"
    return Interaction(span, tg, refs, masks, X, r, gap, prox, disp, reason, bool(airborne), float(clearance))


def object_seen_at(frames_small: dict[str, Sequence[np.ndarray]], actors: dict[str, Sequence[np.ndarray]], vms: dict[str, ViewModel],
                   cams: dict[str, CameraModel], known: np.ndarray, X: np.ndarray, radius: float, after: int, before: int,
                   pcfg: ObjectProposalsConfig, min_fill: float = 0.3) -> bool:
    """Whether an object rests at world point X [m] (radius [m]) once the hand has left it:
    per view, the last frame in [after, before) with the hand known and its actor region
    clear of the projected disc (:func:`reference_frame`); there, at least ``min_fill`` of
    the disc is resting object foreground. True when a view shows the object (a small
    object's carried-pose error can put the disc beside it in the other)."""
    seen = []
    for v in sorted(frames_small)[:2]:
        cam = cams[v]
        ctr = cam.project(np.asarray(X, dtype=np.float64).reshape(1, 3))[0] * pcfg.scale
        depth = float(cam.to_camera(np.asarray(X, dtype=np.float64).reshape(1, 3))[0, 2])
        if not np.isfinite(ctr).all() or depth <= 0:
            continue
        r_px = max(2.0, 0.7 * radius * float(cam.K[0, 0]) / depth * pcfg.scale)
        shape = actors[v][0].shape
        disc = _disc(shape, ctr, r_px)
        if not disc.any():
            continue
        t = reference_frame(actors[v], known, disc, before, after)
        if t is None or (actors[v][t] & disc).any():
            continue
        fg = _resting_foreground(vms[v], frames_small[v][t], actors[v][t], pcfg)
        seen.append(float((fg & disc).sum()) / float(disc.sum()) >= min_fill)
    return any(seen)


def displaced_score(it: Interaction, cfg: ObjectCapsuleConfig) -> float:
    """D_k: the ``displaced_quantile`` of V_t over the frames where the rest place was
    observable; 0 with fewer than ``displaced_min_frames`` such frames."""
    d = it.displaced[np.isfinite(it.displaced)]
    if len(d) < cfg.displaced_min_frames:
        return 0.0
    return float(np.percentile(d, cfg.displaced_quantile))


def last_rise_before_move(kappa: np.ndarray, span: Interval, tg: int, disp: np.ndarray, fps: float, cfg: ObjectCapsuleConfig,
                           tip_height: np.ndarray | None = None) -> int:
    """The grasp is the *last* closure rise before the object leaves its place: with a
    noisy κ, an earlier rise inside the same candidate (pre-shaping) is not the grasp.
    t_move = first frame with V_t ≥ 0.5; returns the last upward crossing of the grasp
    level in [t_g, t_move] with the fingertips (``tip_height`` (T,) [m] over the table)
    within ``max_grasp_height_m`` (a resting object is grasped at the table; a κ blip
    while carrying is not), else t_g."""
    moved = np.flatnonzero(np.nan_to_num(disp, nan=0.0) >= 0.5)
    if not len(moved) or moved[0] <= tg:
        return tg
    k = np.nan_to_num(np.asarray(kappa, dtype=np.float64))
    s, e = span
    lo = max(0, s - frames(cfg.candidate_lookback_s, fps))
    base, plateau = float(k[lo : s + 1].min()), float(np.median(k[s : e + 1]))
    level = base + cfg.grasp_rise * (plateau - base)
    seg = k[tg : moved[0] + 1] >= level
    ups = tg + np.flatnonzero(seg[1:] & ~seg[:-1]) + 1
    if tip_height is not None:
        ups = ups[~(np.asarray(tip_height)[ups] > cfg.max_grasp_height_m)]  # NaN height (hand unknown) stays
    return int(ups[-1]) if len(ups) else tg
