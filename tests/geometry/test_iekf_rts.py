"""IEKF-RTS on SE(3): anchors, noise reduction, frame independence, motion tracking."""

import numpy as np
import pytest

from howtransfer.geometry import se3, so3
from howtransfer.geometry.iekf_rts import iekf_rts

Q = 1e-5 * np.eye(6)  # paper App. A
R = 1e-2 * np.eye(6)


def _truth(n=240, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    pos = np.stack([0.1 * np.sin(2 * np.pi * 0.3 * t), 0.05 * np.cos(2 * np.pi * 0.2 * t), 0.02 * t], 1)
    rv = np.stack([0.4 * np.sin(2 * np.pi * 0.25 * t), 0.3 * np.sin(2 * np.pi * 0.15 * t + 1), 0.2 * t], 1)
    return se3.make(so3.exp(rv), pos), rng


def _noisy(T, rng, sigma_t=0.003, sigma_r=0.05):
    n = len(T)
    noise = np.concatenate([rng.normal(0, sigma_t, (n, 3)), rng.normal(0, sigma_r, (n, 3))], 1)
    Z = T.copy()
    Z[:, :3, :3] = T[:, :3, :3] @ so3.exp(noise[:, 3:])
    Z[:, :3, 3] += noise[:, :3]
    return Z


def _errors(A, B):
    pos = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    rot = so3.quat_angle(so3.quat_from_matrix(A[:, :3, :3]), so3.quat_from_matrix(B[:, :3, :3]))
    return np.sqrt(np.mean(pos**2)), np.median(rot)


@pytest.mark.parametrize("model", ["constant_acceleration", "constant_velocity", "constant_jerk", "constant_snap"])
def test_smoother_reduces_noise_and_keeps_anchors(model):
    T, rng = _truth()
    Z = _noisy(T, rng)
    out = iekf_rts(Z, Q, R, motion_model=model).T_world_wrist_seq
    np.testing.assert_allclose(out[0], Z[0], atol=1e-12)
    np.testing.assert_allclose(out[-1], Z[-1], atol=1e-12)
    raw_p, raw_r = _errors(Z, T)
    sm_p, sm_r = _errors(out[1:-1], T[1:-1])
    assert sm_r < 0.5 * raw_r
    if model != "constant_velocity":
        assert sm_p < 0.6 * raw_p


@pytest.mark.parametrize("model", ["constant_acceleration", "constant_snap"])
def test_frame_independence_under_rigid_world_transform(model):
    T, rng = _truth(150, seed=1)
    Z = _noisy(T, rng)
    G = se3.exp(np.array([0.5, -1.0, 2.0, 0.7, -1.2, 2.5]))
    a = iekf_rts(Z, Q, R, motion_model=model).T_world_wrist_seq
    b = iekf_rts(G @ Z, Q, R, motion_model=model).T_world_wrist_seq
    np.testing.assert_allclose(b, G @ a, atol=1e-8)


@pytest.mark.parametrize("model", ["constant_acceleration", "constant_snap"])
def test_constant_twist_motion_is_reproduced_without_noise(model):
    step = se3.exp(np.array([0.004, 0.001, -0.002, 0.01, 0.02, -0.015]))
    T = np.stack([np.linalg.matrix_power(step, k) for k in range(100)])
    # with an uninformative prior on the initial twist the model fits such a motion exactly
    out = iekf_rts(T, Q, R, motion_model=model, init_twist_var=1e4).T_world_wrist_seq
    np.testing.assert_allclose(out, T, atol=1e-5)


def test_single_and_empty_sequences():
    Z = se3.exp(np.array([[0.1, 0.2, 0.3, 0.1, 0.0, 0.0]]))
    np.testing.assert_allclose(iekf_rts(Z, Q, R).T_world_wrist_seq, Z)
    assert iekf_rts(np.zeros((0, 4, 4)), Q, R).T_world_wrist_seq.shape == (0, 4, 4)
