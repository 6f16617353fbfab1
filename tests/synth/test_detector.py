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
