"""Regions of interest for small hands (issue 14): the work area, tiles, and MediaPipe finding a
real hand photo shrunk to ~40 px in a 1280x720 frame only through a region."""

import numpy as np
import pytest
from hands import real_corpus
from hands.hand_sim import stereo_cameras

from howtransfer.hands import roi
from howtransfer.hands.config import Hands2DConfig
from howtransfer.hands.mediapipe_backend import detect_hands_mediapipe

MODEL = real_corpus.REPO / ".cache" / "models" / "hand_landmarker.task"


def test_work_area_is_the_table_both_views_see():
    cams = {c.name: c for c in stereo_cameras()}
    areas = roi.work_area(cams, [0.0, 0.0, 1.0], 0.0)
    assert set(areas) == {"left", "right"}
    for v, (box, hand_px) in areas.items():
        assert 0 <= box[0] < box[2] <= 639 and 0 <= box[1] < box[3] <= 479
        depth = np.linalg.norm(cams[v].center_world)
        assert hand_px == pytest.approx(615.0 * roi.HAND_LENGTH_M / depth, rel=0.3)
    assert roi.work_area(cams, None, None) == {}  # no table plane: no work area


def test_tiles_cover_the_box_and_regions_stay_in_the_image():
    box = np.array([100.0, 50.0, 900.0, 450.0])
    ts = roi.tiles(box, 300.0)
    assert len(ts) == 4 * 2  # 800 x 400 px in 300 px tiles overlapping by a quarter
    grid = np.stack(np.meshgrid(np.linspace(100, 900, 41), np.linspace(50, 450, 21)), -1).reshape(-1, 2)
    covered = np.zeros(len(grid), bool)
    for t in ts:
        assert t[2] - t[0] == pytest.approx(300.0)
        covered |= (grid[:, 0] >= t[0]) & (grid[:, 0] <= t[2]) & (grid[:, 1] >= t[1]) & (grid[:, 1] <= t[3])
    assert covered.all()
    r = roi.around(np.array([1250.0, 700.0, 1270.0, 715.0]), 3.0, 96.0, (1280, 720))
    assert r[2] <= 1280 and r[3] <= 720 and r[2] - r[0] == pytest.approx(96.0)


@pytest.mark.real
def test_a_small_real_hand_is_found_only_through_a_region():
    import cv2

    if not MODEL.is_file():
        pytest.skip(f"MediaPipe hand model not installed at {MODEL}: run `make models`")
    if not real_corpus.HAND_PHOTOS.is_dir():
        pytest.skip(f"real data not available: {real_corpus.HAND_PHOTOS} is absent")
    for p in sorted(real_corpus.HAND_PHOTOS.glob("*.jpg")):
        small = cv2.resize(cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB), None, fx=0.2, fy=0.2,
                           interpolation=cv2.INTER_AREA)
        h, w = small.shape[:2]  # 40-128 px: the hand itself ~30-60 px
        canvas = np.full((720, 1280, 3), 90, np.uint8)
        canvas[300:300 + h, 700:700 + w] = small
        frames = [(i, canvas) for i in range(6)]
        area = (np.array([0.0, 0.0, 1279.0, 719.0]), 0.5 * max(h, w))
        kw = dict(model_asset_path=str(MODEL), work_area=area)
        assert list(detect_hands_mediapipe(iter(frames), 30.0, Hands2DConfig(hand="auto", roi="off"), **kw)) == []
        dets = list(detect_hands_mediapipe(iter(frames), 30.0, Hands2DConfig(hand="auto"), **kw))
        assert {d.frame for d in dets} == set(range(6)), p.name  # found by the tile search, then tracked
        assert {d.source for d in dets} == {"roi"}
        for d in dets:  # keypoints in full-frame pixels, on the pasted photo
            assert (d.keypoints_2d[:, 0] > 700 - 15).all() and (d.keypoints_2d[:, 0] < 700 + w + 15).all()
            assert (d.keypoints_2d[:, 1] > 300 - 15).all() and (d.keypoints_2d[:, 1] < 300 + h + 15).all()
            assert d.keypoints_3d_hand is not None and d.keypoints_3d_hand.shape == (21, 3)


@pytest.mark.real
def test_the_second_pass_finds_a_small_real_hand_around_a_box_in_full_frame_pixels():
    import cv2

    from howtransfer.hands.mediapipe_backend import RegionDetector

    if not MODEL.is_file():
        pytest.skip(f"MediaPipe hand model not installed at {MODEL}: run `make models`")
    if not real_corpus.HAND_PHOTOS.is_dir():
        pytest.skip(f"real data not available: {real_corpus.HAND_PHOTOS} is absent")
    p = sorted(real_corpus.HAND_PHOTOS.glob("*.jpg"))[0]
    small = cv2.resize(cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB), None, fx=0.2, fy=0.2,
                       interpolation=cv2.INTER_AREA)
    h, w = small.shape[:2]
    canvas = np.full((720, 1280, 3), 90, np.uint8)
    canvas[300:300 + h, 700:700 + w] = small
    near = np.array([690.0, 310.0, 690.0 + w, 310.0 + h])  # a neighbouring frame's box, 10 px off
    with RegionDetector(Hands2DConfig(hand="auto"), model_asset_path=str(MODEL)) as detect:
        found = detect(canvas, near, 7, 0)
        assert len(found) == 1 and found[0].frame == 7 and found[0].source == "gap"
        kp = found[0].keypoints_2d
        assert (kp[:, 0] > 690).all() and (kp[:, 0] < 710 + w).all() and (kp[:, 1] > 290).all() and (kp[:, 1] < 310 + h).all()
        assert detect(canvas, np.array([100.0, 100.0, 100.0 + w, 100.0 + h]), 7, 0) == []  # nothing there
        assert detect(canvas, near, 7, 1) == []  # no relaxed variant configured


def test_regions_and_the_second_pass_can_be_switched_off_from_the_command_line():
    from schemas.config import build_config

    cfg = build_config({}, ["hands_2d.roi=off", "hands_2d.gap_fill=off"]).hands_2d  # YAML reads `off` as False
    assert (cfg.roi, cfg.gap_fill) == ("off", "off")
    assert build_config({"hands_2d": {"gap_fill": True}}).hands_2d.gap_fill == "auto"
    assert build_config({}).hands_2d.model_dump(mode="json")["gap_fill"] == "auto"
