"""Classical class-agnostic object proposals per view (paper App. B.4, offline backend).

Evidence maps, all at the proposal scale (``cfg.scale`` of the full image):

- actor-negative region: convex hull of the projected hand keypoints plus a forearm
  rectangle, dilated (:func:`hand_hull_mask`);
- background model B: per-pixel median over sampled frames with the actor region masked out;
- table support: the other view's background warped into this view through the table
  plane; pixels where it agrees are table, and their colours form the table colour model
  (works for flat and textured tables); a pixel is *object-coloured* when its colour is
  not in that model, and *off-plane* when the plane warp disagrees;
- recorded depth (when present): points higher than ``depth_min_height_m`` over the table;
- scene change: |I_t − B| in Lab, outside the actor region.

Static proposals are components of off-plane ∧ object-coloured pixels of B (or depth
support); dynamic proposals are components of changed ∧ object-coloured pixels at seed
frames inside the hand-active ranges, near the hand (hand-approach seeding).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from howtransfer.contact import rle
from howtransfer.contact.config import ObjectProposalsConfig
from howtransfer.contact.cues import MIDDLE_MCP, WRIST
from howtransfer.geometry.camera import CameraModel

_BINS = 256


@dataclass(frozen=True)
class Proposal:
    """One class-agnostic mask proposal of one view.

    kind: "static" (from the background) or "dynamic" (scene change at ``frame``);
    mask_rle: COCO RLE at proposal scale, shape ``mask_shape`` (h, w);
    box: x0, y0, x1, y1 [px, full resolution]; centroid_px: (u, v) full resolution;
    area_px: full-resolution area [px²]; solidity: area / convex hull area;
    actor_overlap: fraction of the mask inside the dilated hand hull at ``frame``;
    change: fraction of the mask that changes against B at some seed frame.
    """

    view: str
    index: int
    kind: str
    frame: int
    mask_rle: list[int]
    mask_shape: tuple[int, int]
    box: tuple[float, float, float, float]
    centroid_px: tuple[float, float]
    area_px: float
    solidity: float
    actor_overlap: float
    change: float

    def mask(self) -> np.ndarray:
        return rle.decode(self.mask_rle, self.mask_shape)


@dataclass(frozen=True)
class ViewModel:
    """Static per-view models at proposal scale: background RGB (h, w, 3) uint8, its Lab,
    table colour lookup (256³ bool would be large: a (B, B, B) bin table), off-plane mask."""

    background: np.ndarray
    background_lab: np.ndarray
    table_bins: np.ndarray
    bin_width: float
    off_plane: np.ndarray
    scale: float


def hand_hull_mask(keypoints_px: np.ndarray | None, shape: tuple[int, int], scale: float, cfg: ObjectProposalsConfig) -> np.ndarray:
    """(21, 2) full-res keypoints (NaN allowed) -> (h, w) bool actor region at ``scale``.

    Convex hull of the keypoints ∪ a forearm rectangle from the wrist, away from the middle
    MCP, ``forearm_length_rel`` × palm length long and one palm length wide; dilated by
    ``hand_dilate_rel`` × hand size.
    """
    m = np.zeros(shape, np.uint8)
    if keypoints_px is None:
        return m.astype(bool)
    k = np.asarray(keypoints_px, dtype=np.float64) * scale
    ok = np.isfinite(k).all(axis=1)
    if ok.sum() < 3:
        return m.astype(bool)
    pts = k[ok]
    size = float(np.linalg.norm(pts.max(0) - pts.min(0)))
    r = max(1, int(round(cfg.hand_dilate_rel * size)))
    polys = [cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2)]
    if ok[WRIST] and ok[MIDDLE_MCP]:
        w, mc = k[WRIST], k[MIDDLE_MCP]
        palm = float(np.linalg.norm(mc - w))
        if palm > 1e-6:
            d = (w - mc) / palm
            nrm = np.array([-d[1], d[0]]) * palm * 0.5
            end = w + d * palm * cfg.forearm_length_rel
            polys.append(np.array([w + nrm, w - nrm, end - nrm, end + nrm], dtype=np.float32))
    # dilation by a disc of radius r = Minkowski sum of each convex polygon with the disc:
    # the polygon plus its outline drawn 2r+1 thick (round caps); ~20x faster than cv2.dilate
    for poly in polys:
        q = np.round(poly).astype(np.int32)
        cv2.fillConvexPoly(m, q, 1)
        cv2.polylines(m, [q], True, 1, thickness=2 * r + 1, lineType=cv2.LINE_8)
    return m.astype(bool)


def to_lab(rgb: np.ndarray) -> np.ndarray:
    """uint8 RGB -> float32 Lab (OpenCV 8-bit scaling, each channel in [0, 255])."""
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2LAB).astype(np.float32)


def resize(img: np.ndarray, scale: float, nearest: bool = False) -> np.ndarray:
    if scale == 1.0:
        return img
    h, w = img.shape[:2]
    size = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
    return cv2.resize(img, size, interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)


def background_model(frames: Sequence[np.ndarray], actor_masks: Sequence[np.ndarray]) -> np.ndarray:
    """Median of frames (h, w, 3) uint8 over samples where the pixel is not actor; a pixel
    always covered by the actor takes the plain median. (Sort-based masked median on the
    uint8 samples, each pixel's samples contiguous: the actor samples sort last as 255; a
    real 255 sorts among them, but the first k sorted values are still the k valid ones.
    ~3x faster than sorting float32 along the frame axis, same bytes.)"""
    stack = np.stack(frames)
    act = np.stack(actor_masks)
    n = len(stack)
    masked = np.ascontiguousarray(np.moveaxis(np.where(act[..., None], np.uint8(255), stack), 0, -1))
    masked.sort(axis=-1, kind="stable")  # a radix sort for uint8
    k = (n - act.sum(0))[..., None].repeat(3, axis=-1)  # valid samples per pixel
    lo = np.take_along_axis(masked, np.clip((k - 1) // 2, 0, n - 1)[..., None], -1)[..., 0].astype(np.float32)
    hi = np.take_along_axis(masked, np.clip(k // 2, 0, n - 1)[..., None], -1)[..., 0].astype(np.float32)
    bg = 0.5 * (lo + hi)
    none = k == 0
    if none.any():
        bg[none] = np.median(stack[:, none].astype(np.float32), axis=0)
    return np.clip(bg, 0, 255).astype(np.uint8)


def pixel_rays(cam: CameraModel, shape: tuple[int, int], scale: float) -> tuple[np.ndarray, np.ndarray]:
    """World rays (origins (N, 3), unit directions (N, 3)) of every pixel of an (h, w) image
    at ``scale``, row-major: computed once per view and shared by :func:`plane_warp_maps`
    and :func:`work_area` (undistorting every pixel is the expensive part)."""
    h, w = shape
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    uv = np.c_[uu.ravel(), vv.ravel()].astype(np.float64) / scale
    return cam.ray_world(uv)


def _plane_hits(rays: tuple[np.ndarray, np.ndarray], normal: np.ndarray, height) -> tuple[np.ndarray, np.ndarray]:
    """Points where the rays meet the plane n·x = height, and which rays meet it ahead."""
    o, d = rays
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (float(height) - o @ normal) / (d @ normal)
    ok = np.isfinite(lam) & (lam > 0)
    return o + d * np.where(ok, lam, 0.0)[:, None], ok


def plane_warp_maps(cam_dst: CameraModel, cam_src: CameraModel, shape: tuple[int, int], scale: float, normal, height,
                    rays: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each pixel of ``cam_dst`` (at ``scale``), the ``cam_src`` pixel (at ``scale``) that
    sees the same point of the table plane n·x = height. Returns (map_x, map_y, valid).
    rays: :func:`pixel_rays` of ``cam_dst`` when already computed."""
    h, w = shape
    pts, valid = _plane_hits(rays if rays is not None else pixel_rays(cam_dst, shape, scale), np.asarray(normal, dtype=np.float64), height)
    uv_src = cam_src.project(pts) * scale
    valid &= np.isfinite(uv_src).all(axis=1)
    mx = np.where(valid, uv_src[:, 0], -1).reshape(h, w).astype(np.float32)
    my = np.where(valid, uv_src[:, 1], -1).reshape(h, w).astype(np.float32)
    valid &= (mx.ravel() >= 0) & (mx.ravel() <= w - 1) & (my.ravel() >= 0) & (my.ravel() <= h - 1)
    return mx, my, valid.reshape(h, w)


def work_area(cam: CameraModel, shape: tuple[int, int], scale: float, normal, height, wrist_world: np.ndarray, reach_m: float,
              rays: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(h, w) bool at ``scale``: pixels whose ray meets the table plane n·x = height within
    ``reach_m`` of the wrist path's foot points (wrist_world (T, 3) [m], NaN allowed).
    The table colour model is learnt here only: far-away uniform surfaces (a wall, the sky)
    also agree under the plane warp by coincidence and would make objects of their colour
    look like table. rays: :func:`pixel_rays` of ``cam`` when already computed."""
    h, w = shape
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    pts, ok = _plane_hits(rays if rays is not None else pixel_rays(cam, shape, scale), n, height)
    wp = np.asarray(wrist_world, dtype=np.float64)
    wp = wp[np.isfinite(wp).all(axis=1)]
    if len(wp) == 0:
        return ok.reshape(h, w)
    wp = wp[:: max(1, len(wp) // 64)]
    feet = wp - ((wp @ n) - float(height))[:, None] * n
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(feet).query(pts, k=1)
    return (ok & (dist <= reach_m)).reshape(h, w)


def _lab_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1)


def build_view_model(bg_rgb: np.ndarray, other_bg_rgb: np.ndarray | None, warp: tuple | None, cfg: ObjectProposalsConfig, scale: float, depth_support: np.ndarray | None = None, work: np.ndarray | None = None) -> ViewModel:
    """Table colour model and off-plane map of one view from both backgrounds.

    warp: (map_x, map_y, valid) from :func:`plane_warp_maps` (this view <- other view).
    Without a second view or warp, the whole background seeds the colour model from its
    dominant colours (pixels within ``color_threshold`` of the median colour). ``work``:
    optional (h, w) bool work area (:func:`work_area`) the colour model is restricted to.
    """
    lab = to_lab(cv2.GaussianBlur(bg_rgb, (3, 3), 0))
    if other_bg_rgb is not None and warp is not None:
        mx, my, valid = warp
        other = to_lab(cv2.GaussianBlur(other_bg_rgb, (3, 3), 0))
        warped = cv2.remap(other, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        agree = valid & (_lab_dist(lab, warped) < cfg.color_threshold)
        off_plane = valid & ~agree
    else:
        agree = _lab_dist(lab, np.median(lab.reshape(-1, 3), axis=0)) < cfg.color_threshold
        off_plane = ~agree
    agree = cv2.erode(agree.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if work is not None and (agree & work).sum() >= 0.01 * agree.size:
        agree &= work  # the table colour model is learnt where the hand works (see work_area)
    bw = cfg.color_threshold
    nb = int(np.ceil(_BINS / bw))
    bins = np.zeros((nb, nb, nb), bool)
    if agree.any():
        idx = np.clip((lab[agree] / bw).astype(int), 0, nb - 1)
        counts = np.zeros((nb, nb, nb), np.int64)
        np.add.at(counts, (idx[:, 0], idx[:, 1], idx[:, 2]), 1)
        bins = counts >= max(3, int(cfg.table_bin_min_rel * agree.sum()))  # small flat objects agree under the plane warp too: rare colours are not table
        from scipy.ndimage import binary_dilation  # here: a no-op run imports no scipy

        bins = binary_dilation(bins, iterations=1)  # neighbouring colour bins count as table (shading)
    if depth_support is not None:
        off_plane = off_plane | depth_support
    return ViewModel(background=bg_rgb, background_lab=lab, table_bins=bins, bin_width=bw, off_plane=off_plane, scale=scale)


def object_coloured(vm: ViewModel, lab: np.ndarray) -> np.ndarray:
    """(h, w) bool: colour not in the table colour model (lab: Lab of an 8-bit image, as
    :func:`to_lab` gives; integer-valued, so per-channel bin lookups are exact)."""
    nb = vm.table_bins.shape[0]
    if not vm.table_bins.any():
        return np.ones(lab.shape[:2], bool)
    q = lab.astype(np.uint8)
    b = np.minimum((np.arange(256) / vm.bin_width).astype(np.intp), nb - 1)  # bin of each 8-bit value
    idx = np.take(b * (nb * nb), q[..., 0])
    idx += np.take(b * nb, q[..., 1])
    idx += np.take(b, q[..., 2])
    return ~np.take(vm.table_bins.ravel(), idx)


def changed(vm: ViewModel, lab: np.ndarray, cfg: ObjectProposalsConfig) -> np.ndarray:
    """(h, w) bool scene change against the background model (squared Lab distance; exact
    in float32 for 8-bit Lab)."""
    d = cv2.absdiff(np.ascontiguousarray(lab, np.float32), np.ascontiguousarray(vm.background_lab, np.float32))
    d2 = cv2.transform(cv2.multiply(d, d), np.ones((1, 3), np.float32))
    return d2.reshape(lab.shape[:2]) > cfg.change_threshold**2


def clean(mask: np.ndarray) -> np.ndarray:
    """Open then close with a 3×3 kernel and fill holes of components."""
    k = np.ones((3, 3), np.uint8)
    m = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, k)
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k, iterations=2)
    return m.astype(bool)


def components(mask: np.ndarray, min_area: float, max_area: float) -> list[np.ndarray]:
    """Connected components (8-connected) with area in [min_area, max_area] (scaled px²)."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return [lab == i for i in range(1, n) if min_area <= stats[i, cv2.CC_STAT_AREA] <= max_area]


def object_foreground(vm: ViewModel, lab: np.ndarray, actor: np.ndarray, cfg: ObjectProposalsConfig) -> np.ndarray:
    """Per-frame object support: object-coloured ∧ (changed ∨ static off-plane), minus actor."""
    fg = object_coloured(vm, lab) & (changed(vm, lab, cfg) | vm.off_plane)
    return clean(fg & ~actor)


def _make(view: str, index: int, kind: str, frame: int, mask: np.ndarray, scale: float, actor: np.ndarray | None, change: float) -> Proposal:
    ys, xs = np.nonzero(mask)
    area = float(len(xs))
    hull = cv2.convexHull(np.c_[xs, ys].astype(np.int32))
    hull_area = max(float(cv2.contourArea(hull)), area * 0.5, 1.0)
    inv = 1.0 / scale
    ov = float((mask & actor).sum() / area) if actor is not None else 0.0
    return Proposal(
        view=view,
        index=index,
        kind=kind,
        frame=frame,
        mask_rle=rle.encode(mask),
        mask_shape=mask.shape,
        box=(float(xs.min() * inv), float(ys.min() * inv), float((xs.max() + 1) * inv), float((ys.max() + 1) * inv)),
        centroid_px=(float((xs.mean() + 0.5) * inv - 0.5), float((ys.mean() + 0.5) * inv - 0.5)),
        area_px=area * inv * inv,
        solidity=min(1.0, area / hull_area),
        actor_overlap=ov,
        change=change,
    )


def propose_view(view: str, vm: ViewModel, seeds: Sequence[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]], cfg: ObjectProposalsConfig) -> list[Proposal]:
    """Proposals of one view.

    seeds: (frame, rgb at proposal scale, actor mask, hand box (4,) at proposal scale or
    None) for seed frames inside hand-active ranges.
    """
    s2 = vm.scale**2
    h, w = vm.off_plane.shape
    min_a, max_a = cfg.min_area_px * s2, cfg.max_area_rel * h * w
    out: list[Proposal] = []
    seed_data = []
    for f, rgb, actor, hbox in seeds:
        lab = to_lab(rgb)
        seed_data.append((f, lab, actor, hbox, changed(vm, lab, cfg) & ~actor))
    union_change = np.zeros((h, w), bool)
    for *_, ch in seed_data:
        union_change |= ch
    static = clean(vm.off_plane & object_coloured(vm, vm.background_lab))
    for m in components(static, min_a, max_a):
        chg = float((m & union_change).sum() / m.sum())
        out.append(_make(view, len(out), "static", -1, m, vm.scale, None, chg))
    for f, lab, actor, hbox, ch in seed_data:
        fg = clean(object_coloured(vm, lab) & ch)
        if hbox is not None:
            x0, y0, x1, y1 = hbox
            size = max(x1 - x0, y1 - y0)
            pad = cfg.approach_roi_rel * size
            roi = np.zeros((h, w), bool)
            roi[max(0, int(y0 - pad)) : int(y1 + pad) + 1, max(0, int(x0 - pad)) : int(x1 + pad) + 1] = True
            fg &= roi
        for m in components(fg, min_a, max_a):
            out.append(_make(view, len(out), "dynamic", int(f), m, vm.scale, actor, 1.0))
    return out


def hand_box(keypoints_px: np.ndarray | None, scale: float) -> np.ndarray | None:
    """(21, 2) full-res keypoints -> (4,) box at ``scale`` or None."""
    if keypoints_px is None:
        return None
    k = np.asarray(keypoints_px, dtype=np.float64)
    ok = np.isfinite(k).all(axis=1)
    if ok.sum() < 3:
        return None
    k = k[ok] * scale
    return np.r_[k.min(0), k.max(0)]


def seed_frames(active_ranges: Sequence[tuple[int, int]], n_frames: int, per_range: int) -> list[int]:
    """Evenly spaced seed frames inside each hand-active range (endpoints included)."""
    out: set[int] = set()
    for s, e in active_ranges:
        out.update(int(round(x)) for x in np.linspace(s, e, max(2, per_range)))
    return sorted(f for f in out if 0 <= f < n_frames)


def background_indices(n_frames: int, k: int) -> list[int]:
    """Frames sampled uniformly over the video for the background model."""
    return sorted({int(round(x)) for x in np.linspace(0, n_frames - 1, min(k, n_frames))})
