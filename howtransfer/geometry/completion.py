"""Trajectory completion inside [first valid, last valid] (paper App. A, Eq. interp).

A missing frame t between neighbouring valid frames i < t < j gets
``q_t = (1 - a) q_i + a q_j`` and ``c_t = Slerp(c_i, c_j; a)`` with ``a = (t - i) / (j - i)``.
Frames before the first or after the last valid frame stay invalid (NaN): never extrapolated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.geometry import so3


@dataclass(frozen=True)
class Completed:
    """pos: (T, 3) [m]; quat_xyzw: (T, 4); valid: (T,) True inside [first, last valid];
    interpolated: (T,) True where the value was filled in rather than measured."""

    pos: np.ndarray
    quat_xyzw: np.ndarray
    valid: np.ndarray
    interpolated: np.ndarray


def complete(pos: np.ndarray, quat_xyzw: np.ndarray, measured: np.ndarray) -> Completed:
    """Fill gaps of a pose sequence. pos (T, 3) [m], quat_xyzw (T, 4), measured (T,) bool."""
    pos = np.asarray(pos, dtype=np.float64)
    quat = np.asarray(quat_xyzw, dtype=np.float64)
    measured = np.asarray(measured, dtype=bool)
    T = len(measured)
    out_p = np.full((T, 3), np.nan)
    out_q = np.full((T, 4), np.nan)
    valid = np.zeros(T, dtype=bool)
    interp = np.zeros(T, dtype=bool)
    idx = np.flatnonzero(measured)
    if len(idx) == 0:
        return Completed(out_p, out_q, valid, interp)
    h, last = idx[0], idx[-1]
    out_p[idx], out_q[idx] = pos[idx], quat[idx]
    valid[h : last + 1] = True
    t = np.arange(h, last + 1)
    gap = ~measured[h : last + 1]
    if gap.any():
        tg = t[gap]
        j_pos = np.searchsorted(idx, tg)  # first valid index > t
        i, j = idx[j_pos - 1], idx[j_pos]
        a = (tg - i) / (j - i)
        out_p[tg] = (1 - a)[:, None] * pos[i] + a[:, None] * pos[j]
        out_q[tg] = so3.slerp(quat[i], quat[j], a)
        interp[tg] = True
    return Completed(out_p, out_q, valid, interp)
