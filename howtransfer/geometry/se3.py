"""SE(3) as (..., 4, 4) homogeneous matrices, with tangent vectors ``xi = [rho, phi]``.

``rho`` is the translational part [m], ``phi`` the rotation vector [rad] (translation first).
``exp``/``log`` are the group exponential and logarithm; perturbations in this project are
right (body-frame) perturbations, ``T = T_hat @ exp(delta)``.
"""

from __future__ import annotations

import numpy as np

from howtransfer.geometry import so3


def _V(phi: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) left Jacobian of SO(3) (the V matrix of the SE(3) exponential)."""
    th = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = so3.hat(phi)
    small = th < 1e-5
    ths = np.where(small, 1.0, th)
    b = np.where(small, 0.5 - th**2 / 24.0, (1 - np.cos(ths)) / ths**2)
    c = np.where(small, 1.0 / 6.0 - th**2 / 120.0, (ths - np.sin(ths)) / ths**3)
    return np.eye(3) + b * K + c * (K @ K)


def _V_inv(phi: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) inverse of :func:`_V`."""
    th = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = so3.hat(phi)
    small = th < 1e-5
    ths = np.where(small, 1.0, th)
    half = ths / 2
    d = np.where(small, 1.0 / 12.0 + th**2 / 720.0, (1 - half * np.cos(half) / np.sin(half)) / ths**2)
    return np.eye(3) - 0.5 * K + d * (K @ K)


def make(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation and (..., 3) translation [m] -> (..., 4, 4) transform."""
    R, t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def inverse(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) rigid transform -> its inverse (T_b_a from T_a_b)."""
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    return make(R, -(R @ T[..., :3, 3:4])[..., 0])


def exp(xi: np.ndarray) -> np.ndarray:
    """(..., 6) tangent [rho [m], phi [rad]] -> (..., 4, 4) transform."""
    xi = np.asarray(xi, dtype=np.float64)
    rho, phi = xi[..., :3], xi[..., 3:]
    return make(so3.exp(phi), (_V(phi) @ rho[..., None])[..., 0])


def log(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) transform -> (..., 6) tangent [rho, phi], rotation angle in [0, pi]."""
    T = np.asarray(T, dtype=np.float64)
    phi = so3.log(T[..., :3, :3])
    rho = (_V_inv(phi) @ T[..., :3, 3:4])[..., 0]
    return np.concatenate([rho, phi], axis=-1)


def adjoint(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) -> (..., 6, 6) adjoint for [rho, phi] ordering: Ad(T) xi = log(T exp(xi) T^-1)."""
    R, t = T[..., :3, :3], T[..., :3, 3]
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = R
    A[..., :3, 3:] = so3.hat(t) @ R
    A[..., 3:, 3:] = R
    return A


def ad(xi: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 6, 6) small adjoint (Lie bracket matrix) for [rho, phi] ordering."""
    xi = np.asarray(xi, dtype=np.float64)
    A = np.zeros(xi.shape[:-1] + (6, 6))
    Pr, Pp = so3.hat(xi[..., :3]), so3.hat(xi[..., 3:])
    A[..., :3, :3] = Pp
    A[..., :3, 3:] = Pr
    A[..., 3:, 3:] = Pp
    return A


def right_jacobian(xi: np.ndarray, terms: int = 8) -> np.ndarray:
    """(6,) -> (6, 6) right Jacobian J_r(xi) = sum_n (-ad xi)^n / (n+1)! (series; |phi| small)."""
    A = -ad(xi)
    out, term = np.eye(6), np.eye(6)
    fact = 1.0
    for n in range(1, terms):
        term = term @ A
        fact *= n + 1
        out = out + term / fact
    return out


_BERNOULLI = (1.0, -0.5, 1.0 / 6.0, 0.0, -1.0 / 30.0, 0.0, 1.0 / 42.0, 0.0, -1.0 / 30.0)


def right_jacobian_inv(xi: np.ndarray) -> np.ndarray:
    """(6,) -> (6, 6) inverse right Jacobian, Bernoulli series in -ad(xi) (converges for |phi| < 2 pi)."""
    A = -ad(xi)
    out, term = np.eye(6), np.eye(6)
    fact = 1.0
    for n in range(1, len(_BERNOULLI)):
        term = term @ A
        fact *= n
        if _BERNOULLI[n]:
            out = out + _BERNOULLI[n] / fact * term
    return out


def from_pos_quat(pos: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """(..., 3) position [m] and (..., 4) quat_xyzw -> (..., 4, 4) transform."""
    return make(so3.quat_to_matrix(quat_xyzw), pos)


def to_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 4, 4) -> ((..., 3) position [m], (..., 4) quat_xyzw with w >= 0)."""
    T = np.asarray(T, dtype=np.float64)
    return T[..., :3, 3].copy(), so3.quat_from_matrix(T[..., :3, :3])
