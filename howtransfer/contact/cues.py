"""Hand-centric temporal cues (paper App. B.2, B.3) and the initial temporal pass.

R(x) = clip((x − P10) / (P90 − P10 + ε), 0, 1), R_dec = 1 − R; S = Savitzky–Golay.
Design addition: the percentile range has a physical floor (``min_range``), so a cue that
never changes (an always-open hand) is not stretched to the full [0, 1] by noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.contact.config import HandCuesConfig
from howtransfer.contact.decode import Interval, frames, hysteresis

#: design: a keypoint missing for at most this long [s] is interpolated by every contact stage
#: (complete_joints); one constant, since all six stages must read the same hand
JOINT_GAP_S = 0.3

#: thumb tip, index tip, wrist, middle MCP in the 21-joint order (CORPUS_FORMAT.md)
THUMB_TIP, INDEX_TIP, WRIST, MIDDLE_MCP = 4, 8, 0, 9
FINGERTIPS = (4, 8, 12, 16, 20)


def fill_nan(x: np.ndarray) -> np.ndarray:
    """Linear interpolation over NaN samples, edges held; all-NaN stays all-NaN."""
    x = np.asarray(x, dtype=np.float64).copy()
    ok = np.isfinite(x)
    if ok.all() or not ok.any():
        return x
    idx = np.arange(len(x))
    x[~ok] = np.interp(idx[~ok], idx[ok], x[ok])
    return x


def fill_short_gaps(x: np.ndarray, max_gap: int) -> np.ndarray:
    """Linear interpolation over interior NaN runs of at most ``max_gap`` samples; longer
    runs and the ends stay NaN."""
    x = np.asarray(x, dtype=np.float64).copy()
    ok = np.isfinite(x)
    if ok.all() or ok.sum() < 2:
        return x
    idx = np.arange(len(x))
    filled = np.interp(idx, idx[ok], x[ok])
    bad = ~ok
    d = np.diff(np.concatenate(([0], bad.astype(np.int8), [0])))
    for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
        if s > 0 and e < len(x) and e - s <= max_gap:
            x[s:e] = filled[s:e]
    return x


def complete_joints(joints_world: np.ndarray, fps: float, max_gap_s: float) -> np.ndarray:
    """(T, 21, 3) world joints [m], NaN where a keypoint was not triangulated -> the same
    with every keypoint's short gaps (≤ ``max_gap_s``) interpolated in time. The hand
    stage drops single keypoints (reprojection gate, occlusion); the contact cues need whole
    hands, and a frame with one missing fingertip is not a frame without a hand."""
    j = np.asarray(joints_world, dtype=np.float64)
    g = max(1, int(round(max_gap_s * fps)))
    out = j.copy()
    for a in range(j.shape[1]):
        for k in range(3):
            out[:, a, k] = fill_short_gaps(j[:, a, k], g)
    return out


def smooth(x: np.ndarray, window: int, order: int = 2) -> np.ndarray:
    """S(x): Savitzky–Golay with an odd window ≤ len(x); NaN samples are interpolated first."""
    x = fill_nan(x)
    n = len(x)
    w = min(window | 1, n if n % 2 else n - 1)
    if w <= order or not np.isfinite(x).all():
        return x
    from scipy.signal import savgol_filter  # noqa: I001 - here: scipy.signal costs seconds to import; a no-op run needs none

    return savgol_filter(x, w, order, mode="interp")


def robust_normalize(x: np.ndarray, p_lo: float = 10.0, p_hi: float = 90.0, eps: float = 1e-6, min_range: float = 0.0) -> np.ndarray:
    """R(x) over the finite samples of x; NaN stays NaN. Output in [0, 1]."""
    x = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(x)
    if not ok.any():
        return np.full_like(x, np.nan)
    lo, hi = np.percentile(x[ok], [p_lo, p_hi])
    rng = max(hi - lo, min_range)
    return np.clip((x - lo) / (rng + eps), 0.0, 1.0)


def robust_normalize_dec(x: np.ndarray, **kw) -> np.ndarray:
    """R_dec(x) = 1 − R(x), for cues where smaller is stronger (distances)."""
    return 1.0 - robust_normalize(x, **kw)


def logistic(x: np.ndarray, mid: float, width: float) -> np.ndarray:
    """Logistic gate σ((x − mid) / width), documented midpoint and width."""
    return 1.0 / (1.0 + np.exp(-(np.asarray(x, dtype=np.float64) - mid) / max(width, 1e-12)))


@dataclass(frozen=True)
class HandCues:
    """Per-frame hand cues, all (T,).

    closure κ ∈ [0,1] (NaN-free; 0 when disabled); closure_raw = the measure before S and R (‖θ‖/√D [rad], or the signed "tips" ratio; NaN invalid);
    visibility ν ∈ [0,1]; valid ν̄ (bool); wrist_speed [m/s], smoothed; activity a_t of
    the initial pass; active_ranges: hand-active intervals (inclusive, padded).
    """

    closure: np.ndarray
    closure_raw: np.ndarray
    visibility: np.ndarray
    valid: np.ndarray
    wrist_speed: np.ndarray
    activity: np.ndarray
    active_ranges: list[Interval]
    closure_enabled: bool


def closure_measures(articulation: np.ndarray, valid: np.ndarray) -> list[tuple[np.ndarray, str]]:
    """(T, D) closure input -> [(raw (T,), kind)], NaN where invalid: D = 15 / 45 angles [rad]
    give ‖θ‖/√D ("rad"); D = 1 the signed fingertip measure ("tips"); D = 16 both (15 flexion
    angles, then the fingertip measure: :func:`articulation_for_closure` with "both")."""
    theta = np.asarray(articulation, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool) & np.isfinite(theta).all(axis=1)

    def norm(th):
        out = np.full(len(th), np.nan)
        out[ok] = np.linalg.norm(th[ok], axis=1) / np.sqrt(th.shape[1])
        return out

    def signed(col):
        out = np.full(len(col), np.nan)
        out[ok] = col[ok]
        return out

    d = theta.shape[1]
    if d == 1:
        return [(signed(theta[:, 0]), "tips")]
    if d == 16:
        return [(norm(theta[:, :15]), "rad"), (signed(theta[:, 15]), "tips")]
    return [(norm(theta), "rad")]


def closure_raw(articulation: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, D) local articulation θ [rad] -> (T,) ‖θ‖/√D (or the first of
    :func:`closure_measures`); NaN where invalid or non-finite."""
    return closure_measures(articulation, valid)[0][0]


def articulation_for_closure(articulation: np.ndarray, joints_world: np.ndarray, valid: np.ndarray, fps: float, cfg: HandCuesConfig) -> np.ndarray:
    """θ_t for the closure cue. MANO local pose (D = 45) is used as given. Flexion angles
    (D = 15) are recomputed from the 3D joints smoothed over ``joint_smooth_s``: each bone is
    only 2–4 cm long, so triangulation noise of ~1 cm makes per-frame angles noisy by
    ~0.5 rad, and ‖θ‖ of noisy angles is biased upwards; smoothing positions first removes
    both (design). ``closure_measure = "tips"``: θ is instead (T, 1), minus the mean
    fingertip-to-wrist distance over the median palm length (wrist to middle MCP) of the
    smoothed joints — one distance per finger of 8–19 cm instead of angles between 2–4 cm
    bones, invariant to the hand's pose and size (κ correlated 0.82 with the true closure at
    twice the noise, flexion 0.73); ``"both"`` (default): (T, 16), the flexion angles and the
    fingertip measure, whose normalised cues :func:`compute_hand_cues` averages (a detector
    whose fingertips do not re-extend — MediaPipe on a loose grasp — still shows the opening
    in the angles)."""
    art = np.asarray(articulation, dtype=np.float64)
    if art.ndim != 2 or art.shape[1] != 15 or joints_world is None:
        return art
    from howtransfer.hands.articulation import flexion_angles

    j = np.asarray(joints_world, dtype=np.float64).copy()
    ok = np.asarray(valid, bool) & np.isfinite(j).all(axis=(1, 2))
    if ok.sum() < 3:
        return art
    j[~ok] = np.nan
    w = frames(cfg.joint_smooth_s, fps)
    js = np.stack([np.stack([smooth(j[:, a, k], w, cfg.savgol_order) for k in range(3)], axis=1) for a in range(21)], axis=1)
    out = flexion_angles(js)
    out[~ok] = np.nan
    if cfg.closure_measure in ("tips", "both"):  # minus the mean fingertip-to-wrist distance over the palm length
        d = np.linalg.norm(js[:, list(FINGERTIPS)] - js[:, :1], axis=-1).mean(axis=1)
        palm = np.nanmedian(np.linalg.norm(js[ok, 9] - js[ok, 0], axis=-1))
        tips = (-d / max(float(palm), 1e-3))[:, None]
        out = tips if cfg.closure_measure == "tips" else np.concatenate([out, tips], axis=1)
        out[~ok] = np.nan
    return out


def compute_hand_cues(valid: np.ndarray, articulation: np.ndarray, wrist_pos: np.ndarray, fps: float, cfg: HandCuesConfig) -> HandCues:
    """Initial temporal pass over the fused hand stream.

    valid: (T,) bool; articulation: (T, D) local hand articulation [rad] (no global
    rotation/translation); wrist_pos: (T, 3) world [m]; fps [1/s].
    κ = R(S(‖θ‖/√D)) (the mean over :func:`closure_measures`); ν = S(ν̄); activity a = ν·max(κ, R(S(speed))); active ranges =
    hysteresis(a) padded by ``active_pad_s``.
    """
    valid = np.asarray(valid, dtype=bool)
    n = len(valid)
    measures = closure_measures(articulation, valid)
    raw = measures[0][0]
    vis_bar = np.isfinite(raw).astype(np.float64)
    nu = np.clip(smooth(vis_bar, frames(cfg.visibility_window_s, fps), cfg.savgol_order), 0.0, 1.0)
    enabled = vis_bar.mean() >= cfg.min_valid_fraction if n else False
    norm = dict(p_lo=cfg.p_lo, p_hi=cfg.p_hi, eps=cfg.eps)
    if enabled:
        floors = {"rad": cfg.closure_min_range_rad, "tips": cfg.closure_min_range_tips}
        kappa = np.mean([robust_normalize(smooth(r, frames(cfg.closure_window_s, fps), cfg.savgol_order), min_range=floors[kind], **norm)
                         for r, kind in measures], axis=0)  # "both": the mean of the two normalised measures
    else:
        kappa = np.zeros(n)
    wp = np.asarray(wrist_pos, dtype=np.float64).copy()
    wp[~valid] = np.nan
    wp = np.stack([fill_nan(wp[:, k]) for k in range(3)], axis=1) if n else wp
    speed = np.zeros(n)
    if n > 1 and np.isfinite(wp).all():
        speed = np.linalg.norm(np.gradient(wp, axis=0), axis=1) * fps
        speed = np.clip(smooth(speed, frames(cfg.speed_window_s, fps), cfg.savgol_order), 0.0, None)
    speed_n = robust_normalize(speed, min_range=cfg.speed_min_range_mps, **norm)
    activity = nu * np.maximum(np.nan_to_num(kappa), np.nan_to_num(speed_n))
    spans = hysteresis(activity, cfg.active_on, cfg.active_off, frames(cfg.active_gap_s, fps))
    pad = frames(cfg.active_pad_s, fps, 0)
    ranges: list[Interval] = []
    for s, e in spans:
        s, e = max(0, s - pad), min(n - 1, e + pad)
        if ranges and s <= ranges[-1][1] + 1:
            ranges[-1] = (ranges[-1][0], max(e, ranges[-1][1]))
        else:
            ranges.append((s, e))
    return HandCues(
        closure=np.nan_to_num(kappa),
        closure_raw=raw,
        visibility=nu,
        valid=valid,
        wrist_speed=speed,
        activity=activity,
        active_ranges=ranges,
        closure_enabled=bool(enabled),
    )
