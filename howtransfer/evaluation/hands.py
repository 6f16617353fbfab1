"""Hand-track metrics (`howtransfer evaluate hands`): pure functions over arrays.

Per demo and overall: detection rate per view, median triangulation reprojection error [px], and
where ground truth ``wrist`` poses exist (annotations.json): position RMSE [mm] and median
rotation error [deg] of the raw and smoothed trajectories, and jitter, the RMS of the second
difference of the position over consecutive valid frames [mm / frame^2], raw vs smoothed.
Overall values pool the frames of all demos (not a mean of per-demo numbers).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from howtransfer.geometry import so3


def detection_rate(detected: np.ndarray) -> float:
    """(T,) bool -> fraction of frames with a detection (NaN for T = 0)."""
    d = np.asarray(detected, dtype=bool)
    return float(d.mean()) if d.size else float("nan")


def median_finite(x: np.ndarray) -> float:
    """Median of the finite entries (NaN when there are none)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else float("nan")


def _both(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.isfinite(a).all(axis=-1) & np.isfinite(b).all(axis=-1)


def position_sq_errors(pos: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Squared position errors [m^2] on frames where both (T, 3) are finite."""
    ok = _both(pos, gt)
    return np.sum((np.asarray(pos)[ok] - np.asarray(gt)[ok]) ** 2, axis=1)


def position_rmse_mm(pos: np.ndarray, gt: np.ndarray) -> float:
    """RMSE [mm] of (T, 3) positions [m] against ground truth, over frames where both exist."""
    e = position_sq_errors(pos, gt)
    return float(1000.0 * np.sqrt(e.mean())) if e.size else float("nan")


def rotation_errors_deg(quat_xyzw: np.ndarray, gt_quat_xyzw: np.ndarray) -> np.ndarray:
    """Geodesic rotation errors [deg] on frames where both (T, 4) are finite."""
    ok = _both(quat_xyzw, gt_quat_xyzw)
    return np.degrees(so3.quat_angle(np.asarray(quat_xyzw)[ok], np.asarray(gt_quat_xyzw)[ok]))


def second_differences(pos: np.ndarray) -> np.ndarray:
    """(T, 3) [m] -> squared norms [mm^2] of p[t+1] - 2 p[t] + p[t-1] where all three are finite."""
    p = np.asarray(pos, dtype=np.float64)
    if len(p) < 3:
        return np.zeros(0)
    d = p[2:] - 2 * p[1:-1] + p[:-2]
    ok = np.isfinite(d).all(axis=1)
    return np.sum((1000.0 * d[ok]) ** 2, axis=1)


def jitter_mm(pos: np.ndarray) -> float:
    """RMS of the second difference [mm / frame^2] of a (T, 3) trajectory [m]."""
    s = second_differences(pos)
    return float(np.sqrt(s.mean())) if s.size else float("nan")


@dataclass(frozen=True)
class HandsEvalInput:
    """One demo: detected {view: (T,) bool}; reproj_err_px {view: (T,)}; pos_raw / pos (T, 3) [m]
    and quat_xyzw_raw / quat_xyzw (T, 4) (NaN outside the valid range); gt_wrist: (T, 7)
    [x, y, z, qx, qy, qz, qw] with NaN rows where unknown, or None without ground truth."""

    detected: Mapping[str, np.ndarray]
    reproj_err_px: Mapping[str, np.ndarray]
    pos_raw: np.ndarray
    pos: np.ndarray
    quat_xyzw_raw: np.ndarray
    quat_xyzw: np.ndarray
    gt_wrist: np.ndarray | None = None


def _summary(det: dict[str, list], reproj: list, sq: dict, rot: dict, jit: dict, has_gt: bool) -> dict:
    out: dict = {
        "detection_rate": {v: detection_rate(np.concatenate(x)) for v, x in det.items()},
        "reprojection_median_px": median_finite(np.concatenate(reproj)) if reproj else float("nan"),
    }
    if has_gt:
        def rms(parts):
            a = np.concatenate(parts)
            return float(np.sqrt(a.mean())) if a.size else float("nan")

        out["position_rmse_mm"] = {k: 1000.0 * rms(sq[k]) for k in ("raw", "smoothed")}
        out["rotation_median_deg"] = {k: median_finite(np.concatenate(rot[k])) for k in ("raw", "smoothed")}
        out["jitter"] = {k: rms(jit[k]) for k in ("raw", "smoothed")}
    return out


def evaluate_hands(demos: Mapping[str, HandsEvalInput]) -> dict:
    """``{"overall": {...}, "demos": {demo_id: {...}}}`` with the keys of the module docstring."""
    result: dict = {"overall": {}, "demos": {}}
    pool_det: dict[str, list] = {}
    pool_rep: list = []
    pool = {name: {"raw": [], "smoothed": []} for name in ("sq", "rot", "jit")}
    any_gt = False
    for demo_id, d in demos.items():
        det = {v: [np.asarray(x, dtype=bool)] for v, x in d.detected.items()}
        rep = [np.asarray(x, dtype=np.float64) for x in d.reproj_err_px.values()]
        for v, x in det.items():
            pool_det.setdefault(v, []).extend(x)
        pool_rep.extend(rep)
        local = {name: {"raw": [], "smoothed": []} for name in pool}
        has_gt = d.gt_wrist is not None and np.isfinite(np.asarray(d.gt_wrist, dtype=np.float64)).all(axis=1).any()
        if has_gt:
            any_gt = True
            gt = np.asarray(d.gt_wrist, dtype=np.float64)
            for k, p, q in (("raw", d.pos_raw, d.quat_xyzw_raw), ("smoothed", d.pos, d.quat_xyzw)):
                local["sq"][k].append(position_sq_errors(p, gt[:, :3]))
                local["rot"][k].append(rotation_errors_deg(q, gt[:, 3:]))
                local["jit"][k].append(second_differences(p))
        for name in pool:
            for k in ("raw", "smoothed"):
                pool[name][k].extend(local[name][k])
        result["demos"][demo_id] = _summary(det, rep, local["sq"], local["rot"], local["jit"], has_gt)
    result["overall"] = _summary(pool_det, pool_rep, pool["sq"], pool["rot"], pool["jit"], any_gt)
    return result
