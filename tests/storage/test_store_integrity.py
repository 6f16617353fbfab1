"""The artifact store never hands out a damaged artifact: every damaged byte is an artifact.unreadable
error naming the file, whether the damage is a truncation, random bytes, or a data page with its
footer intact (page checksums are written and verified)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from howtransfer.errors import ArtifactError
from storage.store import ArtifactStore

SCHEMA = pa.schema([("frame", pa.int32()), ("x", pa.float64())])


def _published(tmp_path, seed):
    rng = np.random.default_rng(seed)
    store = ArtifactStore(str(tmp_path / "out"))
    n = 5000
    table = pa.table({"frame": pa.array(np.arange(n, dtype=np.int32)), "x": pa.array(rng.normal(size=n))}, schema=SCHEMA)
    path = store.publish("d0", "stage", "k" * 24, table, SCHEMA, {"why": "test"})
    return store, path, table


def test_a_published_artifact_reads_back_equal_with_its_provenance(tmp_path):
    store, _, table = _published(tmp_path, 0)
    assert store.load("d0", "stage", "k" * 24, SCHEMA).equals(table)
    assert store.provenance("d0", "stage", "k" * 24)["why"] == "test"


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_damaged_data_page_with_an_intact_footer_is_not_trusted(tmp_path, seed):
    store, path, _ = _published(tmp_path, seed)
    md = pq.ParquetFile(path).metadata
    col = md.row_group(0).column(1)  # the float column's data: random doubles, no run-length tricks
    start = col.dictionary_page_offset if col.has_dictionary_page else col.data_page_offset
    raw = bytearray(open(path, "rb").read())
    pos = start + 64 + int(np.random.default_rng(seed).integers(0, col.total_compressed_size - 128))
    raw[pos] ^= 0xFF
    open(path, "wb").write(bytes(raw))
    assert store.provenance("d0", "stage", "k" * 24)["why"] == "test"  # the footer still reads
    with pytest.raises(ArtifactError) as e:
        store.load("d0", "stage", "k" * 24, SCHEMA)
    assert e.value.code == "artifact.unreadable" and path in str(e.value)


@pytest.mark.parametrize("damage", ["truncated", "random"])
def test_a_truncated_or_overwritten_file_is_not_trusted(tmp_path, damage):
    store, path, _ = _published(tmp_path, 4)
    raw = open(path, "rb").read()
    bad = raw[: len(raw) // 2] if damage == "truncated" else np.random.default_rng(5).bytes(len(raw))
    open(path, "wb").write(bad)
    with pytest.raises(ArtifactError) as e:
        store.load("d0", "stage", "k" * 24, SCHEMA)
    assert e.value.code == "artifact.unreadable"
