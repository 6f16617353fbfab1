"""Laplacian trajectory editing (App. D): the onset moves by the contact correction, the end
stays, the shape in between is kept; augmentations keep the ends and avoid clearance points."""

import numpy as np
import pytest

from howtransfer.traj.lte import augment, clearance_count, contact_correction, laplacian, lte, refine


def _arc(T=60, radius=0.2):
    a = np.linspace(0, np.pi / 2, T)
    return np.c_[radius * np.cos(a), radius * np.sin(a), 0.1 + 0.05 * a]


def test_constraints_at_their_own_positions_change_nothing():
    X0 = _arc()
    np.testing.assert_allclose(lte(X0, [(0, X0[0], 200.0), (len(X0) - 1, X0[-1], 100.0)]), X0, atol=1e-9)
    assert laplacian(2).shape == (0, 2)


@pytest.mark.parametrize("delta", [(0.01, 0.0, 0.0), (0.0, -0.015, 0.005), (0.004, 0.004, -0.01)])
def test_refinement_moves_the_onset_keeps_the_end_and_fades_smoothly(delta):
    X0 = _arc()
    X = refine(X0, np.array(delta))
    np.testing.assert_allclose(X[0], X0[0] + delta, atol=0.001)
    np.testing.assert_allclose(X[-1], X0[-1], atol=0.001)
    shift = np.linalg.norm(X - X0, axis=1)
    assert np.all(np.diff(shift) <= 1e-6)  # the correction decays from the onset to the end
    assert np.abs(np.diff(X - X0, axis=0)).max() < 0.1 * np.linalg.norm(delta)  # no kink: spread over the segment


def test_contact_centre_is_the_middle_of_the_cloud_between_the_jaws():
    rng = np.random.default_rng(0)
    box = rng.uniform([-0.02, -0.01, -0.01], [0.04, 0.01, 0.01], (2000, 3))  # along the jaw axis x: −2 … 4 cm
    far = rng.uniform(-0.1, 0.1, (200, 3)) + [0.0, 0.3, 0.0]  # other objects: not between the jaws
    d = contact_correction(np.r_[box, far], np.zeros(3), np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(d, [0.01, 0.0, 0.0], atol=0.001)
    assert contact_correction(far, np.zeros(3), np.array([1.0, 0.0, 0.0])) is None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_augmentations_keep_the_ends_and_avoid_the_clearance_cloud(seed):
    rng = np.random.default_rng(seed)
    X = np.c_[np.linspace(0, 0.3, 41), np.zeros(41), np.full(41, 0.1)]  # a straight 30 cm carry along x
    c = len(X) // 2
    D = float(np.linalg.norm(X[-1] - X[1]))
    free = augment(X, rng)
    assert len(free) == 5
    for Y in free:
        np.testing.assert_allclose(Y[[0, -1]], X[[0, -1]], atol=0.002)
        off = Y[c] - X[c]
        assert 0.1 * D <= np.linalg.norm(off) <= 0.26 * D
        assert abs(off[0]) < 0.2 * np.linalg.norm(off)  # orthogonal to the tangent
    u = rng.normal(size=(3000, 3))
    cloud = X[c] + [0.0, 0.0, 0.06] + 0.05 * u / np.linalg.norm(u, axis=1, keepdims=True) * rng.random((3000, 1)) ** (1 / 3)
    kept = augment(X, np.random.default_rng(seed), cloud, tries=60)
    assert kept  # some directions are free
    for Y in kept:
        assert clearance_count(Y, cloud) <= 30
        assert Y[c, 2] - X[c, 2] < 0.03  # none goes up into the obstacle
