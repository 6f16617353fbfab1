"""The grasps stage's pure run on crafted hands: the template baseline is one thumb–index grasp
at the onset; a wrist gap inside one segment gives that segment grasp.no_wrist and the others
go on."""

from __future__ import annotations

import numpy as np

from howtransfer.geometry.so3 import quat_to_matrix
from howtransfer.grasp.config import GraspsConfig
from howtransfer.grasp.hypotheses import INDEX_TIP, MIDDLE_TIP, THUMB_TIP, WRIST
from howtransfer.grasp.stage import NO_WRIST, GraspsInputs, run

FPS = 30.0


def _hand(T=120, seed=0):
    """Joints (T, 21, 3) of a hand moving along x, thumb and index 6 cm apart along y, the
    middle finger 1 cm beyond the index; identity wrist orientation."""
    rng = np.random.default_rng(seed)
    J = np.zeros((T, 21, 3))
    base = np.c_[np.linspace(0.0, 0.3, T), np.zeros(T), np.full(T, 0.1)]
    J[:] = base[:, None, :]
    J[:, WRIST] += [-0.08, 0.0, 0.0]
    J[:, THUMB_TIP] += [0.0, -0.03, 0.0]
    J[:, INDEX_TIP] += [0.0, 0.03, 0.0]
    J[:, MIDDLE_TIP] += [0.0, 0.04, 0.0]
    J += rng.normal(0, 5e-4, J.shape)
    Tw = np.tile(np.eye(4), (T, 1, 1))
    Tw[:, :3, 3] = J[:, WRIST]
    return J, Tw


def test_template_is_one_thumb_index_grasp_at_the_onset():
    J, Tw = _hand()
    res = run(GraspsInputs(FPS, ((30, 60),), J, Tw), GraspsConfig(backend="template"))
    seg = res.segments[0]
    assert res.backend == "template" and len(seg.modes) == 1 and seg.frames_used == (30,)
    m = seg.modes[0]
    np.testing.assert_allclose(m.position, 0.5 * (J[30, THUMB_TIP] + J[30, INDEX_TIP]), atol=1e-9)
    R = quat_to_matrix(m.quat_xyzw)
    y = (J[30, INDEX_TIP] - J[30, THUMB_TIP]) / np.linalg.norm(J[30, INDEX_TIP] - J[30, THUMB_TIP])
    assert R[:, 1] @ y > 0.999  # closing axis thumb -> index
    assert R[:, 2] @ np.array([1.0, 0.0, 0.0]) > 0.99  # approach from the wrist
    assert len(seg.T_world_grasp_seqs[0]) == 31


def test_keypoint_modes_see_both_finger_pairs_where_the_template_takes_one():
    J, Tw = _hand(seed=1)
    kp = run(GraspsInputs(FPS, ((30, 60),), J, Tw), GraspsConfig())
    assert kp.segments[0].hypotheses > 1 and kp.segments[0].modes


def test_a_wrist_gap_inside_one_segment_gives_it_a_reason_and_the_other_goes_on():
    J, Tw = _hand(seed=2)
    Tw[70:75] = np.nan
    for backend in ("keypoints", "template"):
        res = run(GraspsInputs(FPS, ((10, 40), (60, 90)), J, Tw), GraspsConfig(backend=backend))
        assert [s.reason for s in res.segments] == ["", NO_WRIST]
        assert res.segments[0].modes and not res.segments[1].modes
