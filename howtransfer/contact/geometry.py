"""Sparse geometry as auxiliary object-state evidence (paper App. B.6): object centroid,
point clouds and δ_t = Φ_geo(Z_depth, Z_compact, Z_motion, Z_reg).

Φ_geo (design; the paper names the terms only):

    Z_depth   confidence of the 3D support: fraction of mask pixels with a valid depth
              reading (depth backends), or exp(−(ray gap / (σ_ray·r))²) for the
              triangulated capsule;
    Z_compact exp(−(log(r_t / median r) / σ)²): the support keeps its 3D size (a rigid,
              compact entity, not the hand or a merged background blob);
    Z_motion  max(Z_move, Z_lift): logistic of the centroid displacement over a window, and
              of the height gained over the rest height (an unsupported object is held);
    Z_reg     wrist-coupled registration exp(−(Δ(o − w) / σ_c)²): the wrist-to-object
              offset stays constant over the window (the object moves rigidly with the hand);
    δ_t = min(Z_depth, Z_compact) · Z_reg · Z_motion,

i.e. confident, compact support that is displaced or lifted *and* moves with the wrist.
A thrown or dropped object is displaced but not coupled; a resting object is coupled to a
resting hand but not displaced: both give δ ≈ 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.contact.config import SceneGeometryConfig
from howtransfer.contact.cues import fill_nan, logistic, smooth
from howtransfer.contact.decode import frames
from howtransfer.geometry.camera import CameraModel


@dataclass(frozen=True)
class ObjectGeometry:
    """Geometry of the bound object over T frames.

    backend: "depth" | "capsule" | "da3"; centroid_world (T, 3) [m] (fused o_t);
    radius_m (T,); z_* and delta (T,) in [0, 1]; object_cloud (N, 3) world [m] at the rest
    frame ``rest_frame``; clearance_cloud (M, 3) world [m]; keyframes: frames with depth.
    """

    backend: str
    centroid_world: np.ndarray
    radius_m: np.ndarray
    z_depth: np.ndarray
    z_compact: np.ndarray
    z_motion: np.ndarray
    z_reg: np.ndarray
    delta: np.ndarray
    object_cloud: np.ndarray
    clearance_cloud: np.ndarray
    rest_frame: int
    keyframes: list[int]


def backproject(cam: CameraModel, mask: np.ndarray, depth_mm: np.ndarray, mask_scale: float, depth_max_m: float) -> tuple[np.ndarray, float]:
    """Mask pixels with a valid depth -> (N, 3) world points [m] and the valid fraction.

    mask at ``mask_scale`` of the full image; depth_mm (H, W) uint16 full resolution, 0 = none.
    """
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return np.zeros((0, 3)), 0.0
    u = np.clip(((xs + 0.5) / mask_scale - 0.5).round().astype(int), 0, depth_mm.shape[1] - 1)
    v = np.clip(((ys + 0.5) / mask_scale - 0.5).round().astype(int), 0, depth_mm.shape[0] - 1)
    z = depth_mm[v, u].astype(np.float64) / 1000.0
    ok = (z > 0) & (z < depth_max_m)
    if not ok.any():
        return np.zeros((0, 3)), 0.0
    xn = cam.undistort_normalized(np.c_[u[ok], v[ok]].astype(np.float64))
    pc = np.c_[xn * z[ok, None], z[ok]]
    pw = pc @ cam.T_world_camera[:3, :3].T + cam.T_world_camera[:3, 3]
    return pw, float(ok.mean())


def sphere_points(center: np.ndarray, radius: float, n: int) -> np.ndarray:
    """(n, 3) Fibonacci-sphere samples of a sphere [m] (the capsule's object cloud)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    d = np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]
    return np.asarray(center) + radius * d


def table_patch(center: np.ndarray, extent: float, n: int, normal, height: float) -> np.ndarray:
    """(≈n, 3) grid of the table plane n·x = height around ``center`` [m]."""
    nrm = np.asarray(normal, dtype=np.float64)
    nrm = nrm / np.linalg.norm(nrm)
    a = np.cross(nrm, [1.0, 0, 0] if abs(nrm[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(nrm, a)
    k = max(2, int(np.sqrt(n)))
    s = np.linspace(-extent, extent, k)
    uu, vv = np.meshgrid(s, s)
    base = np.asarray(center) - (np.dot(nrm, center) - height) * nrm
    return base + uu.reshape(-1, 1) * a + vv.reshape(-1, 1) * b


def _windowed_diff(x: np.ndarray, k: int) -> np.ndarray:
    """‖x[t + k/2] − x[t − k/2]‖ with clamped ends; x (T, 3)."""
    T = len(x)
    h = max(1, k // 2)
    lo = np.clip(np.arange(T) - h, 0, T - 1)
    hi = np.clip(np.arange(T) + h, 0, T - 1)
    return np.linalg.norm(x[hi] - x[lo], axis=1)


def object_state(
    centroid_world: np.ndarray,
    radius: np.ndarray,
    z_depth: np.ndarray,
    wrist_pos: np.ndarray,
    fps: float,
    table_normal,
    table_height: float,
    cfg: SceneGeometryConfig,
) -> dict[str, np.ndarray]:
    """Φ_geo terms and δ from the fused object centroid o_t (T, 3) [m] (NaN unknown),
    radius (T,) [m], Z_depth (T,), wrist positions (T, 3) [m]."""
    T = len(centroid_world)
    o = np.stack([smooth(centroid_world[:, k], frames(cfg.displacement_window_s, fps)) for k in range(3)], axis=1)
    known = np.isfinite(centroid_world).all(axis=1)
    w = np.stack([fill_nan(wrist_pos[:, k]) for k in range(3)], axis=1)
    k = frames(cfg.displacement_window_s, fps)
    if not known.any() or not np.isfinite(w).all():
        z = np.zeros(T)
        return {"z_depth": z, "z_compact": z, "z_motion": z, "z_reg": z, "delta": z, "centroid": o}
    disp = _windowed_diff(o, k)
    height = o @ (np.asarray(table_normal) / np.linalg.norm(table_normal)) - table_height
    rest = np.nanpercentile(height[known], 10)
    z_move = logistic(disp, cfg.move_mid_m, cfg.logistic_scale_rel * cfg.move_mid_m)
    z_lift = logistic(height - rest, cfg.lift_mid_m, cfg.logistic_scale_rel * cfg.lift_mid_m)
    drift = _windowed_diff(o - w, k)
    z_reg = np.exp(-((drift / cfg.coupling_sigma_m) ** 2))
    r = fill_nan(radius)
    r_med = np.nanmedian(r) if np.isfinite(r).any() else np.nan
    z_compact = np.exp(-((np.log(np.clip(r / r_med, 1e-3, None)) / cfg.compact_sigma) ** 2)) if np.isfinite(r_med) else np.zeros(T)
    z_motion = np.maximum(z_move, z_lift)
    zd = np.nan_to_num(z_depth)
    delta = np.minimum(zd, np.nan_to_num(z_compact)) * z_reg * z_motion
    delta[~known] = 0.0
    return {"z_depth": zd, "z_compact": np.nan_to_num(z_compact), "z_motion": np.nan_to_num(z_motion), "z_reg": np.nan_to_num(z_reg), "delta": np.nan_to_num(delta), "centroid": o}


def capsule_confidence(ray_gap: np.ndarray, radius: np.ndarray, cfg: SceneGeometryConfig) -> np.ndarray:
    """Z_depth of the triangulated capsule: exp(−(gap / (σ_ray·r))²); 0 where unknown."""
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.exp(-((ray_gap / (cfg.ray_sigma_rel * radius)) ** 2))
    return np.nan_to_num(z)


def rest_frame(centroid_world: np.ndarray, z_motion: np.ndarray) -> int:
    """A frame where the object rests (least motion among known frames, earliest on ties)."""
    known = np.isfinite(centroid_world).all(axis=1)
    if not known.any():
        return 0
    zm = np.where(known, z_motion, np.inf)
    return int(np.argmin(zm))


def clouds(centroid: np.ndarray, radius: float, rest_points: np.ndarray | None, normal, height: float, cfg: SceneGeometryConfig) -> tuple[np.ndarray, np.ndarray]:
    """(object cloud, clearance cloud) [m]: measured points at the rest frame when there are
    any (depth), else a sphere of the capsule radius; clearance = table patch around it."""
    rng = np.random.default_rng(0)
    if rest_points is not None and len(rest_points) >= 8:
        pts = rest_points
        if len(pts) > cfg.cloud_points:
            pts = pts[rng.choice(len(pts), cfg.cloud_points, replace=False)]
    else:
        pts = sphere_points(centroid, radius, cfg.cloud_points)
    clear = table_patch(centroid, cfg.clearance_extent_m, cfg.clearance_points, normal, height)
    return pts.astype(np.float64), clear


@dataclass(frozen=True)
class BoundObjectCloud:
    """The object a grasp candidate bound at its rest place: the candidate's grasp frame t_g,
    its centroid (3,) and radius [m] at rest, and a sphere cloud (n, 3) of that size, world [m]."""

    grasp_frame: int
    centroid_m: np.ndarray
    radius_m: float
    points_m: np.ndarray


def bound_object_clouds(candidates, cfg: SceneGeometryConfig) -> list[BoundObjectCloud]:
    """One cloud per bound grasp candidate (objects with grasp_frame, centroid_world_m [m],
    radius_m and reason, "" when bound; see howtransfer.contact.scene_geometry.BoundCandidate).
    Each manipulated object gets its own cloud where it rested before its grasp, so a
    multi-object demo's later segments are not refined against the first object's place."""
    out = []
    for it in candidates:
        c, r = np.asarray(it.centroid_world_m, dtype=np.float64), float(it.radius_m)
        if it.reason or not np.isfinite(c).all() or not np.isfinite(r) or r <= 0:
            continue
        out.append(BoundObjectCloud(int(it.grasp_frame), c, r, sphere_points(c, r, cfg.cloud_points)))
    return out
