"""Object models from silhouettes: a two-view visual hull of a resting object on the table plane
and the primitive fitted to it (paper App. E needs a body to simulate; the paper does not say
how it is built, so this is our design).

Visual hull. The evidence per object is its mask in each calibrated view at rest (the grasp
candidate's reference frame, before the onset). A voxel grid of pitch ``hull_voxel_m`` in the
*table frame* (origin: the object's centroid dropped onto the table plane; z = the table normal,
so z ≥ 0 is above the table; x, y any orthonormal pair) spans ± ``hull_extent_m`` around it
and 0 … ``hull_height_m`` above the table. A voxel is kept when its centre projects inside the
object's mask in every view (space carving with silhouettes). Masks are silhouettes first:
holes filled (``hull_fill_holes``: the classical masks of textured objects are ragged), then
optionally closed / eroded (``hull_close_px``, ``hull_erode_px``; off: on the benchmark 1 px of
erosion at half resolution loses 80 % of a 2 cm object's hull). Two views over-estimate: the
hull of two cones contains the object plus wedges where the cones overlap above and behind
it. Of the carved voxels, the 3D connected component (26-neighbourhood) with the most voxels
is the object; the others are ghost intersections of the two cones.

Primitive (``fit_box``). An object on a table rests on it: the box's lower face is the table
plane (z = 0). Its top (``hull_top``): going up from the table, the last layer whose area is
at least ``hull_top_area_frac`` of the median area of the layers below it (the wedges above
the object shrink as the two cones part). Its footprint axes are the principal axes of the
hull voxels' (x, y), its half extents √3 × their standard deviation along them (a uniform box
of half width a has σ = a / √3; robust to thin wedges that a min / max would follow). The box
is the model: it stands stably, a parallel-jaw grasp across a footprint axis meets flat faces,
and a lying tool or a flat eraser is a low wide box rather than the degenerate sphere-on-the-
table of the mask-area radius. Its volume (for the mass) is the box's; ``hull_volume_m3`` is
the carved voxels' volume, kept as a second figure. Measured against the synthetic ground
truth in bench/object_model_bench.py (docs/RESULTS.md, issue 12).

Frames and units: world [m]; quat_xyzw maps the box frame (centre, axes = footprint axes and
the table normal) to the world.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from howtransfer.geometry import so3
from howtransfer.geometry.camera import CameraModel


@dataclass(frozen=True)
class ObjectMasks:
    """One object's silhouettes at rest: per view its bool mask at ``scale`` of the full image
    (mask pixel = (full-res pixel + 0.5) · scale − 0.5) and the frame it is from."""

    grasp_frame: int
    masks: dict[str, np.ndarray]
    frames: dict[str, int]
    scale: float


@dataclass(frozen=True)
class HullParams:
    """Visual-hull and fit parameters (module docstring; config keys scene_geometry.hull_*)."""

    voxel_m: float = 0.003
    extent_m: float = 0.15
    height_m: float = 0.3
    erode_px: int = 0
    close_px: int = 0
    fill_holes: bool = True
    top_area_frac: float = 0.5


@dataclass(frozen=True)
class BoxModel:
    """An oriented box standing on the table: centre (3,) world [m], quat_xyzw (box → world; box
    z = the table normal), half extents (3,) [m] along the box's x, y (footprint axes, x the
    longer) and z; the carved hull's volume [m³] and voxel count."""

    grasp_frame: int
    centre_world_m: np.ndarray
    quat_xyzw: np.ndarray
    half_extents_m: np.ndarray
    hull_volume_m3: float
    n_voxels: int

    @property
    def volume_m3(self) -> float:
        return float(8.0 * np.prod(self.half_extents_m))


def table_frame(centroid_world_m: np.ndarray, normal, height_m: float) -> np.ndarray:
    """(4, 4) T_world_table: origin the centroid dropped onto the plane n·x = height, z = n."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    a = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    T = np.eye(4)
    T[:3, :3] = np.c_[a, np.cross(n, a), n]
    c = np.asarray(centroid_world_m, float)
    T[:3, 3] = c - (c @ n - height_m) * n
    return T


def silhouette(mask: np.ndarray, p: HullParams) -> np.ndarray:
    """The mask as a silhouette: closed by ``close_px`` pixels, holes filled, then eroded by
    ``erode_px`` pixels (module docstring)."""
    m = np.asarray(mask, bool)
    kernel = np.ones((3, 3), np.uint8)
    if p.close_px > 0:
        m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_CLOSE, kernel, iterations=p.close_px).astype(bool)
    if p.fill_holes:
        m = ndimage.binary_fill_holes(m)
    if p.erode_px > 0:
        m = cv2.erode(m.astype(np.uint8), kernel, iterations=p.erode_px).astype(bool)
    return m


def carve(obj: ObjectMasks, cams: dict[str, CameraModel], T_world_table: np.ndarray, p: HullParams
          ) -> tuple[np.ndarray, np.ndarray]:
    """(occupancy (nx, ny, nz) bool, voxel centres (nx, ny, nz, 3) in the table frame [m]):
    the largest connected component of the voxels inside every view's eroded mask."""
    k = int(round(p.extent_m / p.voxel_m))
    xs = (np.arange(-k, k) + 0.5) * p.voxel_m
    zs = (np.arange(int(round(p.height_m / p.voxel_m))) + 0.5) * p.voxel_m
    X, Y, Z = np.meshgrid(xs, xs, zs, indexing="ij")
    centres = np.stack([X, Y, Z], axis=-1)
    pw = centres.reshape(-1, 3) @ T_world_table[:3, :3].T + T_world_table[:3, 3]
    keep = np.ones(len(pw), bool)
    for v, m in obj.masks.items():
        if v not in cams:
            continue
        m = silhouette(m, p)
        uv = cams[v].project(pw[keep]) * obj.scale + (obj.scale - 1.0) * 0.5
        ok = np.isfinite(uv).all(axis=1)
        iu = np.full(len(uv), -1)
        iv = np.full(len(uv), -1)
        iu[ok], iv[ok] = np.round(uv[ok, 0]).astype(int), np.round(uv[ok, 1]).astype(int)
        inside = ok & (iu >= 0) & (iv >= 0) & (iu < m.shape[1]) & (iv < m.shape[0])
        hit = np.zeros(len(uv), bool)
        hit[inside] = m[iv[inside], iu[inside]]
        idx = np.flatnonzero(keep)
        keep[idx[~hit]] = False
    occ = keep.reshape(X.shape)
    if occ.any():
        lab, n = ndimage.label(occ, structure=np.ones((3, 3, 3)))
        if n > 1:
            sizes = np.bincount(lab.ravel())[1:]
            occ = lab == (1 + int(np.argmax(sizes)))
    return occ, centres


def hull_top(occ: np.ndarray, p: HullParams) -> float:
    """The object's height [m] above the table: the top of the highest layer of the hull (from
    the table up, without gaps) whose area is at least ``top_area_frac`` of the median area of
    the layers below it (module docstring: the wedges above the top shrink)."""
    area = occ.sum(axis=(0, 1)).astype(float)
    top = 0
    for k in range(len(area)):
        if area[k] == 0 or (k > 0 and area[k] < p.top_area_frac * float(np.median(area[:k]))):
            break
        top = k + 1
    return top * p.voxel_m


def fit_box(obj: ObjectMasks, cams: dict[str, CameraModel], centroid_world_m: np.ndarray, normal, height_m: float,
            p: HullParams) -> BoxModel | None:
    """The box on the table fitted to the object's visual hull (module docstring); None when
    no voxel survives carving (empty or disjoint masks)."""
    T = table_frame(centroid_world_m, normal, height_m)
    occ, centres = carve(obj, cams, T, p)
    n = int(occ.sum())
    if n == 0:
        return None
    P = centres[occ]
    xy = P[:, :2] - P[:, :2].mean(axis=0)
    w, V = np.linalg.eigh(np.cov(xy.T) if n > 2 else np.eye(2))
    ax = V[:, np.argsort(w)[::-1]]  # columns: long, short footprint axis
    if np.linalg.det(ax) < 0:
        ax[:, 1] *= -1
    uv = P[:, :2] @ ax
    mid = uv.mean(axis=0)
    half = np.sqrt(3.0) * uv.std(axis=0)  # a uniform box of half width a has std a / √3
    top = hull_top(occ, p)
    R_table_box = np.eye(3)
    R_table_box[:2, :2] = ax
    c_table = np.array([*(ax @ mid), 0.5 * top])
    R = T[:3, :3] @ R_table_box
    centre = T[:3, :3] @ c_table + T[:3, 3]
    return BoxModel(int(obj.grasp_frame), centre, so3.quat_from_matrix(R), np.array([half[0], half[1], 0.5 * top]),
                    n * p.voxel_m**3, n)
