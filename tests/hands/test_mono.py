"""Per-view metric hands (PnP of the 3D hand keypoints) and fusion by what is seen (issue 14)."""

import numpy as np
import pyarrow as pa
import pytest
from hands.hand_sim import hand_keypoints, simulate_detections, stereo_cameras, trajectory

from howtransfer.errors import HandsError
from howtransfer.geometry import se3, so3
from howtransfer.geometry.camera import CameraModel
from howtransfer.hands import mono
from howtransfer.hands.active_hand import select_active_hand
from howtransfer.hands.config import WristTrackConfig
from howtransfer.hands.precomputed import detections_from_table
from howtransfer.hands.reconstruct import reconstruct_wrist_track


def _run(scene, dets, config=None):
    _, views = select_active_hand(dets, len(scene.keypoints_world), "right", 150.0)
    return reconstruct_wrist_track(views, {c.name: c for c in scene.cameras}, 30.0, config or WristTrackConfig())


def _err_mm(wt, scene, label):
    sel = np.array([s == label for s in wt.source])
    return 1000 * np.linalg.norm(wt.pos[sel] - scene.T_world_wrist_seq[sel, :3, 3], axis=1), sel


def test_pnp_recovers_the_hand_pose_through_distortion():
    cam = stereo_cameras()[0]  # k1 = 0.05, k2 = -0.1
    X = hand_keypoints(0.4) - np.array([0.05, 0.0, 0.0])  # any hand-centred origin
    T_ch = se3.make(so3.exp(np.array([2.5, 0.3, -0.2])), np.array([0.03, -0.02, 0.7]))
    uv = cam.project((X @ T_ch[:3, :3].T + T_ch[:3, 3]) @ cam.T_world_camera[:3, :3].T + cam.T_world_camera[:3, 3])
    T, err = mono.solve_hand_pose(cam, uv, X)
    assert T is not None and err < 1e-3
    np.testing.assert_allclose(T, T_ch, atol=1e-6)


def test_pnp_degenerate_input_is_no_solve_not_a_crash():
    cam = stereo_cameras()[0]
    X = hand_keypoints(0.2)
    uv = np.tile([320.0, 240.0], (21, 1)) + np.arange(21)[:, None]
    assert mono.solve_hand_pose(cam, uv, np.zeros((21, 3)))[0] is None  # a hand of zero size
    assert mono.solve_hand_pose(cam, np.full((21, 2), np.nan), X)[0] is None  # no keypoints
    assert mono.solve_hand_pose(cam, uv, np.where(np.arange(21)[:, None] < 16, np.nan, X))[0] is None  # 5 points
    # intrinsics that cannot undistort (extreme distortion) or a non-invertible K: no solve
    wild = CameraModel("w", cam.K, np.array([50.0, -900.0, 0.0, 0.0, 4000.0]), cam.T_world_camera, (640, 480))
    flat = CameraModel("f", np.diag([1e-9, 1e-9, 1.0]), np.zeros(5), cam.T_world_camera, (640, 480))
    for c in (wild, flat):
        T, _ = mono.solve_hand_pose(c, uv * 3, X)
        assert T is None or np.isfinite(T).all()


def test_one_view_hidden_for_two_seconds_is_measured_by_the_other():
    scene = trajectory(300, seed=2)
    dets = simulate_detections(scene, seed=12, hand_3d_noise_m=0.003, hand_3d_scale=1.08)
    dets["right"] = [d for d in dets["right"] if not 100 <= d.frame < 160]  # a 2 s occlusion
    wt = _run(scene, dets)
    e_mono, sel = _err_mm(wt, scene, "mono:left")
    assert sel[100:160].mean() > 0.6 and sel[:100].mean() < 0.15  # elsewhere only the right view's dropouts
    assert np.isfinite(wt.joints_3d[sel]).all()  # every joint, for the contact stages' hand stream
    assert wt.view_used["left"][sel].all() and not wt.view_used["right"][sel].any()
    any_mono = np.array([str(s).startswith("mono:") for s in wt.source])
    assert np.isfinite(wt.mono_reproj_err_px[any_mono]).all() and np.isnan(wt.mono_reproj_err_px[~any_mono]).all()
    e_st, _ = _err_mm(wt, scene, "stereo")
    # issue 14 goal: single-view frames <= 15 mm (median); the stereo ones stay under 3 mm
    assert np.median(e_mono) < 15.0 and np.median(e_st) < 3.0, (np.median(e_mono), np.median(e_st))
    assert wt.mono_metric == "palm_template"  # the pose from the stereo-measured palm: no scale to fit
    # the detector's hand alone: its 8 % too large model is measured on the stereo frames
    hand = _run(scene, dets, WristTrackConfig(mono_pose="hand"))
    assert hand.mono_metric == "detector_hand" and hand.mono_scale["left"] == pytest.approx(1 / 1.08, rel=0.02)
    assert np.median(_err_mm(hand, scene, "mono:left")[0]) < 10.0
    assert set(wt.source[wt.valid]) <= {"stereo", "mono:left", "mono:right", "interpolated"}
    assert (wt.source[~wt.valid] == None).all()  # noqa: E711
    off = _run(scene, dets, WristTrackConfig(single_view=False))
    assert set(off.source[off.valid]) == {"stereo", "interpolated"} and off.interpolated[110:150].all()


def test_without_the_stereo_scale_the_mono_depth_is_off_by_the_hand_size():
    scene = trajectory(200, seed=4)
    dets = simulate_detections(scene, seed=14, hand_3d_noise_m=0.002, hand_3d_scale=1.15)
    dets["right"] = [d for d in dets["right"] if not 60 <= d.frame < 120]
    good, _ = _err_mm(_run(scene, dets, WristTrackConfig(mono_pose="hand")), scene, "mono:left")
    bad, _ = _err_mm(_run(scene, dets, WristTrackConfig(mono_pose="hand", mono_scale_from_stereo=False)), scene,
                     "mono:left")
    assert np.median(good) < 10.0 < 50.0 < np.median(bad)


def test_a_view_that_never_sees_the_hand_does_not_fail_the_demo():
    scene = trajectory(120, seed=6)
    dets = simulate_detections(scene, seed=16, hand_3d_noise_m=0.002)
    dets["right"] = []
    wt = _run(scene, dets)
    assert set(wt.source[wt.valid]) <= {"mono:left", "interpolated"} and wt.valid.mean() > 0.9
    assert wt.mono_scale == {"left": 1.0} and wt.mono_metric == "detector_hand"  # no stereo frame to learn from
    e, _ = _err_mm(wt, scene, "mono:left")
    assert np.median(e) < 15.0
    # without metric keypoints one view cannot measure anything: the old reason code
    flat = {"left": [d.__class__(d.frame, d.score, d.handedness, d.keypoints_2d) for d in dets["left"]], "right": []}
    with pytest.raises(HandsError, match=r"keypoints_3d_hand.*\[hands\.view_missing\]"):
        _run(scene, flat)
    with pytest.raises(HandsError, match=r"single_view is off.*\[hands\.view_missing\]"):
        _run(scene, dets, WristTrackConfig(single_view=False))
    with pytest.raises(HandsError, match=r"\[hands\.none_detected\]"):
        _run(scene, {"left": [], "right": []})


def test_without_3d_keypoints_the_track_is_the_stereo_one():
    scene = trajectory(150, seed=8)
    dets = simulate_detections(scene, seed=18)
    a = _run(scene, dets)
    b = _run(scene, dets, WristTrackConfig(single_view=False))
    np.testing.assert_array_equal(a.pos, b.pos)
    assert "mono:left" not in set(a.source)


def test_precomputed_keypoints_3d_hand_column():
    kp = pa.array([list(np.arange(42.0))] * 3, pa.list_(pa.float32(), 42))
    k3 = pa.array([list(np.linspace(0, 0.1, 63)), None, [float("nan")] * 63], pa.list_(pa.float32(), 63))
    t = pa.table({"frame": pa.array([0, 1, 2], pa.int32()), "score": pa.array([0.9] * 3, pa.float32()),
                  "handedness": pa.array(["right"] * 3), "keypoints_2d": kp, "keypoints_3d_hand": k3})
    dets = detections_from_table(t, 3, "left")
    assert dets[0].keypoints_3d_hand.shape == (21, 3) and dets[1].keypoints_3d_hand is None
    assert dets[2].keypoints_3d_hand is None
    bad = t.set_column(4, "keypoints_3d_hand", pa.array([[0.0] * 60] * 3, pa.list_(pa.float32())))
    with pytest.raises(HandsError, match=r"keypoints_3d_hand.*60 values.*\[hands\.precomputed_invalid\]"):
        detections_from_table(bad, 3, "left")


def test_only_view_with_degenerate_intrinsics_is_a_reason_not_a_crash():
    scene = trajectory(60, seed=10)
    dets = simulate_detections(scene, seed=20, hand_3d_noise_m=0.002)
    dets["right"] = []
    left = next(c for c in scene.cameras if c.name == "left")
    broken = CameraModel("left", np.diag([1e-9, 1e-9, 1.0]), np.array([50.0, -900.0, 0.0, 0.0, 4000.0]),
                         left.T_world_camera, left.image_size)  # no PnP solve survives these intrinsics
    _, views = select_active_hand(dets, 60, "right", 150.0)
    cams = {"left": broken, "right": next(c for c in scene.cameras if c.name == "right")}
    with pytest.raises(HandsError, match=r"\[hands\.no_valid_frames\]"):
        reconstruct_wrist_track(views, cams, 30.0, WristTrackConfig())


def _quadratic_track(T: int = 40) -> np.ndarray:
    t = np.arange(T, dtype=np.float64)[:, None, None]
    base = np.random.default_rng(0).uniform(100, 500, (1, 21, 2))
    return base + 9.0 * t - 0.2 * t**2  # a hand moving ~9 px a frame and slowing down


def test_keypoint_smoothing_follows_the_motion_and_lowers_the_noise():
    clean = _quadratic_track()
    T = len(clean)
    det = np.ones(T, dtype=bool)
    np.testing.assert_allclose(mono.smooth_keypoints(clean, det, 3), clean, atol=1e-9)  # no lag, no bias
    rms = []
    for seed in range(5):
        noisy = clean + np.random.default_rng(seed).normal(0.0, 2.5, clean.shape)
        sm = mono.smooth_keypoints(noisy, det, 3)
        rms.append((np.sqrt(np.mean((sm - clean) ** 2)), np.sqrt(np.mean((noisy - clean) ** 2))))
    # a 7-frame quadratic keeps 1/3 of the noise variance inside a run (more at its ends)
    assert all(a < 0.75 * b for a, b in rms), rms
    only = np.zeros(T, dtype=bool)
    only[10:15] = True
    sm = mono.smooth_keypoints(noisy, det, 3, frames=only)
    assert np.array_equal(sm[~only], noisy[~only]) and not np.array_equal(sm[only], noisy[only])


def test_keypoint_smoothing_does_not_cross_a_gap_or_spread_a_jump():
    clean = _quadratic_track()
    det = np.ones(len(clean), dtype=bool)
    det[20] = False  # a missed frame: two runs
    moved = clean.copy()
    moved[21:] += 60.0  # the detector jumped to another place after the gap: no smoothing across it
    np.testing.assert_allclose(mono.smooth_keypoints(moved, det, 3)[det], moved[det], atol=1e-9)
    gross = clean.copy()
    gross[8] += np.array([70.0, -40.0])  # one wrong frame inside a run
    sm = mono.smooth_keypoints(gross, np.ones(len(clean), dtype=bool), 3)
    assert np.array_equal(sm[8], gross[8])  # left as it is, for the later gates
    np.testing.assert_allclose(np.delete(sm, 8, axis=0), np.delete(clean, 8, axis=0), atol=1e-6)  # not spread
    short = np.zeros(len(clean), dtype=bool)
    short[3:6] = True  # a 3-frame run: too short for a quadratic fit, unchanged
    np.testing.assert_array_equal(mono.smooth_keypoints(gross, short, 3)[3:6], gross[3:6])
