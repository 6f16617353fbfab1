"""App. H metrics on hand-made intervals."""

import math

import pytest

from howtransfer.evaluation.contacts import evaluate, interval_iou, match_segments, score_demo


def test_interval_iou_inclusive():
    assert interval_iou((0, 9), (0, 9)) == 1.0
    assert interval_iou((0, 9), (10, 19)) == 0.0
    assert interval_iou((0, 9), (5, 14)) == pytest.approx(5 / 15)


def test_matching_is_one_to_one_by_iou():
    gt = [(10, 30)]
    pred = [(8, 28), (12, 31)]  # both overlap; only the better one matches
    pairs = match_segments(pred, gt)
    assert len(pairs) == 1
    assert pairs[0][1] == 0
    assert pairs[0][0] == 1  # IoU 19/22 beats 19/23


def test_unmatched_gt_events_fail_sr_and_mae_uses_matched_only():
    gt = [(10, 20), (50, 60)]
    pred = [(12, 21)]  # errors 2 and 1; second GT segment unmatched
    d = score_demo(pred, gt, n_frames=100)
    assert d.n_events == 4
    assert sorted(d.errors) == [1, 2]
    assert d.metrics["SR(3)"] == pytest.approx(0.5)
    assert d.metrics["MAE"] == pytest.approx(1.5)


def test_tolerance_boundaries():
    d = score_demo([(13, 25)], [(10, 20)], n_frames=40)  # errors 3 and 5
    assert d.metrics["SR(3)"] == 0.5
    assert d.metrics["SR(5)"] == 1.0
    assert d.metrics["SR(10)"] == 1.0


def test_frame_metrics():
    d = score_demo([(0, 9)], [(5, 14)], n_frames=20)
    assert d.metrics["MoF"] == pytest.approx(0.5)
    assert d.metrics["Precision"] == pytest.approx(0.5)
    assert d.metrics["F1"] == pytest.approx(0.5)
    assert d.metrics["IoU"] == pytest.approx(5 / 15)


def test_negative_demo_metrics():
    clean = score_demo([], [], n_frames=50)
    assert math.isnan(clean.metrics["MoF"]) and math.isnan(clean.metrics["Precision"]) and math.isnan(clean.metrics["IoU"])
    fp = score_demo([(3, 7)], [], n_frames=50)
    assert fp.metrics["Precision"] == 0.0 and fp.metrics["IoU"] == 0.0 and fp.metrics["F1"] == 0.0


def test_evaluate_aggregates_families_and_lists_intervals():
    demos = {
        "a": {"predicted": [[10, 20]], "ground_truth": [[10, 20]], "n_frames": 30, "task_family": "pick_place"},
        "b": {"predicted": [], "ground_truth": [[5, 9]], "n_frames": 30, "task_family": "pick_place"},
        "c": {"predicted": [], "ground_truth": [], "n_frames": 30, "task_family": "wave"},
        "d": {"predicted": [[1, 2]], "ground_truth": [], "n_frames": 30, "task_family": "wave"},
    }
    r = evaluate(demos)
    pp = r["families"]["pick_place"]
    assert pp["SR(3)"] == 0.5  # 2 of 4 events
    assert pp["MAE"] == 0.0
    assert pp["MoF"] == 0.5  # mean of 1.0 and 0.0
    assert r["negatives"] == {"demos": 2, "no_contact_fraction": 0.5}
    assert r["demos"]["a"]["predicted"] == [[10, 20]]
    assert r["demos"]["b"]["ground_truth"] == [[5, 9]]
    assert r["demos"]["c"]["MoF"] is None
    assert r["overall"]["demos"] == 4
    assert r["overall"]["Precision"] == pytest.approx(0.5)  # a: 1.0, d: 0.0; b, c undefined


def test_bad_interval_rejected():
    with pytest.raises(ValueError, match="inclusive"):
        score_demo([(5, 3)], [])
