"""Grasp propagation g_t = T_w(t) T_w(s_k)⁻¹ g⁰: the gripper is rigid with the wrist."""

import numpy as np
import pytest

from howtransfer.geometry import se3
from howtransfer.grasp.propagate import propagate_grasp


def _wrist(rng, T=40):
    xi = np.cumsum(rng.normal(0, 0.05, (T, 6)), axis=0)
    return np.stack([se3.exp(x) for x in xi])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_onset_grasp_kept_and_wrist_relative_transform_constant(seed):
    rng = np.random.default_rng(seed)
    Tw = _wrist(rng)
    g0 = se3.exp(rng.normal(0, 0.3, 6))
    g = propagate_grasp(Tw, 10, 30, g0)
    assert g.shape == (21, 4, 4)
    np.testing.assert_allclose(g[0], g0, atol=1e-12)
    rel = se3.inverse(Tw[10:31]) @ g
    np.testing.assert_allclose(rel, np.broadcast_to(rel[0], rel.shape), atol=1e-12)


def test_a_translated_wrist_translates_the_gripper():
    Tw = np.stack([se3.make(np.eye(3), np.array([0.01 * t, 0.0, 0.0])) for t in range(10)])
    g0 = se3.make(np.eye(3), np.array([0.0, 0.05, 0.02]))
    g = propagate_grasp(Tw, 2, 9, g0)
    np.testing.assert_allclose(g[:, :3, 3] - g0[:3, 3], np.c_[0.01 * np.arange(8), np.zeros((8, 2))], atol=1e-12)


def test_bad_segments_are_refused():
    Tw = np.stack([np.eye(4)] * 5)
    with pytest.raises(ValueError, match="outside"):
        propagate_grasp(Tw, 3, 7, np.eye(4))
    Tw[2] = np.nan
    with pytest.raises(ValueError, match="missing"):
        propagate_grasp(Tw, 1, 3, np.eye(4))
