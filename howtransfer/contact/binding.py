"""Cross-view late binding (paper App. B.5): Φ_bind over proposal pairs, hard constraints,
argmax.

Φ_bind is a gated additive score. A pair (i, j) of proposals from the two views is
feasible when it passes every hard constraint (frame compatibility, minimum support,
size plausibility, cross-view size agreement, centroid-ray consistency, centroid not under the table, actor overlap);
a feasible pair scores

    S_ij = w_G·G_ij + w_A·A_ij + w_U·U_ij + w_Q·Q_ij − w_R·R_ij,

G = exp(−(ray gap / (0.5·r))²)            centroid rays through the calibration meet,
A = mean of the k largest exp(−(d_t/s)²)  d_t: nearest fingertip to the object surface [m],
U = max(change_i, change_j)               object-side scene change / motion,
Q = √(solidity_i · solidity_j)            compact masks,
R = max(actor_i, actor_j)                 overlap with the hand / forearm hull,

each term in [0, 1]; r is the object radius from mask area and depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from howtransfer.contact.config import ObjectCapsuleConfig
from howtransfer.contact.cues import FINGERTIPS
from howtransfer.contact.proposals import Proposal
from howtransfer.errors import ContactError
from howtransfer.geometry.camera import CameraModel


def triangulate_midpoint(cams: list[CameraModel], uvs: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """Midpoint of two (or N) viewing rays of pixels uv (2,) -> (point (3,) world [m], max
    distance of the point to any ray [m])."""
    X, gap = triangulate_midpoints(cams, [np.asarray(uv, dtype=np.float64).reshape(1, 2) for uv in uvs])
    return X[0], float(gap[0])


def triangulate_midpoints(cams: list[CameraModel], uvs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Batched :func:`triangulate_midpoint`: uvs per camera (M, 2) raw pixels -> (points
    (M, 3) world [m], ray gaps (M,) [m]); the least-squares point of the rays."""
    M = len(uvs[0])
    A = np.zeros((M, 3, 3))
    b = np.zeros((M, 3))
    rays = []
    for c, uv in zip(cams, uvs):
        o, d = c.ray_world(np.asarray(uv, dtype=np.float64).reshape(-1, 2))
        P = np.eye(3) - d[:, :, None] * d[:, None, :]  # projector orthogonal to each ray
        A += P
        b += P @ o
        rays.append((o, P))
    try:
        X = np.linalg.solve(A, b[..., None])[..., 0]
    except np.linalg.LinAlgError:  # parallel rays: the minimum-norm least-squares point per frame
        X = np.array([np.linalg.lstsq(a, y, rcond=None)[0] for a, y in zip(A, b)])
    gap = np.max([np.linalg.norm((P @ (X - o)[..., None])[..., 0], axis=1) for o, P in rays], axis=0)
    return X, gap


def radius_m(cam: CameraModel, area_px: float, point_world: np.ndarray) -> float:
    """Object radius [m] from its mask area [px²] at the depth of ``point_world``."""
    return float(radii_m(cam, np.array([area_px]), np.asarray(point_world).reshape(1, 3))[0])


def radii_m(cam: CameraModel, area_px: np.ndarray, points_world: np.ndarray) -> np.ndarray:
    """:func:`radius_m` for M masks at once: areas (M,) [px²], points (M, 3) [m] -> (M,) [m]."""
    z = np.maximum(cam.to_camera(points_world)[:, 2], 1e-3)
    f = float(np.sqrt(cam.K[0, 0] * cam.K[1, 1]))
    return np.sqrt(np.maximum(area_px, 1.0) / np.pi) * z / f


def mask_centroid_area(mask: np.ndarray, scale: float) -> tuple[np.ndarray, float] | None:
    """(centroid (u, v) [full-res px], area [full-res px²]) of a bool mask at ``scale``, or None
    when empty (image moments: no np.nonzero)."""
    u8 = mask.view(np.uint8)
    x, y, w, h = cv2.boundingRect(u8)  # moments of the box only: cv2.moments costs ~1 ms on a whole frame
    if w == 0 or h == 0:
        return None
    mo = cv2.moments(u8[y : y + h, x : x + w], binaryImage=True)
    if mo["m00"] <= 0:
        return None
    uv = np.array([(mo["m10"] / mo["m00"] + x + 0.5) / scale - 0.5, (mo["m01"] / mo["m00"] + y + 0.5) / scale - 0.5])
    return uv, mo["m00"] / scale**2


def triangulate_masks(cams: list[CameraModel], masks: list[np.ndarray], scale: float) -> tuple[np.ndarray, float, list[float]] | None:
    """One object seen as a mask (at ``scale``) in each view -> (centroid world [m], ray gap
    [m], per-view radius [m] from mask area and depth), or None when a mask is empty."""
    obs = [mask_centroid_area(m, scale) for m in masks]
    if any(o is None for o in obs):
        return None
    x, gap = triangulate_midpoint(cams, [o[0] for o in obs])
    return x, gap, [radius_m(c, o[1], x) for c, o in zip(cams, obs)]


MIN_RAY_AXIS_SIN = 0.17  # design: rays within 10° of the table normal (sin < 0.17) run along the vertical and locate no height on it
HIDDEN_PROBE_M = (0.005, 0.01, 0.015, 0.02)  # design: a view's floor is hidden when the vertical 0.5–2 cm below it projects into the hand region


@dataclass(frozen=True)
class VerticalExtent:
    """An object's extent on the vertical through its triangulated centroid (heights along the
    table normal, world [m]): floor (its lowest point, NaN unknown), top (its highest); per view
    whether the view sees its floor (False: the hand region hides it, or the view locates no
    height on the vertical) and whether the hand region hides it."""

    floor_m: float
    top_m: float
    floor_seen: tuple[bool, ...]
    floor_hidden: tuple[bool, ...]


def vertical_extent(cams: list[CameraModel], masks: list[np.ndarray], scale: float, point_world: np.ndarray, normal,
                    quantile: float, hidden: list[np.ndarray | None] | None = None) -> VerticalExtent:
    """The object's lowest and highest points on the line through ``point_world`` along the
    unit ``normal`` (the vertical through the triangulated centroid), seen as ``masks`` (bool,
    at ``scale``).

    Per view, each mask pixel's viewing ray passes that line closest at one height; the view's
    floor / top is the ``quantile`` / (100 − ``quantile``) percentile of those heights. A view's
    floor is *hidden* when the line just below it (``HIDDEN_PROBE_M``) projects into that view's
    ``hidden`` region (bool, same shape as its mask: the hand and forearm region, which the
    reference mask leaves out, so it may cover the object's lower part). The object's floor is
    the highest floor of the views that see theirs, where the silhouette cones meet (the lower
    end of their visual hull on that line); when every view's floor is hidden, the lowest of
    them (the object reaches at least that low). Its top is the lowest of the views' tops. An
    oblique view sees past the object's bottom and top, so the floor is up to ~ radius ×
    tan(elevation) too low and the top as much too high; neither grows with the object's
    height as the centroid's height − radius does. Views without a ray off the line's direction
    (or an empty mask) give nothing: NaN floor and top when none does."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    X = np.asarray(point_world, dtype=np.float64).reshape(3)
    views = []  # (floor, top, hidden) of the views that locate heights on the line
    seen, hid = [], []
    for k, (cam, m) in enumerate(zip(cams, masks)):
        ys, xs = np.nonzero(m)
        uv = np.stack([(xs + 0.5) / scale - 0.5, (ys + 0.5) / scale - 0.5], axis=1)
        o, d = cam.ray_world(uv) if len(xs) else (np.zeros(3), np.zeros((0, 3)))
        c = d @ n
        sin2 = 1.0 - c * c
        ok = np.isfinite(c) & (sin2 >= MIN_RAY_AXIS_SIN**2)
        if not ok.any():
            seen.append(False)
            hid.append(False)
            continue
        w = o - X
        s = (float(w @ n) - c[ok] * (d[ok] @ w)) / sin2[ok]  # height on the line of its closest point to each ray
        lo, hi = (float(x) for x in np.percentile(s, [quantile, 100.0 - quantile]))
        h = None if hidden is None else hidden[k]
        covered = h is not None and _projects_into(cam, X + np.outer(lo - np.asarray(HIDDEN_PROBE_M), n), h, scale)
        views.append((lo, hi, covered))
        seen.append(not covered)
        hid.append(covered)
    if not views:
        return VerticalExtent(float("nan"), float("nan"), tuple(seen), tuple(hid))
    vis = [lo for lo, _, covered in views if not covered]
    floor = max(vis) if vis else min(lo for lo, _, _ in views)
    base = float(X @ n)
    return VerticalExtent(base + floor, base + min(hi for _, hi, _ in views), tuple(seen), tuple(hid))


def _projects_into(cam: CameraModel, points_world: np.ndarray, region: np.ndarray, scale: float) -> bool:
    """Whether any of the points (N, 3) [m] projects into the bool ``region`` (at ``scale``)."""
    uv = cam.project(points_world)
    ok = np.isfinite(uv).all(axis=1)
    px = np.round((uv[ok] + 0.5) * scale - 0.5).astype(int)
    H, W = region.shape
    px = px[(px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H)]
    return bool(len(px)) and bool(region[px[:, 1], px[:, 0]].any())


def triangulate_mask_series(cams: list[CameraModel], masks: list[list[np.ndarray | None]], scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`triangulate_masks` for T frames at once: masks per camera (T entries, None or
    empty where unseen) -> (centroids (T, 3) [m], ray gaps (T,) [m], mean radius (T,) [m]),
    NaN where a view has no mask."""
    T = len(masks[0])
    obs = [[None if m is None else mask_centroid_area(m, scale) for m in ms] for ms in masks]
    ok = np.array([all(o[t] is not None for o in obs) for t in range(T)], bool)
    X, gap, rad = np.full((T, 3), np.nan), np.full(T, np.nan), np.full(T, np.nan)
    if not ok.any():
        return X, gap, rad
    idx = np.flatnonzero(ok)
    X[idx], gap[idx] = triangulate_midpoints(cams, [np.array([o[t][0] for t in idx]) for o in obs])
    rad[idx] = np.mean([radii_m(c, np.array([o[t][1] for t in idx]), X[idx]) for c, o in zip(cams, obs)], axis=0)
    return X, gap, rad


@dataclass(frozen=True)
class PairScore:
    """Φ_bind terms of one proposal pair (indices into each view's proposal list)."""

    i: int
    j: int
    feasible: bool
    reason: str
    score: float
    G: float
    A: float
    U: float
    Q: float
    R: float
    centroid_world: tuple[float, float, float]
    radius_m: float


@dataclass(frozen=True)
class Binding:
    """The chosen pair (argmax over the feasible set) and every scored pair."""

    views: tuple[str, str]
    chosen: PairScore
    pairs: list[PairScore]


def score_pair(p1: Proposal, p2: Proposal, cams: tuple[CameraModel, CameraModel], joints_world: np.ndarray, frames_idx: np.ndarray, table_normal, table_height: float, cfg: ObjectCapsuleConfig) -> PairScore:
    """Φ_bind terms and hard constraints of one pair; joints_world (T, 21, 3) [m] (NaN
    invalid), frames_idx: frames used for the approach aggregation."""
    nan3 = (np.nan, np.nan, np.nan)

    def infeasible(reason: str, x=nan3, r=np.nan) -> PairScore:
        return PairScore(p1.index, p2.index, False, reason, -np.inf, 0, 0, 0, 0, 0, tuple(map(float, x)), float(r))

    if p1.kind != p2.kind or (p1.kind == "dynamic" and p1.frame != p2.frame):
        return infeasible("frame_incompatible")
    x, gap = triangulate_midpoint(list(cams), [np.array(p1.centroid_px), np.array(p2.centroid_px)])
    if not np.isfinite(x).all():
        return infeasible("ray_inconsistent")
    r1, r2 = radius_m(cams[0], p1.area_px, x), radius_m(cams[1], p2.area_px, x)
    r = 0.5 * (r1 + r2)
    if max(r1, r2) > cfg.max_radius_ratio * min(r1, r2):
        return infeasible("size_inconsistent", x, r)
    if r > cfg.max_object_radius_m:
        return infeasible("size_implausible", x, r)
    if gap > min(cfg.max_ray_distance_rel * r, cfg.max_ray_distance_m):
        return infeasible("ray_inconsistent", x, r)
    if float(np.dot(np.asarray(table_normal), x)) - table_height < -cfg.table_margin_m:
        return infeasible("below_table", x, r)
    R = max(p1.actor_overlap, p2.actor_overlap)
    if R > cfg.max_actor_overlap:
        return infeasible("actor_overlap", x, r)
    tips = joints_world[frames_idx][:, list(FINGERTIPS)] if len(frames_idx) else np.zeros((0, 5, 3))
    d = np.linalg.norm(tips - x, axis=-1)
    with np.errstate(all="ignore"):
        d = np.nanmin(np.where(np.isfinite(d), d, np.inf), axis=1) - r
    d = d[np.isfinite(d)]
    if len(d) < cfg.min_support_frames:
        return infeasible("no_hand_support", x, r)
    a = np.sort(np.exp(-((np.clip(d, 0, None) / cfg.approach_scale_m) ** 2)))[::-1][: cfg.approach_top_k]
    A = float(a.mean())
    G = float(np.exp(-((gap / max(0.5 * r, 1e-3)) ** 2)))
    U = float(max(p1.change, p2.change))
    Q = float(np.sqrt(p1.solidity * p2.solidity))
    S = cfg.w_geometry * G + cfg.w_approach * A + cfg.w_motion * U + cfg.w_quality * Q - cfg.w_actor * R
    return PairScore(p1.index, p2.index, True, "", float(S), G, A, U, Q, R, tuple(map(float, x)), float(r))


def bind(proposals: dict[str, list[Proposal]], cams: dict[str, CameraModel], joints_world: np.ndarray, active_ranges, table_normal, table_height: float, cfg: ObjectCapsuleConfig) -> Binding:
    """argmax_{(i,j)∈F} S_ij over the two views' proposals.

    Raises ContactError("contact.no_object") when no proposal exists or no pair is feasible.
    """
    views = tuple(sorted(proposals))[:2]
    if len(views) < 2 or not all(proposals[v] for v in views):
        counts = {v: len(proposals.get(v, [])) for v in sorted(cams)}
        raise ContactError("contact.no_object", f"no object proposal to bind (proposals per view: {counts})")
    n = len(joints_world)
    idx = np.array(sorted({t for s, e in active_ranges for t in range(s, e + 1) if t < n}), dtype=int)
    if len(idx) == 0:
        idx = np.arange(n)
    c = (cams[views[0]], cams[views[1]])
    pairs = [score_pair(p1, p2, c, joints_world, idx, table_normal, table_height, cfg) for p1 in proposals[views[0]] for p2 in proposals[views[1]]]
    feasible = [p for p in pairs if p.feasible]
    if not feasible:
        reasons = sorted({p.reason for p in pairs})
        raise ContactError("contact.no_object", f"no feasible cross-view proposal pair among {len(pairs)} (rejected: {', '.join(reasons)})")
    best = max(feasible, key=lambda p: p.score)
    return Binding(views=views, chosen=best, pairs=pairs)
