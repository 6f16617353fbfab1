"""Grasp modes from noisy SE(3) hypotheses (App. C): DBSCAN under the normalised SE(3)
distance recovers each mode, drops isolated outliers and ignores quaternion signs."""

import numpy as np
import pytest

from howtransfer.geometry.so3 import quat_angle, quat_from_rotvec, quat_multiply
from howtransfer.grasp.cluster import grasp_modes, se3_distances

# three grasp modes of one object: two from the side 10 cm apart, one from the top (90° off)
MODES_P = np.array([[0.0, 0.0, 0.05], [0.10, 0.0, 0.05], [0.0, 0.0, 0.05]])
MODES_Q = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0], quat_from_rotvec(np.array([np.pi / 2, 0.0, 0.0]))])


def _hypotheses(rng, n_per=20, n_out=5, sigma_t=0.003, sigma_r=0.05):
    p, q, lab = [], [], []
    for k in range(len(MODES_P)):
        p.append(MODES_P[k] + rng.normal(0, sigma_t, (n_per, 3)))
        q.append(quat_multiply(np.broadcast_to(MODES_Q[k], (n_per, 4)), quat_from_rotvec(rng.normal(0, sigma_r, (n_per, 3)))))
        lab += [k] * n_per
    p.append(rng.uniform(-0.3, 0.3, (n_out, 3)) + [0, 0.5, 0])  # isolated hypotheses far from every mode
    u = rng.normal(size=(n_out, 4))
    q.append(u / np.linalg.norm(u, axis=1, keepdims=True))
    lab += [-1] * n_out
    q = np.concatenate(q)
    q *= np.where(rng.random(len(q)) < 0.5, -1.0, 1.0)[:, None]  # arbitrary signs
    return np.concatenate(p), q, np.array(lab)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_mode_is_recovered_and_outliers_dropped(seed):
    p, q, lab = _hypotheses(np.random.default_rng(seed))
    modes = grasp_modes(p, q)
    assert len(modes) == 3
    found = set()
    for m in modes:
        k = int(np.argmin(np.linalg.norm(MODES_P - m.position, axis=1) + quat_angle(MODES_Q, np.broadcast_to(m.quat_xyzw, (3, 4)))))
        found.add(k)
        assert np.linalg.norm(m.position - MODES_P[k]) < 0.003
        assert float(quat_angle(m.quat_xyzw, MODES_Q[k])) < 0.05
        assert set(lab[m.members]) == {k}  # no outlier and no other mode's hypothesis
    assert found == {0, 1, 2}


def test_distance_ignores_quaternion_sign_and_scales_by_the_paper_factors():
    p = np.array([[0.0, 0, 0], [0.02, 0, 0], [0.0, 0, 0]])
    q = np.array([[0, 0, 0, 1.0], [0, 0, 0, -1.0], quat_from_rotvec(np.array([0.0, 0.0, 0.45]))])
    d = se3_distances(p, q)
    assert d[0, 1] == pytest.approx(1.0)  # ε_t = 2 cm, and q ≡ −q
    assert d[0, 2] == pytest.approx(1.0)  # ε_r = 0.45 rad


def test_too_few_hypotheses_give_no_mode():
    rng = np.random.default_rng(3)
    p, q, _ = _hypotheses(rng, n_per=3, n_out=0)
    assert grasp_modes(p, q) == []


def test_medoid_stands_for_hypotheses_too_spread_to_cluster():
    from howtransfer.grasp.cluster import medoid_mode

    p = np.array([[0.0, 0, 0], [0.03, 0, 0], [0.06, 0, 0]])  # 3 cm apart: no pair within ε_t
    q = np.tile([0.0, 0, 0, 1], (3, 1))
    assert grasp_modes(p, q) == []
    m = medoid_mode(p, q)
    np.testing.assert_allclose(m.position, [0.03, 0, 0])
    assert m.support == 1 and medoid_mode(np.zeros((0, 3)), np.zeros((0, 4))) is None
