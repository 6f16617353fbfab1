"""Cue normalisation invariants, hand cues, threshold baseline, backend errors."""

import numpy as np
import pytest

from howtransfer.contact.config import (
    ContactsConfig,
    HandCuesConfig,
    ObjectProposalsConfig,
    SceneGeometryConfig,
)
from howtransfer.contact.cues import (
    articulation_for_closure,
    compute_hand_cues,
    robust_normalize,
    robust_normalize_dec,
)
from howtransfer.contact.threshold import threshold_contacts
from howtransfer.errors import BackendUnavailableError


@pytest.mark.parametrize("seed", [3, 4])
def test_robust_normalize_invariants(seed):
    x = np.random.default_rng(seed).normal(size=200)
    r = robust_normalize(x)
    assert r.min() >= 0 and r.max() <= 1
    np.testing.assert_allclose(robust_normalize(3.0 * x + 7.0), r, atol=1e-6)  # affine invariant
    assert np.all(np.diff(r[np.argsort(x)]) >= -1e-12)  # monotone
    np.testing.assert_allclose(robust_normalize_dec(x), 1 - r)
    assert np.mean(r == 0) == pytest.approx(0.1, abs=0.02) and np.mean(r == 1) == pytest.approx(0.1, abs=0.02)


def test_min_range_floor_keeps_flat_cue_low():
    x = 0.2 + 0.01 * np.random.default_rng(0).normal(size=100)
    assert robust_normalize(x, min_range=0.35).max() < 0.2


def _stream(T=150, fps=30.0):
    closure = np.zeros(T)
    closure[50:100] = 1.2
    art = np.repeat(closure[:, None], 15, axis=1)
    wrist = np.zeros((T, 3))
    wrist[:, 0] = np.linspace(0, 0.3, T)
    return np.ones(T, bool), art, wrist, fps


def test_hand_cues_closure_and_active_range():
    valid, art, wrist, fps = _stream()
    c = compute_hand_cues(valid, art, wrist, fps, HandCuesConfig())
    assert c.closure[70] > 0.9 and c.closure[10] < 0.1
    assert any(s <= 50 and e >= 99 for s, e in c.active_ranges)
    valid[:] = False
    off = compute_hand_cues(valid, art, wrist, fps, HandCuesConfig())
    assert not off.closure_enabled and off.closure.max() == 0


@pytest.mark.parametrize("measure", ["tips", "both"])
@pytest.mark.parametrize("grasp", ["power", "pinch"])
def test_tip_closure_follows_the_fingers_not_the_hand_pose_or_size(grasp, measure):
    """κ from fingertip-to-wrist distances (alone or averaged with the flexion angles): high
    while the fingers are closed, and a rigid motion of the hand (turning, moving) or a
    bigger hand does not change it."""
    from scipy.spatial.transform import Rotation

    from howtransfer.synth.hand import keypoints_hand

    fps, T = 30.0, 150
    rng = np.random.default_rng(1)
    closure = np.clip((np.arange(T) - 50) / 10.0, 0, 1) * np.clip((110 - np.arange(T)) / 10.0, 0, 1)
    rot = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, (T, 3)), axis=0))
    joints = np.stack([rot[t].apply(keypoints_hand(closure[t], grasp, 1.2)) + [0.01 * t, 0.2, 0.1] for t in range(T)])
    valid = np.ones(T, bool)
    cfg = HandCuesConfig(closure_measure=measure)
    art = articulation_for_closure(np.zeros((T, 15)), joints, valid, fps, cfg)
    k = compute_hand_cues(valid, art, joints[:, 0], fps, cfg).closure
    assert k[70:90].min() > 0.8 and k[:40].max() < 0.2 and k[125:].max() < 0.2
    open_hand = np.stack([rot[t].apply(keypoints_hand(0.0, grasp, 1.2)) + [0.01 * t, 0.2, 0.1] for t in range(T)])
    k_open = compute_hand_cues(valid, articulation_for_closure(np.zeros((T, 15)), open_hand, valid, fps, cfg), open_hand[:, 0], fps, cfg).closure
    assert k_open.max() < 0.2


def test_threshold_baseline_uses_thumb_index_distance():
    T = 90
    j = np.zeros((T, 21, 3))
    j[:, 9] = [0.09, 0, 0]  # palm length 9 cm
    j[:, 4] = [0.1, 0.05, 0]
    j[:, 8] = [0.1, -0.05, 0]  # open: 10 cm apart
    j[30:60, 8] = [0.1, 0.04, 0]  # closed: 1 cm apart
    spans, _ = threshold_contacts(j, 30.0, ContactsConfig())
    assert len(spans) == 1 and abs(spans[0][0] - 30) <= 2 and abs(spans[0][1] - 59) <= 2


def test_backends_name_what_is_missing():
    from howtransfer.contact import da3_backend, sam_backend

    with pytest.raises(BackendUnavailableError, match="sam_checkpoint"):
        sam_backend.check_available(ObjectProposalsConfig(backend="sam"))
    with pytest.raises(BackendUnavailableError, match="da3_checkpoint"):
        da3_backend.check_available(SceneGeometryConfig(backend="da3"))


def test_no_object_is_a_reason_code():
    from howtransfer.contact.binding import bind
    from howtransfer.contact.config import ObjectCapsuleConfig
    from howtransfer.errors import ContactError

    with pytest.raises(ContactError, match="no object proposal") as e:
        bind({"left": [], "right": []}, {}, np.zeros((5, 21, 3)), [], [0, 0, 1], 0.0, ObjectCapsuleConfig())
    assert e.value.code == "contact.no_object"


def test_diagnostic_png():
    from howtransfer.contact.diagnostics import diagnostic_png

    png = diagnostic_png({"chi": np.linspace(0, 1, 50), "kappa": np.zeros(50)}, [[10, 20]], [[12, 22]], title="x")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_short_keypoint_gaps_are_filled_long_ones_are_not():
    from howtransfer.contact.cues import complete_joints

    T = 40
    j = np.zeros((T, 21, 3))
    j[:, :, 0] = np.arange(T)[:, None] * 0.01  # moving along x
    j[10:13, 8] = np.nan  # the index tip drops out for 3 frames (0.1 s)
    j[20:35, 4] = np.nan  # the thumb tip for 15 frames (0.5 s)
    j[0, 12] = np.nan  # a gap at the start is not interior
    out = complete_joints(j, fps=30.0, max_gap_s=0.3)
    np.testing.assert_allclose(out[10:13, 8, 0], np.arange(10, 13) * 0.01)
    assert np.isnan(out[20:35, 4]).all()
    assert np.isnan(out[0, 12]).all()
    assert np.isfinite(out[:, 0]).all()
