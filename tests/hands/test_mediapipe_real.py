"""The MediaPipe backend on the real photos and the real two-view recording (../shared)."""

import numpy as np
import pytest
from hands import real_corpus

from howtransfer.errors import BackendUnavailableError
from howtransfer.hands.active_hand import select_active_hand
from howtransfer.hands.config import Hands2DConfig, WristTrackConfig
from howtransfer.hands.mediapipe_backend import detect_hands_image, detect_hands_mediapipe
from howtransfer.hands.reconstruct import reconstruct_wrist_track

MODEL = real_corpus.REPO / ".cache" / "models" / "hand_landmarker.task"


@pytest.fixture(scope="module")
def model_path():
    if not MODEL.is_file():
        pytest.skip(f"MediaPipe hand model not installed at {MODEL}: run `make models`")
    return str(MODEL)


def _need(path):
    if not path.exists():
        pytest.skip(f"real data not available: {path} is absent (only CI and dev machines have ../shared)")


def test_missing_model_is_a_clear_error(tmp_path):
    with pytest.raises(BackendUnavailableError, match=r"hand_landmarker\.task is missing.*make models.*\[backend\.model_missing\]"):
        list(detect_hands_mediapipe(iter([(0, np.zeros((8, 8, 3), np.uint8))]), 30.0, Hands2DConfig(),
                                    model_asset_path=str(tmp_path / "nope.task")))
    with pytest.raises(BackendUnavailableError, match=r"backend\.model_missing"):
        detect_hands_image(np.zeros((8, 8, 3), np.uint8), Hands2DConfig())


@pytest.mark.real
def test_each_real_photo_yields_21_landmarks_of_the_persons_left_hand(model_path):
    import cv2

    _need(real_corpus.HAND_PHOTOS)
    photos = sorted(real_corpus.HAND_PHOTOS.glob("*.jpg"))
    assert len(photos) == 3
    for p in photos:
        rgb = cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB)
        dets = detect_hands_image(rgb, Hands2DConfig(), model_asset_path=model_path)
        assert len(dets) >= 1, p.name
        d = max(dets, key=lambda d: d.score)
        assert d.keypoints_2d.shape == (21, 2) and np.isfinite(d.keypoints_2d).all()
        H, W = rgb.shape[:2]
        assert (d.keypoints_2d[:, 0] > -W * 0.1).all() and (d.keypoints_2d[:, 0] < W * 1.1).all()
        # all three photos show a left palm (unmirrored): MediaPipe Tasks labels the person's hand
        assert d.handedness == "left", p.name


@pytest.mark.real
@pytest.mark.slow
def test_real_two_view_video_detection_and_triangulation(model_path):
    _need(real_corpus.HANDPOSE3D)
    cams = real_corpus.cameras()
    dets, n = {}, {}
    for i, view in enumerate(real_corpus.VIEWS):
        frames = list(real_corpus.read_video_rgb(real_corpus.HANDPOSE3D / "media" / f"cam{i}_test.mp4"))
        n[view] = len(frames)
        dets[view] = list(detect_hands_mediapipe(iter(frames), 30.0, Hands2DConfig(hand="auto"),
                                                 model_asset_path=model_path))
    T = min(n.values())
    label, views = select_active_hand(dets, T, "auto", 150.0)
    assert label == "right"
    for view, vh in views.items():
        assert vh.detected.mean() >= 0.90, (view, vh.detected.mean())
    wt = reconstruct_wrist_track(views, cams, 30.0, WristTrackConfig(), handedness=label)
    for view, err in wt.reproj_err_px.items():
        assert np.nanmedian(err) <= 3.0, view
    # metres: the hand stays within a few decimetres of the calibration origin, moving smoothly
    p = wt.pos[wt.valid]
    assert np.isfinite(p).all() and np.abs(p).max() < 1.0
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() < 0.05
    # handedness check independent of the labels: fingers curl toward the +z (palm side) of the
    # right-hand palm frame, so the person's hand is the right one
    j = wt.joints_3d[np.isfinite(wt.joints_3d).all(axis=(1, 2))]
    z = np.cross(j[:, 5] - j[:, 0], j[:, 17] - j[:, 0])
    curl = np.sum((j[:, [8, 12, 16, 20]].mean(1) - j[:, [5, 9, 13, 17]].mean(1)) * z, axis=1)
    assert (curl > 0).mean() > 0.75
