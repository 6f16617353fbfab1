"""Panda reachability (replay.embodiment=panda): differential IK with mink tracks a TCP path in
front of the robot within tolerance and inside the joint limits; a target out of reach, and
one behind the table's far edge, are reported at the first step that fails."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from howtransfer.geometry import se3
from howtransfer.replay import arm as A
from howtransfer.replay import gripper as G

REPO = Path(__file__).resolve().parents[2]
ASSETS = REPO / ".cache" / "models" / "robosuite"
TCP_OFFSET_M = 0.0934  # the floating gripper's TCP offset along the hand's +z (test_gripper checks it)


@pytest.fixture(scope="module")
def assets() -> Path:
    if not (ASSETS / G.ARM_XML).is_file():
        pytest.skip(f"robot models not installed: {ASSETS / G.ARM_XML} is absent (run `make env`)")
    return ASSETS


def _pick(T=60, shift=(0.0, 0.0, 0.0), seed=0):
    """A top-down pick-and-place path over the table: T (T, 4, 4) T_world_tcp [m]."""
    rng = np.random.default_rng(seed)
    R = np.stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]], axis=1)  # approach −z
    s = np.linspace(0, 1, T)
    a, b = rng.uniform(-0.15, 0.15, 2), rng.uniform(-0.15, 0.15, 2)
    P = np.c_[a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, 0.05 + 0.15 * np.sin(np.pi * s)] + np.asarray(shift)
    return se3.make(np.broadcast_to(R, (T, 3, 3)), P)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_pick_in_front_of_the_robot_is_reachable(assets, seed):
    seq = _pick(seed=seed)
    base = A.default_base(seq, [0.0, 0.0, 1.0], 0.0)
    model = A.arm_model(assets, base, TCP_OFFSET_M)
    r = A.reachability(model, seq)
    assert r.reason == "" and r.first_failure == -1, (r.reason, r.first_failure)
    assert r.pos_err_m.max() <= A.ArmParams().pos_tol_m and r.rot_err_rad.max() <= A.ArmParams().rot_tol_rad
    assert r.within_limits.all() and not r.self_collision.any()
    assert np.abs(np.diff(r.q, axis=0)).max() < 0.3  # tracked smoothly, no flips between neighbouring steps


def test_a_target_out_of_reach_is_reported_at_its_first_step(assets):
    seq = _pick(seed=3)
    base = A.default_base(seq, [0.0, 0.0, 1.0], 0.0)
    far = seq.copy()
    far[30:, :3, 3] += (base[:3, 0] * 1.2)  # from step 30 on, 1.2 m further away from the base
    r = A.reachability(A.arm_model(assets, base, TCP_OFFSET_M), far)
    assert r.reason == "unreachable" and 30 <= r.first_failure <= 31, (r.reason, r.first_failure)


def test_the_default_base_stands_where_the_episode_starts_facing_the_work_area():
    seq = _pick(seed=4)
    seq[0, :3, 3] = [-0.9, 0.0, 0.2]  # the hand starts at the person's side (−x), 0.35 m beyond the base
    base = A.default_base(seq, [0.0, 0.0, 1.0], 0.0)
    assert base[0, 3] < -0.4 and abs(base[2, 3]) < 1e-9  # on the table plane, on the start's side
    centre = seq[:, :3, 3].mean(axis=0)
    to_centre = centre[:2] - base[:2, 3]
    assert base[:2, 0] @ (to_centre / np.linalg.norm(to_centre)) > 0.99  # +x faces the work area


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_start_near_the_centre_does_not_put_the_base_under_the_hand(assets, seed):
    """The hand rests 0.35 m from the work area's centre: the preferred base (0.55 m from the centre
    towards the start) would stand 0.2 m from the start, where the Panda folds onto itself; the
    default base moves until every target is inside its reach, and IK tracks the whole episode."""
    seq = _pick(seed=seed)
    centre = seq[:, :3, 3].mean(axis=0)
    seq[0, :3, 3] = centre + [0.35 * np.cos(seed), 0.35 * np.sin(seed), 0.05]
    base = A.default_base(seq, [0.0, 0.0, 1.0], 0.0)
    assert A.reach_margin(seq[:, :3, 3], base) >= A.COMFORT_M
    r = A.reachability(A.arm_model(assets, base, TCP_OFFSET_M), seq)
    assert r.reason == "" and r.first_failure == -1, (r.reason, r.first_failure, r.pos_err_m.max())
