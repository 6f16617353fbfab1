"""The simulated detector and determinism."""

from __future__ import annotations

import numpy as np

from howtransfer.synth import SynthConfig, generate_demo


def test_detector_noise_dropout_and_score(family_demos):
    resid, vis_frac, scores, kept, total = [], [], [], 0, 0
    for d in family_demos.values():
        for v, det in d.detections.items():
            clean = d.keypoints_2d_clean[v][det.frame]
            vis = d.visible[v][det.frame]
            r = det.keypoints_2d.reshape(-1, 21, 2) - clean
            resid.append(r[vis])
            vis_frac.append(vis.mean(axis=1))
            scores.append(det.score)
            kept += len(det.frame)
            total += d.n_frames
            assert det.frame.dtype == np.int32 and np.all(np.diff(det.frame) > 0)
            assert det.keypoints_2d.shape == (len(det.frame), 42) and det.bbox.shape == (len(det.frame), 4)
            assert np.all((det.score >= 0) & (det.score <= 1))
    r = np.concatenate(resid)
    sigma = 1.4826 * np.median(np.abs(r))  # robust: outliers do not count
    assert 2.2 < sigma < 2.8
    assert np.abs(r).max() > 25  # a few gross outliers exist
    assert kept / total < 0.96  # random and visibility dropouts
    vf, sc = np.concatenate(vis_frac), np.concatenate(scores)
    assert np.corrcoef(vf, sc)[0, 1] > 0.5  # score falls with occlusion


def test_occlusion_by_objects_is_detected(family_demos):
    d = family_demos["pour"]  # the hand wraps a mug: fingers behind it in some view
    occluded = [(~d.visible[v] & np.isfinite(d.keypoints_2d_clean[v][..., 0])).sum() for v in d.cameras]
    assert sum(occluded) > 0


def test_same_seed_gives_identical_demo():
    a, b = generate_demo(3, 5), generate_demo(3, 5)
    assert a.annotations() == b.annotations()
    assert a.demo_json() == b.demo_json()
    for v in a.cameras:
        da, db = a.detections[v], b.detections[v]
        for f in ("frame", "score", "keypoints_2d", "bbox"):
            np.testing.assert_array_equal(getattr(da, f), getattr(db, f))
    c = generate_demo(4, 5)
    assert c.annotations()["keypoints_3d"] != a.annotations()["keypoints_3d"]


def test_detector_options_are_honoured():
    cfg = SynthConfig(detector_noise_px=0.0, dropout=0.0, outlier_rate=0.0)
    d = generate_demo(1, 0, config=cfg)
    for v, det in d.detections.items():
        np.testing.assert_allclose(
            det.keypoints_2d.reshape(-1, 21, 2), d.keypoints_2d_clean[v][det.frame], atol=1e-3
        )


def test_metric_3d_hand_keypoints_have_the_hands_shape_with_noise(family_demos):
    """keypoints_3d_hand (issue 14): the true hand around its palm centroid in camera-aligned axes,
    a per-view size error and slow drift, a few mm of noise; 2D detections are as before."""
    from howtransfer.synth.detector import PALM

    for d in list(family_demos.values())[:4]:
        for v, det in d.detections.items():
            X = det.keypoints_3d_hand.reshape(-1, 21, 3).astype(float)
            assert X.shape[0] == len(det.frame) and np.isfinite(X).all()
            true = d.keypoints_3d[det.frame]
            true = (true - true[:, list(PALM)].mean(axis=1, keepdims=True)) @ d.cameras[v].T_camera_world[:3, :3].T
            scale = np.linalg.norm(X, axis=-1).sum(1) / np.linalg.norm(true, axis=-1).sum(1)
            assert 0.6 < np.median(scale) < 1.4 and 0.01 < np.std(np.log(scale)) < 0.3
            resid = X / scale[:, None, None] - true
            assert 0.003 < np.median(np.abs(resid)) / 0.6745 < 0.008  # ~5 mm per coordinate


def test_occluder_hides_the_hand_from_one_view_while_it_holds_the_object():
    d = generate_demo(0, 0, "pick_place", SynthConfig(occluder_s=1.2))
    a, b = d.occluder["frames"]
    view = d.occluder["view"]
    other = next(v for v in d.cameras if v != view)
    assert b - a + 1 >= 36  # >= 1.2 s at 30 fps
    (on, rel), = d.contacts
    assert on <= a and b <= rel  # inside the grasp
    assert not d.visible[view][a : b + 1].any() and d.visible[other][a : b + 1].mean() > 0.8
    assert not np.isin(np.arange(a, b + 1), d.detections[view].frame).any()
    assert np.isin(np.arange(a, b + 1), d.detections[other].frame).mean() > 0.8
    assert d.annotations()["occluder"] == {"view": view, "frames": [a, b]}
    assert "occluder" not in d.annotations()["objects"]
    plain = generate_demo(0, 0, "pick_place")  # same demo without the panel: the other streams are unchanged
    np.testing.assert_array_equal(plain.detections[other].keypoints_2d[:10], d.detections[other].keypoints_2d[:10])
    assert plain.annotations()["contacts"] == d.annotations()["contacts"] and "occluder" not in plain.annotations()


def test_occluder_is_rendered_in_its_window_only(small_config):
    from howtransfer.synth import render
    from howtransfer.synth.demo import PARKED_POSE

    d = generate_demo(0, 0, "pick_place", small_config.model_copy(update={"occluder_s": 1.0}))
    a, _ = d.occluder["frames"]
    view = d.occluder["view"]
    with render.SceneRenderer(d.scene) as r:
        changed = []
        for f in (a - 5, a + 5):
            uv = np.round(d.keypoints_2d_clean[view][f]).astype(int)
            px = []
            for T_occ in (d.T_world_occluder[f], PARKED_POSE):
                r.set_state(d.T_world_hand[f], d.keypoints_3d[f],
                            {k: v[f] for k, v in d.T_world_objects.items()} | {"occluder": T_occ})
                px.append(r.colour(view)[np.clip(uv[:, 1], 0, 119), np.clip(uv[:, 0], 0, 159)].astype(int))
            changed.append(np.mean(np.abs(px[0] - px[1]).max(axis=1) > 0))
    assert changed[0] == 0.0 and changed[1] > 0.8, changed  # parked unseen before, over the hand inside
