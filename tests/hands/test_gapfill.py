"""The second pass on missed frames (hands_2d.gap_fill, issue 14): where it looks, what it keeps,
and that frames with a hand cost nothing. A stand-in detector finds the hand when the region it
is given contains it; the real recording is in test_caliscope_real.py."""

import numpy as np
import pytest
from hands.hand_sim import hand_keypoints, stereo_cameras

from howtransfer.hands import roi
from howtransfer.hands.config import Hands2DConfig
from howtransfer.hands.gapfill import distinct, fill_gaps, fill_views, predicted_boxes, stereo_check
from howtransfer.hands.types import HandDetection, bbox_of

SPEED = 25.0  # px per frame: the region around one frame's box (3 x 30 px) misses the hand 2 frames on


def _hand(f, label="right", x0=100.0, source="full"):
    rng = np.random.default_rng(f)
    kp = np.array([x0 + SPEED * f, 200.0]) + rng.uniform(0, 30, (21, 2))
    kp[0] = [x0 + SPEED * f + 15, 215.0]
    return HandDetection(frame=f, score=0.9, handedness=label, keypoints_2d=kp, bbox=bbox_of(kp), source=source)


class Finder:
    """Finds the hand of frame f (variant 0) when its wrist is inside the region around the box;
    with ``false_at_variant``, that variant also finds a false hand."""

    def __init__(self, findable, false_at_variant=None):
        self.findable, self.false_at_variant, self.calls = set(findable), false_at_variant, []

    def __call__(self, rgb, box, f, variant):
        self.calls.append((f, variant))
        region = roi.around(box, 3.0, 40.0, (1280, 720))
        h = _hand(f, source="gap")
        w = h.keypoints_2d[0]
        if variant == self.false_at_variant:
            return [h]
        inside = region[0] <= w[0] <= region[2] and region[1] <= w[1] <= region[3]
        return [h] if variant == 0 and f in self.findable and inside else []


def _frames(n):
    return ((i, np.zeros((4, 4, 3), np.uint8)) for i in range(n))


def test_missed_frames_are_found_forwards_and_backwards_through_a_chain():
    first = [_hand(f) for f in (3, 4, 6, 7, 8, 9)]  # missed: 0-2 (before the hand is first found) and 5
    finder = Finder(findable=range(10))
    found = fill_gaps(_frames(10), first, "right", finder, memory=5, n_frames=10)
    assert [d.frame for d in found] == [0, 1, 2, 5]
    assert {d.source for d in found} == {"gap"}
    # frame 0 is 75 px from frame 3: found only through frames 2 and 1; frames with a hand are never searched
    assert {f for f, _ in finder.calls} == {0, 1, 2, 5}


def test_a_hand_out_of_sight_is_searched_only_within_memory_and_nothing_is_decoded_without_a_miss():
    first = [_hand(f) for f in range(20, 25)]
    finder = Finder(findable=())
    assert fill_gaps(_frames(40), first, "right", finder, memory=3) == []
    assert sorted({f for f, _ in finder.calls}) == [17, 18, 19, 25, 26, 27]

    def no_decode():
        raise AssertionError("decoded although no frame misses")
        yield

    assert fill_gaps(no_decode(), [_hand(f) for f in range(5)], "right", finder, memory=3, n_frames=5) == []


def test_relaxed_variants_need_the_other_view_and_a_mislabelled_hand_is_not_searched_again():
    first = [_hand(f) for f in (0, 1, 3)]
    liar = Finder(findable=(), false_at_variant=1)  # only the relaxed variant "finds" a hand
    assert fill_gaps(_frames(4), first, "right", liar, memory=3, n_variants=2) == []  # nobody to check it
    assert [d.frame for d in fill_gaps(_frames(4), first, "right", liar, memory=3, n_variants=2,
                                       check=lambda d: True)] == [2]
    assert fill_gaps(_frames(4), first, "right", Finder(range(4)), memory=3, check=lambda d: False) == []
    # frame 2 has the hand, labelled "left": the label vote relabels it, the second pass leaves it
    finder = Finder(findable=range(4))
    assert fill_gaps(_frames(4), [*first, _hand(2, "left")], "right", finder, memory=3) == []
    assert finder.calls == []


def _world_hand():
    return hand_keypoints(0.3) + np.array([0.0, 0.0, 0.05])  # (21, 3) [m], 5 cm above the origin


def _stereo_hand(frame=0, shift_px=0.0):
    cams = {c.name: c for c in stereo_cameras()}
    X = hand_keypoints(0.3)  # (21, 3) in the wrist frame [m]
    Xw = _world_hand()
    dets = {}
    for v, cam in cams.items():
        uv = cam.project(Xw) + (np.array([0.0, shift_px]) if v == "right" else 0.0)
        dets[v] = HandDetection(frame=frame, score=0.9, handedness="right", keypoints_2d=uv, bbox=bbox_of(uv),
                                keypoints_3d_hand=X - X.mean(axis=0))
    return cams, dets


def test_the_other_view_predicts_the_box_and_checks_what_is_found():
    cams, dets = _stereo_hand()
    boxes = predicted_boxes(dets["left"], cams["left"], cams["right"], (0.7, 1.0, 1.4))
    assert len(boxes) == 3
    np.testing.assert_allclose(boxes[1], dets["right"].bbox, atol=2.0)  # the metric hand at its own depth
    centres = [(b[:2] + b[2:]) / 2 for b in boxes]
    assert np.linalg.norm(centres[0] - centres[2]) > 20  # nearer and farther slide along the epipolar line
    no_3d = HandDetection(frame=0, score=0.9, handedness="right", keypoints_2d=dets["left"].keypoints_2d)
    assert predicted_boxes(no_3d, cams["left"], cams["right"], (1.0,)) == []
    assert stereo_check(cams["right"], dets["right"], [(cams["left"], dets["left"])]) is True
    _, off = _stereo_hand(shift_px=100.0)  # across the epipolar lines (the baseline is along x); hand 137 px
    assert stereo_check(cams["right"], off["right"], [(cams["left"], dets["left"])]) is False
    assert stereo_check(cams["right"], dets["right"], []) is None
    # misplaced along the epipolar lines (the hand 1.6x farther along the left view's rays): no
    # reprojection error, but the hand triangulates at a wrong depth, so at a wrong size
    c = cams["left"].center_world
    far = c + 1.6 * (_world_hand() - c)
    uv = cams["right"].project(far)
    np.testing.assert_allclose(cams["left"].project(far), dets["left"].keypoints_2d, atol=1e-6)
    moved = HandDetection(frame=0, score=0.9, handedness="right", keypoints_2d=uv, bbox=bbox_of(uv),
                          keypoints_3d_hand=dets["right"].keypoints_3d_hand)
    assert stereo_check(cams["right"], moved, [(cams["left"], dets["left"])]) is False


def test_a_view_missing_the_hand_is_searched_where_the_other_view_sees_it():
    cams, dets = _stereo_hand(frame=4)
    calls = []

    def detect(rgb, box, f, variant):  # the right hand of frame 4, when the region holds its wrist
        calls.append(f)
        r, w = roi.around(box, 3.0, 96.0, (640, 480)), dets["right"].keypoints_2d[0]
        return [dets["right"]] if f == 4 and r[0] <= w[0] <= r[2] and r[1] <= w[1] <= r[3] else []

    out = fill_views({"left": [dets["left"]], "right": []}, {v: (lambda: _frames(6)) for v in cams}, cams, "right",
                     detect, memory=1, factors=(1.0,), n_frames=6)
    assert [d.frame for d in out["right"]] == [4] and len(out["left"]) == 1
    assert calls == [3, 5, 4]  # the left view's misses next to its hand, then the right view's frame 4
    assert fill_views({"left": [], "right": []}, {v: (lambda: _frames(6)) for v in cams}, cams, "right",
                      detect, memory=2) == {"left": [], "right": []}


@pytest.mark.parametrize("missing", ["keypoints_3d_hand", "camera"])
def test_bad_input_gives_no_hint_never_a_crash(missing):
    cams, dets = _stereo_hand()
    d = dets["left"]
    if missing == "keypoints_3d_hand":
        d = HandDetection(frame=0, score=0.9, handedness="right", keypoints_2d=d.keypoints_2d,
                          keypoints_3d_hand=np.full((21, 3), np.nan))
        assert predicted_boxes(d, cams["left"], cams["right"], (1.0,)) == []
    else:  # views without a camera: their own detections only, unchecked
        out = fill_views({"a": [_hand(0), _hand(2)], "b": []}, {"a": lambda: _frames(3), "b": lambda: _frames(3)},
                         None, "right", Finder(range(3)), memory=3, n_frames=3)
        assert [x.frame for x in out["a"]] == [0, 2, 1] and out["b"] == []


def test_each_view_can_have_its_own_detector():
    """{view: detector}: a view is searched only with its own (the region detector bound to that
    view's expected hand size, RegionDetector.view)."""
    a, b = Finder(range(3)), Finder(range(3))
    out = fill_views({"a": [_hand(0), _hand(2)], "b": [_hand(0), _hand(2)]},
                     {"a": lambda: _frames(3), "b": lambda: _frames(3)}, None, "right", {"a": a, "b": b},
                     memory=3, n_frames=3)
    assert [x.frame for x in out["a"]] == [0, 2, 1] and [x.frame for x in out["b"]] == [0, 2, 1]
    assert [f for f, _ in a.calls] == [1] and [f for f, _ in b.calls] == [1]


def test_boxes_one_region_covers_are_searched_once():
    a = np.array([100.0, 100.0, 140.0, 140.0])
    boxes = distinct([a, a + 10, a + [0, 0, 60, 60], a + 100])  # shifted a quarter: same; 2.5x larger; far
    assert [b.tolist() for b in boxes] == [a.tolist(), (a + [0, 0, 60, 60]).tolist(), (a + 100).tolist()]


def test_a_hand_gone_from_the_view_costs_patience_searches_not_memory():
    first = [_hand(f) for f in range(20, 25)]
    finder = Finder(findable=())
    assert fill_gaps(_frames(60), first, "right", finder, memory=15, patience=3, n_frames=60) == []
    assert sorted({f for f, _ in finder.calls}) == [17, 18, 19, 25, 26, 27]
    # a chain keeps going while it finds the hand
    finder = Finder(findable=range(10, 20))
    found = fill_gaps(_frames(30), first, "right", finder, memory=15, patience=2, n_frames=30)
    assert [d.frame for d in found] == list(range(10, 20))


def test_short_gaps_between_two_hands_are_left_to_the_wrist_track():
    first = [_hand(f) for f in (0, 1, 3, 4, 8, 9)]  # gaps: frame 2 (1 frame), frames 5-7 (3 frames)
    finder = Finder(findable=range(10))
    assert [d.frame for d in fill_gaps(_frames(10), first, "right", finder, memory=5, skip_gaps=2, n_frames=10)] == [5, 6, 7]
    assert {f for f, _ in finder.calls} == {5, 6, 7}
    cfg = Hands2DConfig()
    assert cfg.gap_skip_frames(30.0) == 3 and cfg.gap_skip_frames(6.0) == 0  # 0.1 s: caliscope's 6 fps gaps are searched
    # ... but not between two small hands (box under small_px): there a region fixes the palm detector's resolution
    finder = Finder(findable=range(10))
    found = fill_gaps(_frames(10), first, "right", finder, memory=5, skip_gaps=2, small_px=100.0, n_frames=10)
    assert [d.frame for d in found] == [2, 5, 6, 7]
    assert Hands2DConfig().small_hand_px((1280, 720)) == pytest.approx(102.4)
    # ... and a small hand is searched in every missed frame within memory, patience or not
    gone = [_hand(f) for f in range(20, 25)]
    finder = Finder(findable=())
    fill_gaps(_frames(60), gone, "right", finder, memory=6, patience=3, small_px=100.0, n_frames=60)
    assert sorted({f for f, _ in finder.calls}) == [*range(14, 20), *range(25, 31)]
