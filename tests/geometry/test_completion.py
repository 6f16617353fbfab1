"""Completion by lerp / slerp inside [first, last valid]; never extrapolated."""

import numpy as np
from scipy.spatial.transform import Rotation

from howtransfer.geometry import so3
from howtransfer.geometry.completion import complete


def test_gaps_are_filled_inside_and_left_invalid_outside():
    T = 12
    pos = np.arange(T * 3, dtype=float).reshape(T, 3)
    quat = Rotation.from_rotvec(np.outer(np.linspace(0, 1.0, T), [0, 0, 1])).as_quat()
    measured = np.zeros(T, bool)
    measured[[2, 3, 7, 9]] = True
    pos_in = np.where(measured[:, None], pos, np.nan)
    c = complete(pos_in, quat, measured)
    assert list(np.flatnonzero(c.valid)) == list(range(2, 10))
    assert list(np.flatnonzero(c.interpolated)) == [4, 5, 6, 8]
    assert np.isnan(c.pos[[0, 1, 10, 11]]).all() and np.isnan(c.quat_xyzw[[0, 1, 10, 11]]).all()
    np.testing.assert_allclose(c.pos[2:10], pos[2:10])  # linear data: lerp is exact
    np.testing.assert_allclose(so3.quat_angle(c.quat_xyzw[2:10], quat[2:10]), 0.0, atol=1e-7)  # constant rate: slerp exact


def test_nothing_measured_gives_all_invalid():
    c = complete(np.zeros((5, 3)), np.tile([0, 0, 0, 1.0], (5, 1)), np.zeros(5, bool))
    assert not c.valid.any() and np.isnan(c.pos).all()


def test_slerp_takes_shorter_arc_across_sign_flip():
    q0 = Rotation.from_rotvec([0, 0, 0.2]).as_quat()
    q1 = -Rotation.from_rotvec([0, 0, 0.4]).as_quat()
    c = complete(np.zeros((3, 3)), np.stack([q0, [np.nan] * 4, q1]), np.array([True, False, True]))
    np.testing.assert_allclose(np.degrees(so3.quat_angle(c.quat_xyzw[1], Rotation.from_rotvec([0, 0, 0.3]).as_quat())),
                               0.0, atol=1e-6)
