"""Ground truth of the generator (issue 3 "what it must show"), over every task family."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from howtransfer.synth import NEGATIVE_FAMILIES, POSITIVE_FAMILIES, TASK_FAMILIES
from howtransfer.synth.hand import wrist_frame
from howtransfer.synth.scene import lowest_z


def _dlt(Ps: list[np.ndarray], xys: list[np.ndarray]) -> np.ndarray:
    """(N, 3) points from per-view (3, 4) normalised projections and (N, 2) normalised coords."""
    out = np.empty((len(xys[0]), 3))
    for n in range(len(out)):
        A = np.concatenate(
            [[xy[n, 0] * P[2] - P[0], xy[n, 1] * P[2] - P[1]] for P, xy in zip(Ps, xys, strict=True)]
        )
        X = np.linalg.svd(A)[2][-1]
        out[n] = X[:3] / X[3]
    return out


@pytest.mark.parametrize("family", TASK_FAMILIES)
def test_triangulating_clean_projections_recovers_keypoints(family_demos, family):
    d = family_demos[family]
    cams = list(d.cameras.values())
    uv = [d.keypoints_2d_clean[c.name].reshape(-1, 2) for c in cams]
    ok = np.all([np.isfinite(u).all(axis=1) for u in uv], axis=0)
    assert ok.mean() > 0.9
    xyz = _dlt(
        [c.P_normalized for c in cams], [c.undistort_normalized(u[ok]) for c, u in zip(cams, uv, strict=True)]
    )
    err = np.linalg.norm(xyz - d.keypoints_3d.reshape(-1, 3)[ok], axis=1)
    assert err.max() < 1e-3, f"max triangulation error {err.max() * 1e3:.3f} mm"


def _moves(T: np.ndarray) -> np.ndarray:
    """(T,) bool: frame f differs from frame f-1 (frame 0: False)."""
    diff = np.abs(np.diff(T, axis=0)).reshape(len(T) - 1, -1).max(axis=1) > 1e-9
    return np.r_[False, diff]


@pytest.mark.parametrize("family", TASK_FAMILIES)
def test_objects_move_only_inside_contacts(family_demos, family):
    d = family_demos[family]
    for oid, T in d.T_world_objects.items():
        allowed = np.zeros(d.n_frames, dtype=bool)
        for (on, rel), held in zip(d.contacts, d.manipulated, strict=True):
            if held == oid:
                allowed[on + 1 : rel + 1] = True
        for a, b in d.free_motion:  # a dropped object falls after its release
            held = d.manipulated[[r for _, r in d.contacts].index(a - 1)]
            if held == oid:
                allowed[a : b + 1] = True
        moving = _moves(T)
        assert not (moving & ~allowed).any(), (
            f"{oid} moves outside contact at frames {np.nonzero(moving & ~allowed)[0]}"
        )
        if family in POSITIVE_FAMILIES and oid in d.manipulated:
            assert moving.any()


@pytest.mark.parametrize("family", TASK_FAMILIES)
def test_objects_never_penetrate_the_table(family_demos, family):
    d = family_demos[family]
    for oid, T in d.T_world_objects.items():
        prims = d.scene.object(oid).prims
        low = np.array([lowest_z(prims, t) for t in T])
        assert low.min() > -1e-6, f"{oid} enters the table by {-low.min() * 1e3:.3f} mm"
        resting = ~_moves(T)
        # at rest the object stands on the table (not floating), except while held still
        held = np.zeros(d.n_frames, dtype=bool)
        for on, rel in d.contacts:
            held[on : rel + 1] = True
        assert np.abs(low[resting & ~held]).max() < 1e-6


@pytest.mark.parametrize("family", POSITIVE_FAMILIES)
def test_held_object_keeps_a_fixed_offset_from_the_wrist(family_demos, family):
    d = family_demos[family]
    assert d.contacts
    for (on, rel), oid in zip(d.contacts, d.manipulated, strict=True):
        T_wrist_obj = np.linalg.inv(d.T_world_wrist[on : rel + 1]) @ d.T_world_objects[oid][on : rel + 1]
        assert np.abs(T_wrist_obj - T_wrist_obj[0]).max() < 1e-6


@pytest.mark.parametrize("family", POSITIVE_FAMILIES)
def test_closure_starts_before_onset_and_opens_after_release(family_demos, family):
    d = family_demos[family]
    k = d.kappa
    for on, rel in d.contacts:
        before = k[max(0, on - 20) : on + 1]
        assert k[on] - before.min() > 0.05, "fingers must already be closing at the onset"
        assert k[rel + 1] >= k[rel] - 1e-9 and k[rel] > 0.2, "fingers open only after the release"
        assert np.isclose(k[min(len(k) - 1, rel + 40)], 0.0) or k[-1] == 0.0


@pytest.mark.parametrize("family", NEGATIVE_FAMILIES)
def test_negatives_have_no_contact_and_no_object_motion(family_demos, family):
    d = family_demos[family]
    assert d.contacts == [] and d.manipulated == []
    assert all(not _moves(T).any() for T in d.T_world_objects.values())
    if family == "neg_close_air":
        assert d.kappa.max() > 0.5  # the hand does close


def test_annotations_follow_corpus_format(family_demos):
    d = family_demos["multi_stage"]
    a = d.annotations()
    assert a["hand"] == "right" and a["task_family"] == "multi_stage"
    assert len(a["contacts"]) == len(a["manipulated"]) == 2
    assert all(0 <= on < rel < d.n_frames for on, rel in a["contacts"])
    assert a["contacts"][0][1] < a["contacts"][1][0]
    kp = np.asarray(a["keypoints_3d"]).reshape(-1, 21, 3)
    assert kp.shape[0] == d.n_frames == len(a["wrist"])
    wrist = np.asarray(a["wrist"])
    T = wrist_frame(kp)  # CORPUS_FORMAT definition, from the (rounded) keypoints
    assert np.abs(wrist[:, :3] - T[:, :3, 3]).max() < 1e-5
    dq = Rotation.from_quat(wrist[:, 3:]).inv() * Rotation.from_matrix(T[:, :3, :3])
    assert np.rad2deg(dq.magnitude()).max() < 0.01
    assert set(a["objects"]) == {o.object_id for o in d.scene.objects}
    assert all(len(v) == d.n_frames and len(v[0]) == 7 for v in a["objects"].values())
    dj = d.demo_json()
    assert set(dj["views"]) == {"left", "right"} and dj["units"] == "m" and dj["task"]
    for v in dj["views"].values():
        R = np.asarray(v["T_world_camera"])[:3, :3]
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-9 and np.linalg.det(R) > 0


def test_cameras_are_d435_like_and_apart(family_demos):
    for d in family_demos.values():
        cams = list(d.cameras.values())
        assert 0.4 <= np.linalg.norm(cams[0].center_world - cams[1].center_world) <= 1.3
        for c in cams:
            assert 590 < c.K[0, 0] < 640 and c.image_size == (640, 480)
            assert c.center_world[2] > 0.2  # above the table
