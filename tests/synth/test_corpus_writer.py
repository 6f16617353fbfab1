"""Writing demos in CORPUS_FORMAT form: they pass ingest; the flow is deterministic."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from flows.sample_corpus import default_corpus, sample_corpus
from howtransfer.synth import TASK_FAMILIES, SynthConfig, generate_demo
from storage.corpus import check_media, list_demos, scan_demo
from storage.corpus_writer import HANDS_SCHEMA_3D, write_demo


def test_written_demo_passes_ingest(tmp_path, small_config):
    cfg = SynthConfig(image_size=(160, 120), duration_s=(4.0, 4.5), depth=True)
    d = generate_demo(0, 0, "pick_place", cfg)
    folder = write_demo(d, tmp_path)
    assert folder.name == "s0000_pick_place" and list_demos(tmp_path) == ["s0000_pick_place"]
    src = scan_demo(tmp_path, d.demo_id)
    assert check_media(src) == d.n_frames
    for v in ("left", "right"):
        t = pq.read_table(folder / f"hands_{v}.parquet")
        assert t.schema.equals(HANDS_SCHEMA_3D)  # with the metric 3D hand keypoints (issue 14)
        np.testing.assert_array_equal(t.column("frame").to_numpy(), d.detections[v].frame)
        depth = sorted((folder / f"depth_{v}").iterdir())
        assert len(depth) == d.n_frames
    ann = json.loads((folder / "annotations.json").read_text())
    assert ann["contacts"] == d.contacts and ann["task_family"] == "pick_place"
    assert json.loads((folder / "demo.json").read_text())["task"] == d.task
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folder left


def test_failed_write_leaves_nothing(tmp_path, small_config, monkeypatch):
    d = generate_demo(0, 1, "pour", small_config)

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr("storage.corpus_writer._write_media", boom)
    with pytest.raises(RuntimeError):
        write_demo(d, tmp_path)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_every_family_passes_ingest_and_flow_is_deterministic(tmp_path):
    kw = dict(demos=len(TASK_FAMILIES), seed=5, size=(160, 120), workers=2)
    ids = sample_corpus(tmp_path / "a", **kw)
    assert [i.split("_", 1)[1] for i in ids] == list(TASK_FAMILIES)
    for i in ids:
        assert check_media(scan_demo(tmp_path / "a", i)) > 100
    sample_corpus(tmp_path / "b", **{**kw, "demos": 3, "workers": 1})
    for i in ids[:3]:
        for f in ("annotations.json", "demo.json"):
            assert (tmp_path / "a" / i / f).read_bytes() == (tmp_path / "b" / i / f).read_bytes()
        for v in ("left", "right"):
            assert pq.read_table(tmp_path / "a" / i / f"hands_{v}.parquet").equals(
                pq.read_table(tmp_path / "b" / i / f"hands_{v}.parquet")
            )


def test_default_corpus_is_reused(tmp_path, monkeypatch):
    calls = []

    def fake(folder, **kw):
        folder.mkdir(parents=True)
        calls.append(folder)
        return ["x"]

    monkeypatch.setattr("flows.sample_corpus.sample_corpus", fake)
    first = default_corpus(tmp_path)
    assert (first / ".complete").exists() and len(calls) == 1
    assert default_corpus(tmp_path) == first and len(calls) == 1


def test_hands_parquet_reads_with_the_precomputed_backend(tmp_path, family_demos):
    from howtransfer.hands.precomputed import detections_from_table

    d = family_demos["regrasp"]
    folder = write_demo(d, tmp_path, render=False)
    for v in d.cameras:
        dets = detections_from_table(pq.read_table(folder / f"hands_{v}.parquet"), d.n_frames, v)
        assert len(dets) == len(d.detections[v].frame) > 0
        assert all(x.handedness == "right" and x.bbox is not None for x in dets)
        np.testing.assert_allclose(dets[0].keypoints_2d, d.detections[v].keypoints_2d[0].reshape(21, 2), atol=1e-4)


def test_sample_corpus_stress_options(tmp_path):
    """--camera-distance and --occluder-s (issue 14): far cameras, one view hidden while holding."""
    from flows.cli import main

    out = tmp_path / "stress"
    assert main(["sample-corpus", str(out), "--demos", "1", "--tasks", "pick_place", "--size", "160x120",
                 "--camera-distance", "1.6,1.8", "--occluder-s", "1.0", "--workers", "1"]) == 0
    demo = out / "s0000_pick_place"
    ann = json.loads((demo / "annotations.json").read_text())
    a, b = ann["occluder"]["frames"]
    assert b - a + 1 >= 30 and ann["occluder"]["view"] in ("left", "right")
    views = json.loads((demo / "demo.json").read_text())["views"]
    for v in views.values():
        centre = np.asarray(v["T_world_camera"])[:3, 3]
        assert 1.4 < np.linalg.norm(centre - np.array([0.0, 0.0, 0.1])) < 2.1
    hidden = pq.read_table(demo / f"hands_{ann['occluder']['view']}.parquet").column("frame").to_numpy()
    assert not ((hidden >= a) & (hidden <= b)).any()
    assert main(["sample-corpus", str(out), "--camera-distance", "1.6"]) == 2  # usage error
