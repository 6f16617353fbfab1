"""Hysteresis verifier, Ψ_seg and phases on hand-made scores."""

import numpy as np

from howtransfer.contact.config import ContactsConfig
from howtransfer.contact.decode import (
    decode_contacts,
    hysteresis,
    intervals_to_mask,
    mask_to_intervals,
    segment_gate,
)


def test_hysteresis_opens_above_on_and_closes_after_gap():
    s = np.zeros(40)
    s[10:20] = 0.8
    s[20:22] = 0.2  # short dip below τ_off: shorter than the gap, stays open
    s[22:30] = 0.5  # between τ_off and τ_on keeps it open
    assert hysteresis(s, 0.6, 0.3, release_gap=3) == [(10, 29)]
    assert hysteresis(s, 0.6, 0.3, release_gap=2) == [(10, 19)]


def test_hysteresis_never_opens_below_on():
    s = np.full(30, 0.55)
    assert hysteresis(s, 0.6, 0.3, 2) == []


def test_hysteresis_rejects_bad_thresholds():
    import pytest

    with pytest.raises(ValueError, match="tau_on > tau_off"):
        hysteresis(np.zeros(3), 0.3, 0.3, 1)


def test_mask_interval_round_trip():
    m = np.array([0, 1, 1, 0, 0, 1, 0, 1], bool)
    iv = mask_to_intervals(m)
    assert iv == [(1, 2), (5, 5), (7, 7)]
    np.testing.assert_array_equal(intervals_to_mask(iv, len(m)), m)


def _cfg(**kw):
    return ContactsConfig(**kw)


def test_breaker_cannot_create_contact():
    fps = 30.0
    chi = np.zeros(120)
    for xi in (np.zeros(120), np.ones(120)):
        assert decode_contacts(chi, xi, np.zeros(120), np.zeros(120), fps, _cfg()).contacts == []


def test_breaker_vetoes_merge():
    fps = 30.0
    cfg = _cfg()
    chi = np.full(100, 0.3)
    verifier = [(10, 40), (45, 80)]
    backbone = [(5, 85)]
    quiet = np.zeros(100)
    assert segment_gate(verifier, backbone, chi, quiet, fps, cfg) == [(10, 80)]
    loud = quiet.copy()
    loud[42] = 1.0
    assert segment_gate(verifier, backbone, chi, loud, fps, cfg) == verifier


def test_short_spans_dropped_and_phases_cover_video():
    fps = 30.0
    chi = np.zeros(90)
    chi[10:13] = 0.9  # 3 frames < min_segment
    chi[30:70] = 0.9
    motion = np.zeros(90)
    motion[40:55] = 1.0
    alpha = np.clip(1 - np.abs(np.arange(90) - 50) / 40, 0, 1)
    d = decode_contacts(chi, np.zeros(90), alpha, motion, fps, _cfg())
    assert len(d.contacts) == 1
    s, e = d.contacts[0]
    assert abs(s - 30) <= 2 and abs(e - 69) <= 2
    labels = {p[2] for p in d.phases}
    assert {"hold", "object_motion", "place_release"} <= labels
    covered = sum(p[1] - p[0] + 1 for p in d.phases)
    assert covered == 90
