"""Stereo wrist reconstruction on a simulated scene: accuracy, smoothing, bad input, speed."""


import numpy as np
import pytest
from hands.hand_sim import hand_keypoints, simulate_detections, trajectory

from howtransfer.errors import HandsError
from howtransfer.geometry import se3, so3
from howtransfer.geometry.camera import CameraModel
from howtransfer.hands.active_hand import select_active_hand
from howtransfer.hands.config import WristTrackConfig
from howtransfer.hands.reconstruct import reconstruct_wrist_track
from howtransfer.hands.types import HandDetection, ViewHands
from howtransfer.hands.wrist import palm_frame


def _run(scene, dets, config=None, n=None):
    n = n or len(scene.keypoints_world)
    _, views = select_active_hand(dets, n, "right", 150.0)
    return reconstruct_wrist_track(views, {c.name: c for c in scene.cameras}, 30.0, config or WristTrackConfig())


def _metrics(wt, scene):
    v = wt.valid
    gt_p = scene.T_world_wrist_seq[:, :3, 3]
    gt_q = so3.quat_from_matrix(scene.T_world_wrist_seq[:, :3, :3])

    def rmse(p):
        return 1000 * np.sqrt(np.mean(np.sum((p[v] - gt_p[v]) ** 2, 1)))

    def rot(q):
        return np.degrees(np.median(so3.quat_angle(q[v], gt_q[v])))

    def jit(p):
        return np.sqrt(np.mean(np.sum(np.diff(p[v], 2, axis=0) ** 2, 1)))

    return (rmse(wt.pos_raw), rmse(wt.pos)), (rot(wt.quat_xyzw_raw), rot(wt.quat_xyzw)), jit(wt.pos_raw) / jit(wt.pos)


def test_palm_frame_matches_the_model_for_both_hands():
    for hand in ("right", "left"):
        R_true = so3.exp(np.array([0.3, -1.1, 0.4]))
        kp = hand_keypoints(0.3, hand) @ R_true.T + np.array([0.1, 0.2, 0.3])
        R, ok = palm_frame(kp, hand)
        assert ok
        np.testing.assert_allclose(R, R_true, atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_noise_accuracy_and_jitter(seed):
    scene = trajectory(450, seed=seed)
    wt = _run(scene, simulate_detections(scene, seed=seed + 10))
    (p_raw, p_s), (r_raw, r_s), jitter_ratio = _metrics(wt, scene)
    assert wt.valid.mean() > 0.95
    assert p_s <= 5.0 and p_s < p_raw, (p_raw, p_s)
    assert r_s <= 5.0 and r_s < r_raw, (r_raw, r_s)
    assert jitter_ratio >= 3.0
    assert np.nanmedian(wt.reproj_err_px["left"]) < 3.0


def test_palm_fit_and_translation_noise_options_lower_the_error():
    scene = trajectory(300, seed=15)
    dets = simulate_detections(scene, seed=16)
    base = _metrics(_run(scene, dets, WristTrackConfig(wrist_estimate="root_joint")), scene)  # paper
    fit = _metrics(_run(scene, dets, WristTrackConfig(wrist_estimate="palm_fit")), scene)  # default
    assert fit[0][0] < base[0][0]  # raw position: five palm joints average the noise
    assert fit[1][0] < base[1][0]  # raw rotation
    tuned = _metrics(_run(scene, dets, WristTrackConfig(wrist_estimate="palm_fit", measurement_noise_translation=1e-4)),
                     scene)
    assert tuned[0][1] < fit[0][0]


def test_gross_outliers_count_as_missing():
    scene = trajectory(200, seed=3)
    dets = simulate_detections(scene, dropout=0.0, n_gross=0, seed=4)
    bad = {f: None for f in (50, 51, 120)}
    for d in list(dets["right"]):
        if d.frame in bad:
            d.keypoints_2d[:] += np.array([0.0, 90.0])
    wt = _run(scene, dets)
    assert wt.interpolated[list(bad)].all()
    assert not wt.view_used["right"][list(bad)].any()
    assert np.isnan(wt.joints_3d[50]).all()
    (p_raw, p_s), _, _ = _metrics(wt, scene)
    assert p_raw < 6.0


def test_single_keypoint_outlier_is_dropped():
    scene = trajectory(100, seed=13)
    dets = simulate_detections(scene, dropout=0.0, n_gross=0, seed=14)
    for d in dets["left"]:
        if d.frame == 30:  # the wrist keypoint only, across the (roughly horizontal) epipolar lines
            d.keypoints_2d[0] += np.array([0.0, 60.0])
        if d.frame == 60:  # along the epipolar line: consistent rays, wrong depth
            d.keypoints_2d[0] += np.array([60.0, 0.0])
    wt = _run(scene, dets)
    assert np.isnan(wt.joints_3d[30, 0]).all() and np.isfinite(wt.joints_3d[30, 5]).all()
    assert wt.interpolated[[30, 60]].all()  # the second one by the temporal gate
    assert np.linalg.norm(wt.pos_raw[60] - scene.T_world_wrist_seq[60, :3, 3]) < 0.01


def test_reconstruction_is_frame_independent():
    scene = trajectory(120, seed=5)
    dets = simulate_detections(scene, seed=6)
    G = se3.exp(np.array([1.0, -2.0, 0.5, 0.3, 2.0, -0.7]))
    moved = [CameraModel(c.name, c.K, c.dist, G @ c.T_world_camera, c.image_size) for c in scene.cameras]
    _, views = select_active_hand(dets, 120, "right", 150.0)
    a = reconstruct_wrist_track(views, {c.name: c for c in scene.cameras}, 30.0, WristTrackConfig())
    b = reconstruct_wrist_track(views, {c.name: c for c in moved}, 30.0, WristTrackConfig())
    np.testing.assert_array_equal(a.valid, b.valid)
    v = a.valid
    np.testing.assert_allclose(b.pos[v], a.pos[v] @ G[:3, :3].T + G[:3, 3], atol=1e-6)
    Ta = se3.from_pos_quat(a.pos[v], a.quat_xyzw[v])
    Tb = se3.from_pos_quat(b.pos[v], b.quat_xyzw[v])
    np.testing.assert_allclose(Tb, G @ Ta, atol=1e-6)


def test_outside_first_and_last_detection_is_invalid_not_extrapolated():
    scene = trajectory(100, seed=7)
    dets = simulate_detections(scene, dropout=0.0, n_gross=0, seed=8)
    dets = {v: [d for d in ds if 10 <= d.frame <= 80] for v, ds in dets.items()}
    wt = _run(scene, dets)
    assert list(np.flatnonzero(wt.valid)) == list(range(10, 81))
    assert np.isnan(wt.pos[:10]).all() and np.isnan(wt.pos[81:]).all()
    assert np.isnan(wt.quat_xyzw_raw[:10]).all()


def test_articulation_flexion_tracks_closure():
    scene = trajectory(150, seed=9)
    wt = _run(scene, simulate_detections(scene, sigma_px=0.5, seed=10))
    assert wt.articulation_kind == "flexion" and wt.articulation.shape == (150, 15)
    m = wt.measured
    closure = np.linalg.norm(wt.articulation[m], axis=1) / np.sqrt(15)
    assert np.corrcoef(closure, scene.closure[m])[0, 1] > 0.9


def _views(n, detected_a, detected_b):
    def vh(name, det):
        kp = np.where(det[:, None, None], np.ones((n, 21, 2)), np.nan)
        return ViewHands(name, det, np.full(n, 0.9), np.full(n, "right", dtype=object), kp,
                         np.full((n, 4), np.nan), np.full((n, 48), np.nan), np.full((n, 10), np.nan),
                         np.full((n, 4), np.nan))
    return {"left": vh("left", detected_a), "right": vh("right", detected_b)}


def test_no_hand_ever_detected():
    scene = trajectory(20)
    views = _views(20, np.zeros(20, bool), np.zeros(20, bool))
    with pytest.raises(HandsError, match=r"no hand detected.*\[hands\.none_detected\]"):
        reconstruct_wrist_track(views, {c.name: c for c in scene.cameras}, 30.0, WristTrackConfig())


def test_one_view_without_detections():
    scene = trajectory(20)
    views = _views(20, np.ones(20, bool), np.zeros(20, bool))
    with pytest.raises(HandsError, match=r"\['right'\] have no hand detection.*\[hands\.view_missing\]") as e:
        reconstruct_wrist_track(views, {c.name: c for c in scene.cameras}, 30.0, WristTrackConfig())
    assert e.value.code == "hands.view_missing"


def test_mano_orientations_are_fused_per_paper_eq_set_avg():
    scene = trajectory(120, seed=17)
    dets = simulate_detections(scene, seed=18)
    rng = np.random.default_rng(19)
    R_true = scene.T_world_wrist_seq[:, :3, :3]
    mano_dets = {}
    for cam in scene.cameras:
        R_cw = cam.T_camera_world[:3, :3]
        out = []
        for d in dets[cam.name]:
            R_cam_wrist = R_cw @ R_true[d.frame] @ so3.exp(rng.normal(0, 0.02, 3))
            pose = np.concatenate([so3.log(R_cam_wrist), np.full(45, 0.3)])
            out.append(HandDetection(d.frame, d.score, d.handedness, d.keypoints_2d, mano_pose=pose,
                                     wrist_quat_xyzw_camera=so3.quat_from_matrix(R_cam_wrist)))
        mano_dets[cam.name] = out
    wt = _run(scene, mano_dets)
    assert wt.orientation_source == "mano" and wt.articulation_kind == "mano"
    m = wt.measured
    err = np.degrees(so3.quat_angle(wt.quat_xyzw_raw[m], so3.quat_from_matrix(R_true[m])))
    assert np.median(err) < 1.5  # two views of ~1.1 deg noise each, averaged
    np.testing.assert_allclose(wt.articulation[m], 0.3, atol=1e-12)
    palm = _run(scene, mano_dets, WristTrackConfig(orientation="palm", articulation="flexion"))
    assert palm.orientation_source == "palm" and palm.articulation.shape[1] == 15


def test_config_defaults_are_the_paper_values_and_unknown_keys_fail():
    from pydantic import ValidationError

    from howtransfer.hands.config import Hands2DConfig

    c = WristTrackConfig()
    assert (c.process_noise, c.measurement_noise) == (1e-5, 1e-2)  # paper App. A
    assert Hands2DConfig().backend == "mediapipe" and Hands2DConfig().hand == "right"
    with pytest.raises(ValidationError):
        WristTrackConfig(process_nois=1.0)
    with pytest.raises(ValidationError):
        Hands2DConfig(backend="openpose")


def test_noise_per_second_and_constant_velocity_options_run():
    scene = trajectory(150, seed=23)
    dets = simulate_detections(scene, seed=24)
    base = _run(scene, dets)
    per_s = _run(scene, dets, WristTrackConfig(noise_per="second"))
    cv = _run(scene, dets, WristTrackConfig(motion_model="constant_velocity"))

    def jit(wt):
        return np.sqrt(np.mean(np.sum(np.diff(wt.pos[wt.valid], 2, axis=0) ** 2, 1)))

    assert jit(per_s) < jit(base)  # Q as a density per second: dt = 1/fps, much stronger smoothing
    assert np.isfinite(cv.pos[cv.valid]).all()


def test_a_frame_missing_one_knuckle_is_fitted_on_the_others():
    scene = trajectory(120, seed=25)
    dets = simulate_detections(scene, dropout=0.0, n_gross=0, seed=26)
    for d in dets["left"]:
        if 40 <= d.frame < 50:  # the index knuckle disagrees between the views (occluded by a held object)
            d.keypoints_2d[5] += np.array([0.0, 40.0])
    wt = _run(scene, dets)
    assert np.isnan(wt.joints_3d[40:50, 5]).all() and not wt.interpolated[40:50].any()
    err = np.linalg.norm(wt.pos_raw[40:50] - scene.T_world_wrist_seq[40:50, :3, 3], axis=1)
    assert err.max() < 0.01
    strict = _run(scene, dets, WristTrackConfig(min_palm_joints=5))  # as before: interpolated
    assert strict.interpolated[40:50].all()


def test_temporal_gate_is_for_30_fps_and_widens_for_slower_video():
    scene = trajectory(20, seed=27)
    step = np.array([0.025, 0.0, 0.0]) * (np.arange(20) - 10)[:, None]  # 2.5 cm a frame: 0.15 m/s at 6 fps
    T = scene.T_world_wrist_seq.copy()
    T[:, :3, 3] += step
    moved = type(scene)(T, scene.keypoints_world + step[:, None, :], scene.closure, scene.cameras)
    dets = simulate_detections(moved, sigma_px=0.5, dropout=0.0, n_gross=0, seed=28)
    _, views = select_active_hand(dets, 20, "right", 150.0)
    cams = {c.name: c for c in moved.cameras}
    slow = reconstruct_wrist_track(views, cams, 6.0, WristTrackConfig())
    assert slow.valid.all() and not slow.interpolated.any()
    # read as 30 fps, 2.5 cm a frame is fast: the track's ends (one-sided medians) are dropped
    fast = reconstruct_wrist_track(views, cams, 30.0, WristTrackConfig())
    assert not fast.valid[[0, -1]].any()
