"""Active-hand choice, the precomputed reader and the WiLoR output mapping (stand-in predictor)."""

import numpy as np
import pyarrow as pa
import pytest
from hands.hand_sim import hand_keypoints

from howtransfer.errors import BackendUnavailableError, HandsError
from howtransfer.geometry import so3
from howtransfer.hands.active_hand import choose_label, select_active_hand
from howtransfer.hands.config import Hands2DConfig
from howtransfer.hands.precomputed import detections_from_table
from howtransfer.hands.types import HandDetection
from howtransfer.hands.wilor_backend import (
    WilorRawHand,
    detect_hands_wilor,
    load_wilor_predictor,
    wilor_to_detection,
)


def _det(frame, label, x, score=0.9):
    kp = np.tile([x, 100.0], (21, 1)).astype(float)
    return HandDetection(frame=frame, score=score, handedness=label, keypoints_2d=kp)


def test_auto_hand_picks_the_label_with_most_score():
    dets = {"a": [_det(0, "left", 10), _det(1, "left", 10), _det(1, "right", 300)], "b": [_det(0, "right", 5, 0.5)]}
    assert choose_label(dets, "auto") == "left"
    assert choose_label(dets, "right") == "right"


def test_active_hand_is_consistent_over_time():
    # two hands both labelled "right" (a detector error): the one near the previous choice wins
    dets = {"a": [_det(0, "right", 100, 0.9), _det(1, "right", 105, 0.6), _det(1, "right", 400, 0.95),
                  _det(2, "left", 110), _det(3, "right", 400, 0.7)]}
    label, views = select_active_hand(dets, 4, "right", gate_px=150.0)
    a = views["a"]
    assert label == "right"
    assert list(a.detected) == [True, True, False, True]
    assert a.keypoints_2d[1, 0, 0] == 105  # continuity beats the higher score
    assert a.keypoints_2d[3, 0, 0] == 400  # a lone candidate is taken
    with pytest.raises(ValueError, match="outside"):
        select_active_hand({"a": [_det(7, "right", 1)]}, 4, "right", 150.0)


def test_configured_hand_never_seen_but_the_other_is():
    dets = {"a": [_det(0, "left", 10)], "b": [_det(0, "left", 10)]}
    with pytest.raises(HandsError, match=r"no right hand detected.*2 left-hand.*hands_2d\.hand=left.*\[hands\.none_detected\]"):
        select_active_hand(dets, 1, "right", 150.0)
    assert select_active_hand({"a": [], "b": []}, 1, "right", 150.0)[0] == "right"  # nothing at all: wrist_track says so


def _table(**over):
    cols = {
        "frame": pa.array([0, 2], pa.int32()),
        "score": pa.array([0.9, 0.8], pa.float32()),
        "handedness": pa.array(["right", "right"]),
        "keypoints_2d": pa.array([list(np.arange(42.0)), list(np.arange(42.0) + 1)], pa.list_(pa.float32(), 42)),
        "mano_pose": pa.array([list(np.zeros(48)), None], pa.list_(pa.float32(), 48)),
    }
    cols.update(over)
    return pa.table(cols)


def test_precomputed_table_to_detections():
    dets = detections_from_table(_table(), n_frames=3, view="left")
    assert [d.frame for d in dets] == [0, 2]
    np.testing.assert_allclose(dets[1].keypoints_2d[0], [1.0, 2.0])
    assert dets[0].mano_pose is not None and dets[1].mano_pose is None and dets[0].bbox is None


def test_precomputed_reports_every_problem_at_once():
    bad = _table(frame=pa.array([0, 9], pa.int32()), handedness=pa.array(["Right", "right"]),
                 score=pa.array([1.5, 0.2], pa.float32()))
    with pytest.raises(HandsError, match=r"hands_left\.parquet: frame index 9 outside \[0, 3\).*score.*"
                                         r"'Right'.*\[hands\.precomputed_invalid\]"):
        detections_from_table(bad, n_frames=3, view="left")
    with pytest.raises(HandsError, match=r"missing column\(s\) \['keypoints_2d'\]"):
        detections_from_table(_table().drop(["keypoints_2d"]), n_frames=3, view="left")


def _raw(hand: str, R_cam_wrist: np.ndarray, t_cam: np.ndarray) -> tuple[WilorRawHand, np.ndarray]:
    """A WiLoR-like output for a hand with pose (R_cam_wrist, t_cam): joints of a left hand are
    given mirrored (as WiLoR computes them on the flipped crop)."""
    joints_cam = hand_keypoints(0.4, hand) @ R_cam_wrist.T  # root-relative, camera axes
    go = R_cam_wrist
    if hand == "left":
        M = np.diag([-1.0, 1.0, 1.0])
        joints_cam = joints_cam * np.array([-1.0, 1.0, 1.0])
        go = M @ go @ M
    raw = WilorRawHand(bbox=np.array([10.0, 20, 200, 220]), is_right=hand == "right", score=0.8,
                       global_orient=go, hand_pose=np.tile(so3.exp([0.1, 0.0, 0.0]), (15, 1, 1)),
                       betas=np.arange(10.0), keypoints_3d=joints_cam, cam_t_full=t_cam,
                       focal_length_px=1000.0, image_size=(640, 480))
    return raw, hand_keypoints(0.4, hand) @ R_cam_wrist.T + t_cam


@pytest.mark.parametrize("hand", ["right", "left"])
def test_wilor_output_mapping(hand):
    R = so3.exp(np.array([2.8, 0.3, -0.4]))
    t = np.array([0.05, -0.02, 0.6])
    raw, joints_cam = _raw(hand, R, t)
    d = wilor_to_detection(raw, frame=7)
    assert d.frame == 7 and d.handedness == hand and d.score == pytest.approx(0.8)
    expected_uv = 1000.0 * joints_cam[:, :2] / joints_cam[:, 2:] + np.array([320.0, 240.0]) - 0.5
    np.testing.assert_allclose(d.keypoints_2d, expected_uv, atol=1e-9)
    # wrist orientation in the camera: the CORPUS_FORMAT palm frame of the un-mirrored joints
    assert so3.quat_angle(d.wrist_quat_xyzw_camera, so3.quat_from_matrix(R)) < 1e-9
    # MANO theta: global orient back in the person's-hand convention, then 15 joints
    np.testing.assert_allclose(so3.exp(d.mano_pose[:3]), R, atol=1e-9)
    local = d.mano_pose[3:].reshape(15, 3)
    np.testing.assert_allclose(local, np.tile([0.1, 0, 0], (15, 1)), atol=1e-12)  # x-axis flips to itself
    np.testing.assert_allclose(d.mano_betas, np.arange(10.0))


def test_wilor_with_stand_in_predictor_and_missing_files(tmp_path):
    raw, _ = _raw("right", np.eye(3), np.array([0.0, 0.0, 0.5]))
    frames = [(0, np.zeros((480, 640, 3), np.uint8)), (1, np.zeros((480, 640, 3), np.uint8))]
    out = list(detect_hands_wilor(iter(frames), Hands2DConfig(backend="wilor"), predictor=lambda rgb: [raw]))
    assert [d.frame for d in out] == [0, 1]
    with pytest.raises(BackendUnavailableError, match=r"set hands_2d\.wilor_checkpoint \[backend\.unavailable\]"):
        load_wilor_predictor(Hands2DConfig(backend="wilor"))
    ckpt = tmp_path / "wilor_final.ckpt"
    ckpt.write_bytes(b"x")
    (tmp_path / "model_config.yaml").write_text("x")
    (tmp_path / "detector.pt").write_bytes(b"x")
    with pytest.raises(BackendUnavailableError, match=r"mano_dir"):
        load_wilor_predictor(Hands2DConfig(backend="wilor", wilor_checkpoint=str(ckpt)))
    (tmp_path / "MANO_RIGHT.pkl").write_bytes(b"x")
    with pytest.raises(BackendUnavailableError, match=r"needs the `wilor` package.*rolpotamias/WiLoR"):
        load_wilor_predictor(Hands2DConfig(backend="wilor", wilor_checkpoint=str(ckpt), mano_dir=str(tmp_path)))


def test_label_flips_along_a_track_are_relabelled():
    # one hand moving right, called "left" in frames 3-5 (MediaPipe, edge-on); another hand far away
    dets = [_det(f, "left" if 3 <= f <= 5 else "right", 100 + 10 * f) for f in range(10)]
    dets += [_det(f, "left", 600, score=0.7) for f in range(4, 8)]
    label, views = select_active_hand({"a": dets}, 10, "right", 150.0, relabel_tracks=True)
    assert label == "right" and views["a"].detected.all()
    np.testing.assert_allclose(views["a"].keypoints_2d[:, 0, 0], 100 + 10 * np.arange(10))  # never the other hand
    _, plain = select_active_hand({"a": dets}, 10, "right", 150.0)
    assert not plain["a"].detected[3:6].any()  # without: those frames are lost
    # the other hand keeps its own label: with hand=left it is chosen where it exists
    _, left = select_active_hand({"a": dets}, 10, "left", 150.0, relabel_tracks=True)
    assert list(np.flatnonzero(left["a"].detected)) == [4, 5, 6, 7]


def test_an_ambiguous_track_takes_the_configured_hand():
    # one hand, labelled half "left" half "right" (MediaPipe on a rendered hand): kept whole as the right hand
    dets = [_det(f, "left" if f % 2 else "right", 100 + 5 * f) for f in range(12)]
    label, views = select_active_hand({"a": dets}, 12, "right", 150.0, relabel_tracks=True)
    assert label == "right" and views["a"].detected.all()
    # a decisive track keeps its label: 10 of 12 "left" -> the left hand, no right hand in the view
    dets = [_det(f, "right" if f in (3, 7) else "left", 100 + 5 * f) for f in range(12)]
    with pytest.raises(HandsError, match=r"\[hands\.none_detected\]"):
        select_active_hand({"a": dets}, 12, "right", 150.0, relabel_tracks=True)


def _two_view_dets(scene, labels_b, other=None):
    """View "left" labels the hand "right" in every frame; view "right" labels it per ``labels_b``;
    ``other``: (T, 21, 3) a second hand seen only by view "right", labelled "left"."""
    cams = {c.name: c for c in scene.cameras}
    out = {"left": [], "right": []}
    rng = np.random.default_rng(3)
    for f, K in enumerate(scene.keypoints_world):
        for v, lab in (("left", "right"), ("right", labels_b[f])):
            uv = cams[v].project(K) + rng.normal(0, 1.0, (21, 2))
            out[v].append(HandDetection(frame=f, score=0.9, handedness=lab, keypoints_2d=uv))
        if other is not None:
            uv = cams["right"].project(other[f]) + rng.normal(0, 1.0, (21, 2))
            out["right"].append(HandDetection(frame=f, score=0.8, handedness="left", keypoints_2d=uv))
    return out, cams


def test_a_hand_mislabelled_in_one_view_takes_the_label_of_its_stereo_twin():
    # MediaPipe on a small hand: view "right" calls the right hand "left" in 10 of 12 frames,
    # decisively for its own track; view "left" calls it "right". The two views' detections
    # triangulate as one hand, so they pool their votes (disagreement = ambiguous -> the configured hand)
    from hands.hand_sim import trajectory

    scene = trajectory(12)
    labels_b = ["right" if f in (3, 7) else "left" for f in range(12)]
    dets, cams = _two_view_dets(scene, labels_b)
    _, per_view = select_active_hand(dets, 12, "right", 150.0, relabel_tracks=True)
    assert not per_view["right"].detected.any()  # the per-view vote makes the whole track "left": view lost
    label, views = select_active_hand(dets, 12, "right", 150.0, relabel_tracks=True, cameras=cams)
    assert label == "right" and views["left"].detected.all() and views["right"].detected.all()
    # with hand=auto the pooled majority (12 + 2 of 24 "right") decides
    label, views = select_active_hand(dets, 12, "auto", 150.0, relabel_tracks=True, cameras=cams)
    assert label == "right" and views["right"].detected.all()


def test_a_hand_only_one_view_sees_keeps_its_own_label():
    # view "right" also sees the person's other (left) hand 25 cm away along the baseline: in the
    # epipolar plane of the right hand, so it triangulates with view "left"'s right hand without
    # error, but as a 62 mm palm (36 mm true): not merged, it stays "left"
    from hands.hand_sim import trajectory

    scene = trajectory(12)
    other = scene.keypoints_world + np.array([0.25, 0.0, 0.0])
    dets, cams = _two_view_dets(scene, ["right"] * 12, other=other)
    _, views = select_active_hand(dets, 12, "right", 150.0, relabel_tracks=True, cameras=cams)
    true_uv = np.stack([cams["right"].project(K)[0] for K in scene.keypoints_world])
    np.testing.assert_allclose(views["right"].keypoints_2d[:, 0], true_uv, atol=5.0)  # the right hand, never the other
    _, left = select_active_hand(dets, 12, "left", 150.0, relabel_tracks=True, cameras=cams)
    assert left["right"].detected.all() and not left["left"].detected.any()
