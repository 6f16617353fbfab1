"""Artifact store: deterministic keys, schema checks on publish and load, atomic publish."""

from __future__ import annotations

import os

import pyarrow as pa
import pytest

from howtransfer.errors import ArtifactError
from schemas.arrow import artifact_schema
from storage.store import ArtifactStore, artifact_key

SCHEMA = artifact_schema("toy", 1, [pa.field("x", pa.float64(), nullable=False)])


def test_key_depends_on_every_part_and_nothing_else():
    base = dict(stage="s", version="1", config={"a": 1, "b": [1, 2]}, backend=("mp", "abc"), upstream={"u": "k"})
    k = artifact_key(**base)
    assert k == artifact_key(**{**base, "config": {"b": [1, 2], "a": 1}})  # key order is irrelevant
    for change in ({"stage": "t"}, {"version": "2"}, {"config": {"a": 2, "b": [1, 2]}}, {"backend": ("mp", "x")},
                   {"upstream": {"u": "k2"}}):
        assert artifact_key(**{**base, **change}) != k


def test_publish_load_round_trip_with_provenance(tmp_path):
    store = ArtifactStore(tmp_path)
    t = pa.table({"x": [1.0, 2.0]})
    path = store.publish("d", "toy", "k1", t, SCHEMA, {"config": {"a": 1}})
    assert path.endswith("artifacts/d/toy/k1.parquet")
    assert store.load("d", "toy", "k1", SCHEMA).column("x").to_pylist() == [1.0, 2.0]
    prov = store.provenance("d", "toy", "k1")
    assert prov["key"] == "k1" and prov["config"] == {"a": 1} and prov["stage"] == "toy"
    assert [p for p in os.listdir(tmp_path / "artifacts/d/toy")] == ["k1.parquet"]  # no temp file left


def test_publish_rejects_a_table_that_breaks_its_schema(tmp_path):
    store = ArtifactStore(tmp_path)
    with pytest.raises(ArtifactError, match="column 'x' has type string"):
        store.publish("d", "toy", "k", pa.table({"x": ["a"]}), SCHEMA, {})
    with pytest.raises(ArtifactError, match="missing column 'x'"):
        store.publish("d", "toy", "k", pa.table({"y": [1.0]}), SCHEMA, {})
    assert not store.exists("d", "toy", "k")


def test_half_written_file_is_never_trusted(tmp_path):
    store = ArtifactStore(tmp_path)
    store.publish("d", "toy", "k", pa.table({"x": [1.0]}), SCHEMA, {})
    p = tmp_path / "artifacts/d/toy/k.parquet"
    p.write_bytes(p.read_bytes()[:20])  # as if someone truncated it behind our back
    with pytest.raises(ArtifactError) as info:
        store.provenance("d", "toy", "k")
    assert info.value.code == "artifact.unreadable"


def test_memory_url_works_like_a_local_folder():
    store = ArtifactStore("memory://howtransfer-test")
    store.publish("d", "toy", "k", pa.table({"x": [3.0]}), SCHEMA, {})
    assert store.list_artifacts() == [("d", "toy", "k")]
    assert store.load("d", "toy", "k", SCHEMA).num_rows == 1
