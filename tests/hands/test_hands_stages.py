"""hands_2d -> wrist_track through the real stage mechanism (precomputed backend, tiny corpus)."""

import json

import pytest
from corpus_factory import make_demo
from hands.hand_sim import simulate_detections, trajectory, write_hands_parquet

from howtransfer.hands.config import Hands2DConfig, WristTrackConfig
from schemas.config import PipelineConfig
from storage.store import ArtifactStore
from tasks.base import CACHED, COMPUTED, run_stage
from tasks.hands import HANDS_2D, WRIST_TRACK
from tasks.ingest import CALIBRATION, INGEST

STAGES = (INGEST, CALIBRATION, HANDS_2D, WRIST_TRACK)
SCHEMAS = {s.name: s.schema for s in STAGES}


class _Config(PipelineConfig):  # until schemas/config.py has the hand sections
    hands_2d: Hands2DConfig = Hands2DConfig(backend="precomputed")
    wrist_track: WristTrackConfig = WristTrackConfig()


def _corpus(tmp_path, n=40):
    scene = trajectory(n, seed=31)
    d = make_demo(tmp_path / "corpus", "sim", n_frames=n, size=(640, 480))
    meta = json.loads((d / "demo.json").read_text())
    for cam in scene.cameras:
        meta["views"][cam.name].update(K=cam.K.tolist(), dist=cam.dist.tolist(), T_world_camera=cam.T_world_camera.tolist())
    (d / "demo.json").write_text(json.dumps(meta))
    for view, dets in simulate_detections(scene, seed=32).items():
        write_hands_parquet(dets, d / f"hands_{view}.parquet")
    return tmp_path / "corpus"


def _run_all(corpus, store, config):
    done = {}
    for s in STAGES:
        done[s.name] = run_stage(s, "sim", corpus=corpus, store=store, config=config,
                                 upstream={i: done[i] for i in s.inputs}, schemas=SCHEMAS)
    return done


def test_stages_compute_cache_and_rerun_only_downstream(tmp_path):
    corpus = _corpus(tmp_path)
    store = ArtifactStore(tmp_path / "out")
    first = _run_all(corpus, store, _Config())
    assert {k: r.status for k, r in first.items()} == dict.fromkeys(first, COMPUTED), first
    track = store.load("sim", "wrist_track", first["wrist_track"].key, WRIST_TRACK.schema)
    assert track.num_rows == 40 and sum(track.column("valid").to_pylist()) >= 35
    again = _run_all(corpus, store, _Config())
    assert {r.status for r in again.values()} == {CACHED}
    changed = _run_all(corpus, store, _Config(wrist_track=WristTrackConfig(wrist_estimate="root_joint")))
    assert changed["hands_2d"].status == CACHED and changed["wrist_track"].status == COMPUTED


def test_missing_precomputed_file_fails_the_demo_with_its_code(tmp_path):
    corpus = _corpus(tmp_path)
    (corpus / "sim" / "hands_left.parquet").unlink()
    res = _run_all(corpus, ArtifactStore(tmp_path / "out"), _Config())
    assert res["hands_2d"].error["code"] == "hands.precomputed_missing"
    assert res["wrist_track"].error["code"] == "upstream.failed"


class _MediaPipeConfig(PipelineConfig):
    hands_2d: Hands2DConfig = Hands2DConfig()
    wrist_track: WristTrackConfig = WristTrackConfig()


@pytest.mark.real
@pytest.mark.slow
def test_real_recording_through_the_stages(tmp_path):
    from hands import real_corpus

    if not real_corpus.HANDPOSE3D.is_dir():
        pytest.skip(f"real data not available: {real_corpus.HANDPOSE3D} is absent")
    if not (real_corpus.REPO / ".cache" / "models" / "hand_landmarker.task").is_file():
        pytest.skip("MediaPipe hand model not installed: run `make models`")
    corpus = tmp_path / "corpus"
    real_corpus.write_demo(corpus, "sim")
    store = ArtifactStore(tmp_path / "out")
    res = _run_all(corpus, store, _MediaPipeConfig())
    assert {r.status for r in res.values()} == {COMPUTED}, res
    hands = store.load("sim", "hands_2d", res["hands_2d"].key, HANDS_2D.schema)
    det = hands.to_pandas().groupby("view")["detected"].mean()
    assert (det >= 0.9).all(), det
    track = store.load("sim", "wrist_track", res["wrist_track"].key, WRIST_TRACK.schema)
    err = [e for row in track.column("reproj_err_px").to_pylist() for e in row if e == e]
    assert sorted(err)[len(err) // 2] <= 3.0
