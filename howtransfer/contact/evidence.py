"""Frame-wise evidence (paper App. B.3, B.7, B.8): proximity α, motion coupling μ,
breaker ξ, the three positive branches and χ_t = (1 − B(ξ_t))·max(F_hand, F_motion, F_geo).

Designs (the paper names the inputs only; every constant is in EvidenceConfig):

- α (B.3): per view, d = distance [px] from the nearest projected fingertip to the object
  mask, over the object size √(reference area); α_n = 1 at ≤ near, 0 at ≥ far, linear in
  between; plus a 3D estimate from the fingertips to the capsule surface (centroid, median
  radius), 1 at ≤ proximity_near_m, 0 at ≥ proximity_far_m. Fuse_n = mean of the valid
  estimates (2D views and 3D); a single valid estimate counts with ``single_view_discount``.
- μ = Φ_motion (B.7), per view, from hand-side flow u_h and object-side flow u_o:
  Z_dir = max(0, cos∠(u_h, u_o)), Z_mag = min(|u_h|, |u_o|)/max(|u_h|, |u_o|),
  Z_sup = fraction of object pixels moving with u_o, Z_obj = σ((|u_o| − m)/0.3m);
  μ_n = Z_obj·(Z_dir·Z_mag·Z_sup)^(1/3) (object motion gated by agreement), μ = max_n μ_n.
- ξ = Φ_break (B.7) = max(Z_release, Z_decouple, Z_actor, Z_incons) (any one breaks):
  Z_release = σ(separation speed of fingertips and object surface)·(1 − κ);
  Z_decouple = σ(wrist speed)·(1 − object motion) (the hand moves, the object does not);
  Z_actor = σ(mask fraction inside the actor hull, min over views) (the track is the hand);
  Z_incons = σ(centroid-ray gap / radius) (the two views disagree).
- Branches (B.8), soft AND = min of calibrated cues:
  F_hand = min(σ_κ(κ), ν, α), F_motion = min(μ, α), F_geo = min(δ, α).
- Z_actor (breaker): the track has become the actor = its mask lies wholly in the hand /
  forearm hull *and* has grown beyond the object's reference area (``actor_growth_mid``), in
  every view. Overlap alone fired during every grasp of a small object (the dilated hull
  covers a held object) and vetoed true contacts.
- B(ξ) = smoothstep((ξ − lo)/(hi − lo)): 0 for weak breakers, 1 for strong ones.
Breakers only multiply χ down; nothing here can raise χ above its positive branches.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from howtransfer.contact.config import EvidenceConfig
from howtransfer.contact.cues import FINGERTIPS, fill_nan, logistic, smooth
from howtransfer.contact.decode import frames, rolling_mean
from howtransfer.geometry.camera import CameraModel

# Logistic widths of the breaker and motion terms (design), relative to their midpoints in EvidenceConfig:
SPEED_WIDTH_REL = 0.3  # flow / separation / wrist speeds: a soft step over about ±30 % of the midpoint
ACTOR_OVERLAP_WIDTH = 0.01  # mask fraction inside the hand hull: a near-hard step (only "wholly inside" fires)
GROWTH_WIDTH_REL = 0.1  # mask area over the reference: ±10 % around the growth cap
INCONS_WIDTH_REL = 0.25  # centroid-ray gap / radius: a soft step over ±25 % of the midpoint


def smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((np.asarray(x, dtype=np.float64) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def proximity_view(cam: CameraModel, joints_world: np.ndarray, masks: list[np.ndarray | None], mask_scale: float, ref_area_px: float, cfg: EvidenceConfig) -> np.ndarray:
    """α_n (T,) of one view (NaN where the hand or mask is missing).

    joints_world (T, 21, 3) [m]; masks: T (h, w) bool at ``mask_scale`` or None;
    ref_area_px: reference object area [px², full resolution].
    """
    T = len(joints_world)
    out = np.full(T, np.nan)
    size = np.sqrt(max(ref_area_px, 1.0))
    tips_all = joints_world[:, list(FINGERTIPS)]
    ok = np.isfinite(tips_all).all(axis=(1, 2))
    uv_all = np.full(tips_all.shape[:2] + (2,), np.nan)
    if ok.any():
        uv_all[ok] = (cam.project(tips_all[ok].reshape(-1, 3)) * mask_scale).reshape(-1, len(FINGERTIPS), 2)
    # α is 0 beyond proximity_far_rel: the distance transform is needed only that far around
    # the mask (chamfer distances inside a box containing the mask are those of the frame)
    pad = int(np.ceil(cfg.proximity_far_rel * size * mask_scale)) + 2
    for t in range(T):
        m = masks[t]
        if m is None or not ok[t]:
            continue
        bx, by, bw, bh = cv2.boundingRect(m.view(np.uint8))
        if bw == 0 or bh == 0:
            continue
        h, w = m.shape
        x0, y0, x1, y1 = max(0, bx - pad), max(0, by - pad), min(w, bx + bw + pad), min(h, by + bh + pad)
        dt = cv2.distanceTransform((~m[y0:y1, x0:x1]).astype(np.uint8), cv2.DIST_L2, 3)
        ds = []
        for u, v in uv_all[t]:
            if not np.isfinite([u, v]).all():
                continue
            ui, vi = int(round(u)), int(round(v))
            cu, cv_ = int(np.clip(ui, 0, w - 1)), int(np.clip(vi, 0, h - 1))
            if not (x0 <= cu < x1 and y0 <= cv_ < y1):
                ds.append(np.inf)  # farther than pad from the mask: α = 0
                continue
            off = np.hypot(max(0, -ui, ui - w + 1), max(0, -vi, vi - h + 1))  # outside the image: to its border
            ds.append(off + dt[cv_ - y0, cu - x0])
        if ds:
            d_rel = min(ds) / mask_scale / size
            out[t] = np.clip((cfg.proximity_far_rel - d_rel) / (cfg.proximity_far_rel - cfg.proximity_near_rel), 0.0, 1.0)
    return out


def fuse_views(per_view: list[np.ndarray], discount: float) -> np.ndarray:
    """Fuse_n: mean over valid estimates; a single valid estimate × discount; none -> 0."""
    a = np.stack(per_view)
    valid = np.isfinite(a)
    n = valid.sum(0)
    mean = np.where(valid, a, 0.0).sum(0) / np.maximum(n, 1)
    return np.where(n >= 2, mean, np.where(n == 1, mean * discount, 0.0))


def motion_view(hand_flow: np.ndarray, obj_flow: np.ndarray, obj_support: np.ndarray, cfg: EvidenceConfig) -> np.ndarray:
    """μ_n (T,) from (T, 2) flows [px/frame] and support (T,)."""
    mh = np.linalg.norm(hand_flow, axis=1)
    mo = np.linalg.norm(obj_flow, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(hand_flow * obj_flow, axis=1) / (mh * mo)
        z_mag = np.minimum(mh, mo) / np.maximum(mh, mo)
    z_dir = np.clip(np.nan_to_num(cos), 0.0, 1.0)
    z_mag = np.nan_to_num(z_mag)
    z_obj = np.nan_to_num(logistic(mo, cfg.motion_mid_px, SPEED_WIDTH_REL * cfg.motion_mid_px))
    return z_obj * np.cbrt(z_dir * z_mag * np.clip(obj_support, 0, 1))


@dataclass(frozen=True)
class Evidence:
    """All (T,) per-frame terms of the final temporal pass (alpha_track: α from the mask
    track and capsule alone; alpha: with the interaction coupling)."""

    kappa: np.ndarray
    nu: np.ndarray
    alpha: np.ndarray
    alpha_track: np.ndarray
    mu: np.ndarray
    delta: np.ndarray
    xi: np.ndarray
    z_release: np.ndarray
    z_decouple: np.ndarray
    z_actor: np.ndarray
    z_incons: np.ndarray
    f_hand: np.ndarray
    f_motion: np.ndarray
    f_geo: np.ndarray
    beta: np.ndarray
    chi: np.ndarray


def fuse_chi(f_hand, f_motion, f_geo, beta, fps: float, cfg: EvidenceConfig, use_motion: bool = True, use_geometry: bool = True) -> np.ndarray:
    """χ = (1 − β)·max(F_hand, F_motion, F_geo), ablated branches dropped, rolling-smoothed."""
    pos = np.asarray(f_hand, dtype=np.float64).copy()
    if use_motion:
        pos = np.maximum(pos, f_motion)
    if use_geometry:
        pos = np.maximum(pos, f_geo)
    return np.clip(rolling_mean((1.0 - np.asarray(beta)) * pos, frames(cfg.chi_window_s, fps)), 0.0, 1.0)


def compute_evidence(
    *,
    coupled: np.ndarray | None = None,
    kappa: np.ndarray,
    nu: np.ndarray,
    wrist_speed: np.ndarray,
    alpha_views: list[np.ndarray],
    mu_views: list[np.ndarray],
    actor_views: list[np.ndarray],
    area_rel_views: list[np.ndarray] | None = None,
    delta: np.ndarray,
    object_motion: np.ndarray,
    separation_speed: np.ndarray,
    ray_gap_rel: np.ndarray,
    fps: float,
    cfg: EvidenceConfig,
) -> Evidence:
    """Final-pass evidence from per-frame cues (all (T,); per-view lists of (T,), NaN = no data).

    object_motion: 3D object displacement support in [0, 1] (geometry Z_motion);
    separation_speed: d/dt of the fingertip–object-surface distance [m/s];
    ray_gap_rel: centroid-ray gap / object radius (NaN when a view has no mask);
    coupled (T,) bool: frames where the object moves rigidly with the hand (α = 1 there).
    """
    w_prox, w_mot = frames(cfg.proximity_window_s, fps), frames(cfg.motion_window_s, fps)
    alpha_track = np.clip(smooth(fuse_views(alpha_views, cfg.single_view_discount), w_prox), 0, 1)
    alpha = alpha_track if coupled is None else np.maximum(alpha_track, np.asarray(coupled, dtype=np.float64))
    mu_raw = np.max(np.stack([np.nan_to_num(m) for m in mu_views]), axis=0)
    mu = np.clip(rolling_mean(mu_raw, w_mot), 0, 1)
    g_kappa = logistic(kappa, cfg.closure_mid, cfg.closure_width)
    f_hand = np.minimum(np.minimum(g_kappa, nu), alpha)
    f_motion = np.minimum(mu, alpha)
    f_geo = np.minimum(np.nan_to_num(delta), alpha)
    sep = np.nan_to_num(fill_nan(separation_speed))
    z_release = logistic(sep, cfg.release_speed_mps, SPEED_WIDTH_REL * cfg.release_speed_mps) * (1 - kappa)
    obj_move = np.maximum(np.nan_to_num(object_motion), mu)
    z_decouple = logistic(wrist_speed, cfg.decouple_speed_mps, SPEED_WIDTH_REL * cfg.decouple_speed_mps) * (1 - obj_move)
    act = logistic(np.stack(actor_views), cfg.actor_overlap_mid, ACTOR_OVERLAP_WIDTH)
    if area_rel_views is not None:  # ... and only when the mask has grown beyond the object (onto the arm)
        act = act * logistic(np.stack(area_rel_views), cfg.actor_growth_mid, GROWTH_WIDTH_REL * cfg.actor_growth_mid)
    z_actor = np.where(np.isfinite(act).any(0), np.nanmin(np.where(np.isfinite(act), act, np.inf), axis=0), 0.0)
    gap = np.where(np.isfinite(ray_gap_rel), ray_gap_rel, 0.0)
    z_incons = logistic(gap, cfg.incons_mid_rel, INCONS_WIDTH_REL * cfg.incons_mid_rel)
    xi = np.maximum.reduce([z_release, z_decouple, z_actor, z_incons])
    if coupled is not None:  # the breakers read the mask track; where the vacated rest place shows that the
        xi = xi * (1.0 - np.asarray(coupled, dtype=np.float64))  # object moves with the hand, the track is what failed
    xi = np.clip(rolling_mean(xi, w_prox), 0, 1)
    beta = smoothstep(xi, cfg.breaker_lo, cfg.breaker_hi)
    chi = fuse_chi(f_hand, f_motion, f_geo, beta, fps, cfg)
    return Evidence(kappa, nu, alpha, alpha_track, mu, np.nan_to_num(delta), xi, z_release, z_decouple, z_actor, z_incons, f_hand, f_motion, f_geo, beta, chi)
