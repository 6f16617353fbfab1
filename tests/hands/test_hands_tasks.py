"""The hands_2d / wrist_track compute functions on a stand-in StageContext (precomputed backend)."""

import json

import numpy as np
import pytest
from hands.hand_sim import simulate_detections, trajectory, write_hands_parquet

from howtransfer.errors import HandsError
from howtransfer.evaluation.hands import evaluate_hands
from howtransfer.geometry import so3
from howtransfer.hands.config import Hands2DConfig, WristTrackConfig
from howtransfer.hands.models import HAND_LANDMARKER_SHA256
from schemas.arrow import check_table
from schemas.hands import HANDS_2D_SCHEMA, WRIST_TRACK_SCHEMA
from tasks.hands import (
    REPO,
    compute_hands_2d,
    compute_wrist_track,
    hands_2d_backend,
    hands_eval_input,
    view_hands_from_table,
)


class FakeContext:
    def __init__(self, demo_dir, config, cameras, n, tables=None):
        self.demo_dir, self.config, self._cams, self._n, self._tables = demo_dir, config, cameras, n, tables or {}

    def demo_info(self):
        return {"fps": 30.0, "n_frames": self._n, "views": list(self._cams)}

    def cameras(self):
        return self._cams

    def table(self, stage):
        return self._tables[stage]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    d = tmp_path_factory.mktemp("corpus") / "sim"
    d.mkdir()
    scene = trajectory(150, seed=21)
    for view, dets in simulate_detections(scene, seed=22).items():
        write_hands_parquet(dets, d / f"hands_{view}.parquet")
    return d, scene


def test_hands_2d_and_wrist_track_tables(demo):
    d, scene = demo
    cams = {c.name: c for c in scene.cameras}
    ctx = FakeContext(d, Hands2DConfig(backend="precomputed"), cams, 150)
    hands = check_table(compute_hands_2d(ctx), HANDS_2D_SCHEMA, what="hands_2d")
    assert hands.num_rows == 300 and hands.schema.metadata[b"active_hand"] == b"right"
    views = view_hands_from_table(hands)
    assert set(views) == {"left", "right"} and views["left"].keypoints_2d.shape == (150, 21, 2)
    assert 0.85 < views["left"].detected.mean() < 1.0

    ctx2 = FakeContext(d, WristTrackConfig(), cams, 150, {"hands_2d": hands})
    track = check_table(compute_wrist_track(ctx2), WRIST_TRACK_SCHEMA, what="wrist_track")
    meta = track.schema.metadata
    assert json.loads(meta[b"views"]) == ["left", "right"] and meta[b"articulation_kind"] == b"flexion"
    rows = track.to_pylist()
    valid = [r for r in rows if r["valid"]]
    pos = np.array([r["wrist_pos"] for r in valid])
    gt = scene.T_world_wrist_seq[[r["frame"] for r in valid], :3, 3]
    assert 1000 * np.sqrt(np.mean(np.sum((pos - gt) ** 2, 1))) < 5.0
    q = np.array([r["wrist_quat_xyzw"] for r in valid])
    gt_q = so3.quat_from_matrix(scene.T_world_wrist_seq[[r["frame"] for r in valid], :3, :3])
    assert np.degrees(np.median(so3.quat_angle(q, gt_q))) < 5.0
    assert len(rows[5]["reproj_err_px"]) == 2 and len(rows[5]["joints_3d"]) == 63

    # evaluate hands: artifacts + annotations.json "wrist" -> metrics
    T = scene.T_world_wrist_seq
    wrist = [list(T[i, :3, 3]) + list(so3.quat_from_matrix(T[i, :3, :3])) for i in range(150)]
    wrist[3] = None
    res = evaluate_hands({"sim": hands_eval_input(hands, track, {"wrist": wrist})})["demos"]["sim"]
    assert res["position_rmse_mm"]["smoothed"] < 5.0 and res["rotation_median_deg"]["smoothed"] < 5.0
    assert res["jitter"]["raw"] > 3 * res["jitter"]["smoothed"]
    assert set(res["detection_rate"]) == {"left", "right"} and res["reprojection_median_px"] < 3.0
    assert "position_rmse_mm" not in evaluate_hands({"sim": hands_eval_input(hands, track, None)})["demos"]["sim"]


def test_single_view_frames_reach_the_contact_stages_hand_stream(tmp_path):
    from tasks.inputs import hand_stream

    scene = trajectory(150, seed=41)
    dets = simulate_detections(scene, seed=42, hand_3d_noise_m=0.003)
    dets["right"] = [d for d in dets["right"] if not 50 <= d.frame < 90]
    for view, ds in dets.items():
        write_hands_parquet(ds, tmp_path / f"hands_{view}.parquet")
    cams = {c.name: c for c in scene.cameras}
    hands = check_table(compute_hands_2d(FakeContext(tmp_path, Hands2DConfig(backend="precomputed"), cams, 150)),
                        HANDS_2D_SCHEMA, what="hands_2d")
    left = view_hands_from_table(hands)["left"]
    assert np.isfinite(left.hand_3d()[left.detected]).all() and left.detected.sum() > 130  # round trip
    ctx = FakeContext(tmp_path, WristTrackConfig(), cams, 150, {"hands_2d": hands})
    track = check_table(compute_wrist_track(ctx), WRIST_TRACK_SCHEMA, what="wrist_track")
    src = track.column("source").to_pylist()
    assert src[50:90].count("mono:left") >= 20 and src.count("stereo") > 90
    assert json.loads(track.schema.metadata[b"mono_scale"])["left"] == pytest.approx(1.0, abs=0.02)
    valid, joints, art, wrist = hand_stream(FakeContext(tmp_path, None, cams, 150, {"wrist_track": track}))
    mono = np.array([s == "mono:left" for s in src])
    assert valid[mono].all() and np.isfinite(art[mono]).all()  # a hand seen by one view still counts as a hand
    gt = scene.T_world_wrist_seq[mono, :3, 3]
    assert 1000 * np.median(np.linalg.norm(wrist[mono] - gt, axis=1)) < 15.0  # the goal of issue 14


def test_precomputed_file_missing(tmp_path, demo):
    _, scene = demo
    ctx = FakeContext(tmp_path, Hands2DConfig(backend="precomputed"), {c.name: c for c in scene.cameras}, 150)
    with pytest.raises(HandsError, match=r"hands_left\.parquet is absent.*\[hands\.precomputed_missing\]"):
        compute_hands_2d(ctx)


def test_backend_key_names_the_model():
    name, digest = hands_2d_backend(Hands2DConfig(model_path="/nonexistent.task"))
    assert (name, digest) == ("mediapipe", "missing")
    assert hands_2d_backend(Hands2DConfig(backend="precomputed")) == ("precomputed", "")
    if (REPO / ".cache" / "models" / "hand_landmarker.task").is_file():
        assert hands_2d_backend(Hands2DConfig()) == ("mediapipe", HAND_LANDMARKER_SHA256)


def test_fetch_script_checksum_matches_models_module():
    text = (REPO / "scripts" / "fetch_hand_model.py").read_text()
    assert f'TASK_SHA256 = "{HAND_LANDMARKER_SHA256}"' in text
