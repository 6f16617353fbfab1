"""Iterated EKF + Rauch-Tung-Striebel smoother on SE(3) (paper App. A, "IEKF-RTS").

State ``x_k = (T_k, d1_k, ..., dm_k)``: the pose ``T_k = T_world_wrist`` in SE(3) and m derivatives
of it in R^6 each: the body twist ``xi = [v, w]`` (translation first), its rate, ... (m = 1..4,
``MOTION_MODELS``); derivatives are in units *per step* (one step = ``dt``; dt = 1: per frame).
Errors are right (body-frame) perturbations: ``T = T_hat exp(dT)``, ``d = d_hat + dd``, so the
error state is ``[dT, dd_1, ..., dd_m]`` (6 (m + 1)-D).

Motion models: the pose follows the Taylor series of its derivatives over one step and white
noise enters the increment of the highest one (discretised exactly)::

    constant_velocity (m=1):      T' = T exp(dt xi),               xi' = xi + w
    constant_acceleration (m=2):  T' = T exp(dt xi + dt^2/2 a),    xi' = xi + dt a,   a' = a + w
    constant_jerk / constant_snap (m=3/4): likewise with one / two more derivatives

with ``w ~ N(0, Q)`` per step. Measurement: a pose ``Z_k = T_k exp(n_k)``, ``n_k ~ N(0, R_k)``;
the innovation is ``log(T_k^-1 Z_k)`` in the 6-D tangent space. The update is iterated
(Gauss-Newton on the posterior, re-linearising the innovation and the prior tangent).

Units and the paper's numbers: only the ratio q/r of each tangent block shapes the smoother (a
common rescaling of the translational tangent by a characteristic length L multiplies Q and R
by L^2 alike and changes nothing). With Q = 1e-5 I6, R = 1e-2 I6 (q/r = 1e-3 per frame) the
two-sided (RTS) smoother of an m-th-order model is, per block, a low-pass of order 2(m+1) with
corner (q/r)^(1/(2m+2)) rad/frame: m = 1: 0.18 rad/frame (0.85 Hz at 30 fps), m = 2: 0.32
(1.5 Hz), m = 3: 0.42 (2.0 Hz), m = 4: 0.50 (2.4 Hz). Hand reaching is close to minimum-jerk
(a quintic between rests), so a higher-order model both passes more of it and follows polynomial motion of degree m without
bias. On the synthetic corpus generator (seed 0, motions up to 1.3 m/s, 10 m/s^2) the lag of
the wrist position on noise-free input is 22 / 9.3 / 5.1 / 3.2 mm RMS for m = 1..4, while the
jitter reduction stays >= 7x (bench/hands_accuracy_bench.py); m = 5 is numerically fragile with
the near-zero anchor variance and not offered. The function's default stays
constant_acceleration; the wrist_track stage default is constant_snap (hands/config.py).

Anchors: the first pose starts with (near) zero covariance and the last measurement gets (near)
zero noise, and the returned first and last poses are exactly the measurements. Because every
quantity is in the body frame, applying one rigid transform G to every measurement maps the
output by the same G (frame independence).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SmootherResult:
    """T_world_wrist_seq: (N, 4, 4) smoothed poses; twist: (N, 6) body twist per step
    [m/step, rad/step]; T_filtered_seq: (N, 4, 4) forward (filter-only) poses."""

    T_world_wrist_seq: np.ndarray
    twist: np.ndarray
    T_filtered_seq: np.ndarray


# -- fast single-element helpers on (R, p) pairs (the loops call them ~10 times per frame) --------

_I3 = np.eye(3)
_I6 = np.eye(6)


def _hat(x: float, y: float, z: float) -> np.ndarray:
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _exp(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(6,) [rho, phi] -> (R, p)."""
    px, py, pz = float(xi[3]), float(xi[4]), float(xi[5])
    th2 = px * px + py * py + pz * pz
    K = _hat(px, py, pz)
    K2 = K @ K
    if th2 < 1e-10:
        a, b, c = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0
    else:
        th = math.sqrt(th2)
        a, b, c = math.sin(th) / th, (1.0 - math.cos(th)) / th2, (th - math.sin(th)) / (th2 * th)
    R = _I3 + a * K + b * K2
    p = (_I3 + b * K + c * K2) @ xi[:3]
    return R, p


def _log(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(R, p) -> (6,) [rho, phi], rotation angle in [0, pi]."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)
    th = math.acos(c)
    wx, wy, wz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    if th < 1e-5:
        f = 0.5 + th * th / 12.0
    elif th < math.pi - 1e-4:
        f = th / (2.0 * math.sin(th))
    else:  # near pi: axis from the symmetric part, sign from the skew part
        d = np.diag(R)
        i = int(np.argmax(d))
        axis = R[:, i] + _I3[:, i]
        axis = axis / math.sqrt(axis @ axis)
        if axis @ np.array([wx, wy, wz]) < 0:
            axis = -axis
        phi = th * axis
        wx, wy, wz, f = phi[0], phi[1], phi[2], 1.0
    phx, phy, phz = f * wx, f * wy, f * wz
    th2 = phx * phx + phy * phy + phz * phz
    K = _hat(phx, phy, phz)
    if th2 < 1e-10:
        d = 1.0 / 12.0 + th2 / 720.0
    else:
        t = math.sqrt(th2)
        half = t / 2.0
        d = (1.0 - half * math.cos(half) / math.sin(half)) / th2
    rho = (_I3 - 0.5 * K + d * (K @ K)) @ p
    return np.array([rho[0], rho[1], rho[2], phx, phy, phz])


def _between(Ra: np.ndarray, pa: np.ndarray, Rb: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """log(T_a^-1 T_b)."""
    RaT = Ra.T
    return _log(RaT @ Rb, RaT @ (pb - pa))


def _ad(xi: np.ndarray) -> np.ndarray:
    A = np.zeros((6, 6))
    P = _hat(xi[3], xi[4], xi[5])
    A[:3, :3] = P
    A[3:, 3:] = P
    A[:3, 3:] = _hat(xi[0], xi[1], xi[2])
    return A


def _jr(xi: np.ndarray) -> np.ndarray:
    """Right Jacobian of SE(3), series to 4th order (steps and innovations are small)."""
    A = -_ad(xi)
    A2 = A @ A
    return _I6 + A / 2.0 + A2 / 6.0 + (A2 @ A) / 24.0


def _jr_inv(xi: np.ndarray) -> np.ndarray:
    """Inverse right Jacobian of SE(3), Bernoulli series to 4th order."""
    A = -_ad(xi)
    A2 = A @ A
    return _I6 - A / 2.0 + A2 / 12.0 - (A2 @ A2) / 720.0


def _rts_gains(P_pred: np.ndarray, FP: np.ndarray) -> np.ndarray:
    """C_k = (F_k P_k)^T P_pred,k+1^-1 for a batch; a numerically singular prediction covariance
    (high-order motion models make the derivative blocks tiny) falls back to the pseudo-inverse."""
    try:
        return np.swapaxes(np.linalg.solve(P_pred, FP), -1, -2)
    except np.linalg.LinAlgError:
        return np.swapaxes(np.linalg.pinv(P_pred, hermitian=True) @ FP, -1, -2)


def _Ad_inv_exp(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Ad(exp(s)^-1) for exp(s) = (R, p)."""
    RT = R.T
    A = np.zeros((6, 6))
    A[:3, :3] = RT
    A[3:, 3:] = RT
    A[:3, 3:] = -RT @ _hat(p[0], p[1], p[2])
    return A


MOTION_MODELS = {"constant_velocity": 1, "constant_acceleration": 2, "constant_jerk": 3, "constant_snap": 4}


def _process_blocks(model: str, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(transition of the m derivative states (m, m), discretised noise coefficients of
    [pose, derivatives] (m+1, m+1), pose increment coefficients (m,)) for one step, with white
    noise on the increment of the highest derivative (m = 1..4 for velocity / acceleration /
    jerk / snap models): Qd_ij = dt^(2m+1-i-j) / ((m-i)! (m-j)! (2m+1-i-j)), i, j = 0..m."""
    if model not in MOTION_MODELS:
        raise ValueError(f"motion model must be one of {sorted(MOTION_MODELS)}, got {model!r}")
    m = MOTION_MODELS[model]
    f = math.factorial
    Fd = np.array([[dt ** (j - i) / f(j - i) if j >= i else 0.0 for j in range(m)] for i in range(m)])
    qc = np.array([[dt ** (2 * m + 1 - i - j) / (f(m - i) * f(m - j) * (2 * m + 1 - i - j))
                    for j in range(m + 1)] for i in range(m + 1)])
    B = np.array([dt**k / f(k) for k in range(1, m + 1)])
    return Fd, qc, B


# -- the smoother --------------------------------------------------------------------------------

def iekf_rts(
    Z_seq: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    *,
    dt: float = 1.0,
    motion_model: str = "constant_acceleration",
    r_scale: np.ndarray | None = None,
    init_twist_var: float = 1e-2,
    anchor_var: float = 1e-12,
    max_iterations: int = 3,
    tol: float = 1e-6,
    innovation_gate: float | None = None,
) -> SmootherResult:
    """Smooth a dense pose sequence.

    Z_seq: (N, 4, 4) measured poses T_world_wrist (no gaps; complete them first); Q, R: (6, 6)
    process (increment of the highest twist derivative per step) and measurement covariances in
    the tangent space [rho (m), phi (rad)] (R may also be (N, 6, 6), one per frame, body frame); dt: step length in the twist's time unit (1 = per
    frame); motion_model: see the module docstring; r_scale: optional (N,) factor on R per frame;
    init_twist_var: prior variance of the initial twist (and its rate); anchor_var: variance that
    pins the first and last poses; innovation_gate: when set, a measurement whose squared
    Mahalanobis innovation r^T S^-1 r exceeds it is skipped (predict only) — a robust IEKF that
    keeps a flipped palm frame from driving the high-order state off (anchors are never gated).
    """
    Z = np.asarray(Z_seq, dtype=np.float64)
    N = len(Z)
    if N == 0:
        return SmootherResult(np.zeros((0, 4, 4)), np.zeros((0, 6)), np.zeros((0, 4, 4)))
    Q = np.asarray(Q, dtype=np.float64)
    Rm = np.asarray(R, dtype=np.float64)
    scale = np.ones(N) if r_scale is None else np.asarray(r_scale, dtype=np.float64)
    Fd, qc, Bc = _process_blocks(motion_model, dt)
    m = Fd.shape[0]  # number of derivative blocks (1: twist; 2: twist and rate)
    n = 6 * (m + 1)
    Qd = np.kron(qc, Q)
    Fd_full = np.kron(Fd, _I6)
    # pose increment per step: s = B @ derivs, B = [dt, dt^2/2, dt^3/6][:m]
    Bfull = np.kron(Bc[None, :], _I6)  # (6, 6m)
    In = np.eye(n)
    Ranchor = _I6 * anchor_var
    ZR, Zp = Z[:, :3, :3], Z[:, :3, 3]

    fR = np.empty((N, 3, 3))
    fp = np.empty((N, 3))
    fx = np.empty((N, 6 * m))
    fP = np.empty((N, n, n))
    pR = np.empty((N, 3, 3))
    pp = np.empty((N, 3))
    px = np.empty((N, 6 * m))
    pP = np.empty((N, n, n))
    F = np.empty((N, n, n))

    fR[0], fp[0], fx[0] = ZR[0], Zp[0], 0.0
    fP[0] = np.diag([anchor_var] * 6 + [init_twist_var] * (6 * m))
    H = np.zeros((6, n))
    gated = False
    for k in range(1, N):
        # predict
        x_prev = fx[k - 1]
        s = Bfull @ x_prev
        dR, dp = _exp(s)
        Fk = np.zeros((n, n))
        Fk[:6, :6] = _Ad_inv_exp(dR, dp)
        Fk[:6, 6:] = _jr(s) @ Bfull
        Fk[6:, 6:] = Fd_full
        F[k - 1] = Fk
        R_pred = fR[k - 1] @ dR
        p_pred = fR[k - 1] @ dp + fp[k - 1]
        x_pred = Fd_full @ x_prev
        P_pred = Fk @ fP[k - 1] @ Fk.T + Qd
        P_pred = 0.5 * (P_pred + P_pred.T)
        pR[k], pp[k], px[k], pP[k] = R_pred, p_pred, x_pred, P_pred
        # iterated update; u is the error w.r.t. the prediction (tangent at the prediction)
        Rk = Ranchor if k == N - 1 else (Rm[k] if Rm.ndim == 3 else Rm) * scale[k]
        Ri, pi_, xi_ = R_pred, p_pred, x_pred
        u = np.zeros(n)
        if innovation_gate is not None and k < N - 1 and not gated:
            r0 = _between(R_pred, p_pred, ZR[k], Zp[k])
            H[:, :6] = _jr_inv(-r0)
            S0 = H @ P_pred @ H.T + Rk
            if float(r0 @ np.linalg.solve(S0, r0)) > innovation_gate:  # gross outlier: predict only
                fR[k], fp[k], fx[k], fP[k] = R_pred, p_pred, x_pred, P_pred
                gated = True  # never twice in a row: a coasting high-order state runs away
                continue
        gated = False
        for it in range(max_iterations):
            r = _between(Ri, pi_, ZR[k], Zp[k])
            H[:, :6] = _jr_inv(-r)  # innovation r(delta) ~ r - J_l^-1(r) delta
            if it == 0:
                Hp = H
            else:
                Jinv = In.copy()
                Jinv[:6, :6] = _jr(u[:6])  # d(perturbation at the iterate) / d(u)
                Hp = H @ Jinv
            PHt = P_pred @ Hp.T
            S = Hp @ PHt + Rk
            K = np.linalg.solve(S, PHt.T).T
            u_new = K @ (r + Hp @ u)
            dRu, dpu = _exp(u_new[:6])
            Rn, pn = R_pred @ dRu, R_pred @ dpu + p_pred
            change = u_new - u
            Ri, pi_, xi_, u = Rn, pn, x_pred + u_new[6:], u_new
            if change @ change < tol * tol:
                break
        IKH = In - K @ Hp
        P_post = IKH @ P_pred @ IKH.T + K @ Rk @ K.T
        J_post = In.copy()
        J_post[:6, :6] = _jr(u[:6])  # transport to the tangent at the posterior
        P_post = J_post @ P_post @ J_post.T
        fR[k], fp[k], fx[k], fP[k] = Ri, pi_, xi_, 0.5 * (P_post + P_post.T)

    # RTS backward pass; the gains depend on the covariances only, so solve them in one batch
    sR, sp, sx = fR.copy(), fp.copy(), fx.copy()
    if N > 1:
        gains = _rts_gains(pP[1:], F[:-1] @ fP[:-1])  # C_k, k = 0..N-2
    for k in range(N - 2, -1, -1):
        C = gains[k]
        d = np.empty(n)
        d[:6] = _between(pR[k + 1], pp[k + 1], sR[k + 1], sp[k + 1])
        d[6:] = sx[k + 1] - px[k + 1]
        corr = C @ d
        dR, dp = _exp(corr[:6])
        sR[k] = fR[k] @ dR
        sp[k] = fR[k] @ dp + fp[k]
        sx[k] = fx[k] + corr[6:]
    out = np.zeros((N, 4, 4))
    out[:, :3, :3], out[:, :3, 3], out[:, 3, 3] = sR, sp, 1.0
    filt = np.zeros((N, 4, 4))
    filt[:, :3, :3], filt[:, :3, 3], filt[:, 3, 3] = fR, fp, 1.0
    out[0], out[-1] = Z[0], Z[-1]  # anchors exactly
    return SmootherResult(T_world_wrist_seq=out, twist=sx[:, :6], T_filtered_seq=filt)
