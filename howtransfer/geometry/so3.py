"""SO(3) and unit quaternions (``quat_xyzw``, scalar last as scipy; DESIGN §6).

Rotation vectors ``phi`` are axis * angle [rad]. Every function accepts a single element or a
batch along the leading axes and returns the same leading shape.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-9


def hat(phi: np.ndarray) -> np.ndarray:
    """(..., 3) vector -> (..., 3, 3) skew-symmetric matrix with hat(a) @ b == a x b."""
    phi = np.asarray(phi, dtype=np.float64)
    out = np.zeros(phi.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -phi[..., 2], phi[..., 1]
    out[..., 1, 0], out[..., 1, 2] = phi[..., 2], -phi[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -phi[..., 1], phi[..., 0]
    return out


def exp(phi: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vector [rad] -> (..., 3, 3) rotation matrix (Rodrigues)."""
    phi = np.asarray(phi, dtype=np.float64)
    th = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = hat(phi)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + a * K + b * (K @ K)


def log(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrix -> (..., 3) rotation vector [rad] with angle in [0, pi]."""
    return quat_to_rotvec(quat_from_matrix(R))


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternion -> unit quaternion (same sign)."""
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrix -> (..., 4) unit quat_xyzw with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([
        np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1], 1 + tr], -1),
        np.stack([1 + m00 - m11 - m22, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0],
                  R[..., 2, 1] - R[..., 1, 2]], -1),
        np.stack([R[..., 0, 1] + R[..., 1, 0], 1 - m00 + m11 - m22, R[..., 1, 2] + R[..., 2, 1],
                  R[..., 0, 2] - R[..., 2, 0]], -1),
        np.stack([R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22,
                  R[..., 1, 0] - R[..., 0, 1]], -1),
    ], -2)  # (..., 4, 4): rows are 4*q*(component) for the four pivots
    pivot = np.argmax(np.stack([tr, m00, m11, m22], -1), axis=-1)
    q = np.take_along_axis(cand, pivot[..., None, None], axis=-2)[..., 0, :]
    q = quat_normalize(q)
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quat_xyzw (normalised here) -> (..., 3, 3) rotation matrix."""
    x, y, z, w = np.moveaxis(quat_normalize(q), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quat_from_rotvec(phi: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vector [rad] -> (..., 4) unit quat_xyzw."""
    phi = np.asarray(phi, dtype=np.float64)
    th = np.linalg.norm(phi, axis=-1, keepdims=True)
    small = th < 1e-6
    s = np.where(small, 0.5 - th**2 / 48.0, np.sin(th / 2) / np.where(small, 1.0, th))
    return np.concatenate([phi * s, np.cos(th / 2)], axis=-1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) quat_xyzw -> (..., 3) rotation vector with angle in [0, pi] (sign of q ignored)."""
    q = quat_normalize(q)
    q = np.where(q[..., 3:4] < 0, -q, q)
    v, w = q[..., :3], q[..., 3:4]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    th = 2 * np.arctan2(s, w)
    small = s < 1e-9
    scale = np.where(small, 2.0 / np.maximum(w, _EPS), th / np.where(small, 1.0, s))
    return v * scale


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quat_xyzw (the rotation b first, then a)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], -1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """(..., 4) quat_xyzw -> its conjugate (the inverse rotation for unit quaternions)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle [rad] between rotations a and b, (..., 4) quat_xyzw; sign-invariant."""
    d = np.abs(np.sum(quat_normalize(a) * quat_normalize(b), axis=-1))
    return 2 * np.arccos(np.clip(d, 0.0, 1.0))


def quat_align_signs(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Flip each (..., 4) quaternion so that its dot product with ``reference`` is >= 0."""
    q = np.asarray(q, dtype=np.float64)
    d = np.sum(q * np.asarray(reference, dtype=np.float64), axis=-1, keepdims=True)
    return np.where(d < 0, -q, q)


def quat_make_continuous(q: np.ndarray) -> np.ndarray:
    """(T, 4) sequence -> the same rotations with signs chosen so consecutive dots are >= 0.

    NaN rows are kept and skipped (the next finite row aligns to the last finite one).
    """
    q = np.array(q, dtype=np.float64)
    last = None
    for t in range(len(q)):
        if not np.isfinite(q[t]).all():
            continue
        if last is not None and q[t] @ last < 0:
            q[t] = -q[t]
        last = q[t]
    return q


def quat_mean_normalized(qs: np.ndarray) -> np.ndarray:
    """Normalised quaternion mean (paper Eq. set_avg): (V, ..., 4) -> (..., 4).

    Each quaternion is sign-aligned to the first before summing, so the result does not depend
    on the (arbitrary) signs of the inputs; NaN entries are ignored (all NaN -> NaN).
    """
    qs = np.asarray(qs, dtype=np.float64)
    ok = np.isfinite(qs).all(axis=-1)
    first_idx = np.argmax(ok, axis=0)
    ref = np.take_along_axis(qs, first_idx[None, ..., None], axis=0)[0]
    ref = np.where(np.isfinite(ref), ref, 0.0)
    aligned = np.where(ok[..., None], quat_align_signs(np.where(ok[..., None], qs, 0.0), ref), 0.0)
    s = aligned.sum(axis=0)
    n = np.linalg.norm(s, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = s / n
    return np.where((ok.any(axis=0)[..., None]) & (n > _EPS), out, np.nan)


def slerp(q0: np.ndarray, q1: np.ndarray, alpha: np.ndarray | float) -> np.ndarray:
    """Spherical interpolation of unit quat_xyzw along the shorter arc; alpha in [0, 1].

    (..., 4), (..., 4), (...) -> (..., 4); alpha = 0 gives q0, alpha = 1 gives q1 up to sign.
    """
    q0, q1 = quat_normalize(q0), quat_normalize(q1)
    alpha = np.asarray(alpha, dtype=np.float64)[..., None]
    q1 = quat_align_signs(q1, q0)
    d = np.clip(np.sum(q0 * q1, axis=-1, keepdims=True), -1.0, 1.0)
    th = np.arccos(d)
    small = th < 1e-6
    sth = np.where(small, 1.0, np.sin(th))
    w0 = np.where(small, 1.0 - alpha, np.sin((1.0 - alpha) * th) / sth)
    w1 = np.where(small, alpha, np.sin(alpha * th) / sth)
    return quat_normalize(w0 * q0 + w1 * q1)
