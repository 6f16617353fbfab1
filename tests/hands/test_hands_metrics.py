"""Hand-track metrics of `howtransfer evaluate hands`."""

import numpy as np
import pytest

from howtransfer.evaluation.hands import (
    HandsEvalInput,
    evaluate_hands,
    jitter_mm,
    position_rmse_mm,
    rotation_errors_deg,
)
from howtransfer.geometry import so3


def test_metric_functions_on_known_values():
    gt = np.zeros((4, 3))
    pos = np.array([[0.003, 0, 0], [0, 0.004, 0], [np.nan] * 3, [0, 0, 0]])
    assert position_rmse_mm(pos, gt) == pytest.approx(np.sqrt((9 + 16 + 0) / 3))
    q = so3.quat_from_rotvec(np.array([[0, 0, np.radians(10)], [0, 0, 0]]))
    np.testing.assert_allclose(rotation_errors_deg(q, np.tile([0, 0, 0, 1.0], (2, 1))), [10, 0], atol=1e-9)
    line = np.outer(np.arange(10), [0.01, 0, 0])
    assert jitter_mm(line) == pytest.approx(0.0, abs=1e-9)
    zig = line.copy()
    zig[::2, 1] += 0.001
    assert jitter_mm(zig) == pytest.approx(2.0)  # second differences of +-2 mm


def test_evaluate_json_shape_and_pooling():
    T = 20
    rng = np.random.default_rng(0)
    gt_p = np.outer(np.arange(T), [0.01, 0, 0])
    gt = np.concatenate([gt_p, np.tile([0, 0, 0, 1.0], (T, 1))], 1)
    raw = gt_p + rng.normal(0, 0.004, gt_p.shape)
    q = np.tile([0, 0, 0, 1.0], (T, 1))
    det = {"left": np.r_[np.ones(15, bool), np.zeros(5, bool)], "right": np.ones(T, bool)}
    rep = {"left": np.full(T, 1.0), "right": np.full(T, 2.0)}
    demos = {
        "a": HandsEvalInput(det, rep, raw, gt_p, q, q, gt),
        "b": HandsEvalInput(det, rep, raw, gt_p, q, q, None),
    }
    out = evaluate_hands(demos)
    assert set(out) == {"overall", "demos"} and set(out["demos"]) == {"a", "b"}
    a = out["demos"]["a"]
    assert a["detection_rate"] == {"left": 0.75, "right": 1.0}
    assert a["reprojection_median_px"] == pytest.approx(1.5)
    assert a["position_rmse_mm"]["smoothed"] == pytest.approx(0.0)
    assert a["position_rmse_mm"]["raw"] == pytest.approx(position_rmse_mm(raw, gt_p))
    assert a["rotation_median_deg"] == {"raw": 0.0, "smoothed": 0.0}
    assert a["jitter"]["raw"] > a["jitter"]["smoothed"] == pytest.approx(0.0, abs=1e-9)
    assert "position_rmse_mm" not in out["demos"]["b"]
    assert out["overall"]["position_rmse_mm"] == a["position_rmse_mm"]
