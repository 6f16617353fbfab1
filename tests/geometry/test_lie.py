"""SO(3) / SE(3) / quaternion invariants (fixed seeds)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from howtransfer.geometry import se3, so3

RNG = np.random.default_rng(0)


def test_so3_exp_log_round_trip_and_scipy_agreement():
    phi = RNG.normal(size=(200, 3))
    phi *= np.minimum(1.0, 3.0 / np.linalg.norm(phi, axis=1, keepdims=True))  # angle <= 3 rad < pi
    R = so3.exp(phi)
    np.testing.assert_allclose(R, Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(so3.log(R), phi, atol=1e-9)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)


def test_quaternion_conversions_match_scipy_up_to_sign():
    R = Rotation.random(100, random_state=1)
    q = so3.quat_from_matrix(R.as_matrix())
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(np.abs(np.sum(q * R.as_quat(), axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(so3.quat_to_matrix(q), R.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(so3.quat_to_matrix(so3.quat_from_rotvec(R.as_rotvec())), R.as_matrix(), atol=1e-12)
    a, b = Rotation.random(2, random_state=2)
    np.testing.assert_allclose(so3.quat_to_matrix(so3.quat_multiply(a.as_quat(), b.as_quat())),
                               (a * b).as_matrix(), atol=1e-12)


def test_se3_exp_log_round_trip_and_inverse():
    xi = RNG.normal(size=(100, 6))
    xi[:, 3:] *= 0.9
    T = se3.exp(xi)
    np.testing.assert_allclose(se3.log(T), xi, atol=1e-9)
    np.testing.assert_allclose(T @ se3.inverse(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)


def test_se3_adjoint_identity():
    T = se3.exp(RNG.normal(size=6))
    xi = RNG.normal(size=6) * 0.3
    np.testing.assert_allclose(T @ se3.exp(xi) @ se3.inverse(T), se3.exp(se3.adjoint(T) @ xi), atol=1e-12)


@pytest.mark.parametrize("seed", [3, 4])
def test_se3_right_jacobian_finite_difference(seed):
    rng = np.random.default_rng(seed)
    xi = rng.normal(size=6) * 0.4
    eps = 1e-6
    J = np.zeros((6, 6))
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        J[:, i] = se3.log(se3.inverse(se3.exp(xi)) @ se3.exp(xi + d)) / eps
    np.testing.assert_allclose(se3.right_jacobian(xi), J, atol=1e-5)
    np.testing.assert_allclose(se3.right_jacobian_inv(xi), np.linalg.inv(J), atol=1e-4)


def test_slerp_endpoints_midpoint_and_shorter_arc():
    q0, q1 = Rotation.random(2, random_state=5).as_quat()
    np.testing.assert_allclose(so3.quat_angle(so3.slerp(q0, q1, 0.0), q0), 0.0, atol=1e-7)
    np.testing.assert_allclose(so3.quat_angle(so3.slerp(q0, q1, 1.0), q1), 0.0, atol=1e-7)
    mid = so3.slerp(q0, q1, 0.5)
    np.testing.assert_allclose(so3.quat_angle(mid, q0), so3.quat_angle(mid, q1), atol=1e-9)
    np.testing.assert_allclose(so3.quat_angle(mid, q0), so3.quat_angle(q0, q1) / 2, atol=1e-9)
    # sign of q1 does not matter (shorter arc)
    np.testing.assert_allclose(so3.quat_angle(so3.slerp(q0, -q1, 0.3), so3.slerp(q0, q1, 0.3)), 0.0, atol=1e-7)


def test_quat_mean_is_sign_invariant_and_bisects():
    q = Rotation.random(2, random_state=6).as_quat()
    m = so3.quat_mean_normalized(q)
    for signs in ([1, -1], [-1, 1], [-1, -1]):
        m2 = so3.quat_mean_normalized(q * np.array(signs)[:, None])
        np.testing.assert_allclose(so3.quat_angle(m, m2), 0.0, atol=1e-7)
    # the normalised mean of two rotations is their geodesic midpoint (paper Eq. set_avg)
    np.testing.assert_allclose(so3.quat_angle(m, so3.slerp(q[0], q[1], 0.5)), 0.0, atol=1e-7)
    # NaN views are ignored; all-NaN stays NaN
    np.testing.assert_allclose(so3.quat_mean_normalized(np.stack([q[0], np.full(4, np.nan)])), q[0], atol=1e-12)
    assert np.isnan(so3.quat_mean_normalized(np.full((2, 4), np.nan))).all()


def test_quat_make_continuous_flips_signs_only():
    q = Rotation.random(50, random_state=7).as_quat()
    q[::3] *= -1
    c = so3.quat_make_continuous(q)
    assert np.all(np.sum(c[1:] * c[:-1], axis=1) >= 0)
    np.testing.assert_allclose(so3.quat_angle(c, q), 0.0, atol=1e-7)
