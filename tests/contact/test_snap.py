"""The two hand-event boundary steps of the contacts decoder (issue 16): snap_onset and
snap_release, each on crafted κ / wrist-rest traces where the right frame is known by hand."""

from __future__ import annotations

import numpy as np

from howtransfer.contact.config import ContactsConfig
from howtransfer.contact.decode import frames, refine_with_hand, snap_onset, snap_release

FPS = 30.0
CFG = ContactsConfig()
T = 150


def closure(on: int = 40, off: int = 90, level: float = 1.0) -> np.ndarray:
    """κ: 0, then ``level`` on frames [on, off), then 0 again."""
    k = np.zeros(T)
    k[on:off] = level
    return k


def rest_at(*runs: tuple[int, int]) -> np.ndarray:
    r = np.zeros(T, bool)
    for s, e in runs:
        r[s : e + 1] = True
    return r


def test_snap_onset_is_the_closure_crossing_plus_the_delay_without_a_rest():
    assert snap_onset((45, 95), closure(), rest_at(), FPS, CFG) == 40 + frames(CFG.onset_delay_s, FPS, 0)


def test_snap_onset_moves_half_way_to_the_midpoint_of_a_nearby_grasp_rest():
    a = 40 + frames(CFG.onset_delay_s, FPS, 0)
    got = snap_onset((45, 95), closure(), rest_at((44, 50)), FPS, CFG)
    assert got == int(round(0.5 * (a + 47))) and got != a


def test_snap_onset_ignores_a_rest_longer_than_rest_max():
    long_rest = (30, 30 + frames(CFG.rest_max_s, FPS) + 5)
    assert snap_onset((45, 95), closure(), rest_at(long_rest), FPS, CFG) == 40 + frames(CFG.onset_delay_s, FPS, 0)


def test_snap_onset_keeps_the_onset_when_the_closure_barely_rises():
    assert snap_onset((45, 95), closure(level=CFG.min_rise / 2), rest_at(), FPS, CFG) == 45


def test_snap_release_follows_the_carried_objects_arrival_on_the_table():
    placed = np.zeros(T, bool)
    placed[80] = True
    assert snap_release((45, 95), 43, closure(), rest_at(), FPS, CFG, placed=placed) == 80 + frames(CFG.place_dwell_s, FPS, 0)


def test_snap_release_leads_the_finger_opening_without_a_place_rest():
    assert snap_release((45, 95), 43, closure(), rest_at(), FPS, CFG) == 90 - frames(CFG.release_lead_s, FPS, 0)


def test_snap_release_is_the_place_rest_start_plus_the_dwell():
    assert snap_release((45, 95), 43, closure(), rest_at((70, 78)), FPS, CFG) == 70 + frames(CFG.release_dwell_s, FPS, 0)


def test_snap_release_skips_a_rest_in_the_air():
    h = np.full(T, 0.10)
    h[60:85] = 0.10 + 3 * CFG.place_height_tol_m  # the hand holds still above the table (pouring)
    got = snap_release((45, 95), 43, closure(), rest_at((70, 78)), FPS, CFG, wrist_height=h)
    assert got == 90 - frames(CFG.release_lead_s, FPS, 0)


def test_refine_with_hand_clamps_the_snapped_onset_to_the_snapping_reach():
    """A closure crossing at the edge of the reach plus the onset delay would move the onset
    beyond hand_snap_s; refine_with_hand stops it there."""
    W = frames(CFG.hand_snap_s, FPS)
    k = closure(on=40 + W)
    never_at_rest = np.full(T, 1.0)
    assert snap_onset((40, 95), k, rest_at(), FPS, CFG) == 40 + W + frames(CFG.onset_delay_s, FPS, 0)
    ((ns, _),) = refine_with_hand([(40, 95)], k, never_at_rest, FPS, CFG)
    assert ns == 40 + W
