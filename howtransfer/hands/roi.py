"""Regions of interest for small hands (issue 14): where to look when the full frame finds no hand.

MediaPipe's palm detector sees the whole frame at 192 x 192: in a 1280 x 720 view a 45 px hand
becomes 7 px and is missed. Cropping a region a few hands wide and scaling it up to
``roi_input_px`` gives the detector a hand a third of its input. Two kinds of region:

- the previous frames' hand box (expanded ``roi_scale`` times for a small hand, ``roi_scale_large``
  for a large one; Hands2DConfig.region_scales), while the hand was seen at most
  ``roi_memory`` frames ago;
- the work area: the part of the table both views see (from the calibration and the table plane),
  up to ``height_m`` above it, split into overlapping tiles about ``tile_hands`` expected hand
  sizes wide (the expected size: a 0.18 m hand at the work area's median depth).

Boxes are (x0, y0, x1, y1) in raw pixels of the full frame.
"""

from __future__ import annotations

import numpy as np

from howtransfer.geometry.camera import CameraModel

HAND_LENGTH_M = 0.18  # wrist to fingertip of an adult hand


def _plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def work_area(cameras: dict[str, CameraModel], table_normal, table_height, *, extent_m: float = 0.8,
              height_m: float = 0.4, grid: int = 33) -> dict[str, tuple[np.ndarray, float]]:
    """{view: (box (4,) [px], expected hand size [px])} of the table region both views see.

    The region is searched on a grid of +-``extent_m`` around the mean of the points where the
    views' optical axes meet the table plane n.x = table_height, at the plane and ``height_m``
    above; views where no grid point is seen by every view are left out. Without a table plane
    (None) the result is empty.
    """
    if table_normal is None or table_height is None or len(cameras) < 1:
        return {}
    n = np.asarray(table_normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    h = float(table_height)
    hits = []
    for cam in cameras.values():
        c, axis = cam.center_world, cam.T_world_camera[:3, 2]
        denom = float(axis @ n)
        if abs(denom) < 1e-6:
            continue
        s = (h - float(c @ n)) / denom
        if s > 0:
            hits.append(c + s * axis)
    if not hits:
        return {}
    centre = np.mean(hits, axis=0)
    u, w = _plane_basis(n)
    g = np.linspace(-extent_m, extent_m, grid)
    gu, gw = np.meshgrid(g, g)
    base = centre + gu.reshape(-1, 1) * u + gw.reshape(-1, 1) * w
    pts = np.concatenate([base, base + height_m * n])
    seen = np.ones(len(pts), dtype=bool)
    uv = {}
    for v, cam in cameras.items():
        z = cam.to_camera(pts)[:, 2]
        p = cam.project(pts)
        W, H = cam.image_size
        with np.errstate(invalid="ignore"):
            inside = (z > 0.05) & np.isfinite(p).all(axis=1) & (p[:, 0] >= 0) & (p[:, 0] <= W - 1) & (p[:, 1] >= 0) & (
                p[:, 1] <= H - 1)
        seen &= inside
        uv[v] = (p, z)
    out = {}
    if seen.sum() < 4:
        return out
    for v, cam in cameras.items():
        p, z = uv[v]
        hand_px = float(cam.K[0, 0] * HAND_LENGTH_M / np.median(z[seen]))
        W, H = cam.image_size
        lo = np.clip(p[seen].min(axis=0) - hand_px, 0, [W - 1, H - 1])
        hi = np.clip(p[seen].max(axis=0) + hand_px, 0, [W - 1, H - 1])
        out[v] = (np.array([lo[0], lo[1], hi[0], hi[1]]), hand_px)
    return out


def tiles(box: np.ndarray, side_px: float, overlap: float = 0.25) -> list[np.ndarray]:
    """Overlapping square-ish tiles of about ``side_px`` covering ``box`` (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = (float(b) for b in box)
    out = []
    step = max(1.0, side_px * (1.0 - overlap))
    nx = max(1, int(np.ceil(max(0.0, (x1 - x0) - side_px) / step)) + 1)
    ny = max(1, int(np.ceil(max(0.0, (y1 - y0) - side_px) / step)) + 1)
    sx = min(side_px, x1 - x0)
    sy = min(side_px, y1 - y0)
    for j in range(ny):
        for i in range(nx):
            a = x0 + (0 if nx == 1 else i * ((x1 - x0) - sx) / (nx - 1))
            b = y0 + (0 if ny == 1 else j * ((y1 - y0) - sy) / (ny - 1))
            out.append(np.array([a, b, a + sx, b + sy]))
    return out


def around(box: np.ndarray, scale: float, min_px: float, image_size: tuple[int, int]) -> np.ndarray:
    """A square region ``scale`` times the larger side of ``box`` (at least ``min_px``) around its
    centre, shifted inside the image where it fits."""
    W, H = image_size
    c = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
    side = max(min_px, scale * max(box[2] - box[0], box[3] - box[1]))
    side = min(side, W, H)
    lo = np.clip(c - side / 2, 0, [W - side, H - side])
    return np.array([lo[0], lo[1], lo[0] + side, lo[1] + side])
