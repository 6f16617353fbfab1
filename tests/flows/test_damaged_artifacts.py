"""A damaged artifact is never trusted: found at the cache check or when a later stage loads it,
it is moved to ``<out>/quarantine/`` (never deleted) and recomputed within the same run, by
``convert`` and by ``rerun``, and ``status`` says so (issue 15 item 4)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_runner import harness_env, howtransfer
from corpus_factory import make_demo

from storage.store import ArtifactStore

pytestmark = pytest.mark.usefixtures("prefect_harness")
UNTIL = ["--until", "calibration", "--quiet"]


def truncated(path: str) -> None:
    raw = open(path, "rb").read()
    open(path, "wb").write(raw[: len(raw) // 2])


def random_bytes(path: str) -> None:
    n = len(open(path, "rb").read())
    open(path, "wb").write(np.random.default_rng(7).bytes(n))


def foreign_schema(path: str) -> None:
    """A valid Parquet file with our provenance (so its footer reads as ours) and other columns."""
    meta = pq.read_schema(path).metadata
    pq.write_table(pa.table({"something": [1, 2, 3]}).replace_schema_metadata(meta), path)


def damaged_data_page(path: str) -> None:
    """One byte of a column chunk's page data flipped; the footer stays intact."""
    md = pq.ParquetFile(path).metadata
    col = md.row_group(0).column(md.num_columns - 1)
    start = col.dictionary_page_offset if col.has_dictionary_page else col.data_page_offset
    raw = bytearray(open(path, "rb").read())
    raw[start + col.total_compressed_size - 3] ^= 0xFF
    open(path, "wb").write(bytes(raw))
    pq.read_schema(path)  # the footer still reads


@pytest.fixture()
def converted(tmp_path):
    corpus, out = tmp_path / "corpus", tmp_path / "out"
    make_demo(corpus, "d0", kind="mp4", seed=1)
    make_demo(corpus, "d1", kind="png", seed=2)
    r = howtransfer("convert", corpus, "--out", out, *UNTIL, env=harness_env())
    assert r.returncode == 0, r.stderr[-3000:]
    return corpus, out


def _keys(out) -> dict[tuple[str, str], str]:
    rec = json.loads(sorted((out / "runs").glob("*.json"))[-1].read_text())
    return {(d, s): e["key"] for d, st in rec["demos"].items() for s, e in st.items()}


def test_convert_quarantines_and_recomputes_each_kind_of_damage_and_status_says_so(converted):
    corpus, out = converted
    keys = _keys(out)
    store = ArtifactStore(str(out))
    damage = {("d0", "ingest"): truncated, ("d0", "calibration"): random_bytes,
              ("d1", "ingest"): foreign_schema, ("d1", "calibration"): damaged_data_page}
    for (demo, stage), how in damage.items():
        how(store.path(demo, stage, keys[(demo, stage)]))
    r = howtransfer("convert", corpus, "--out", out, *UNTIL, env=harness_env())
    assert r.returncode == 0, r.stderr[-3000:]
    for demo, stage in damage:
        assert f"repaired: {demo}/{stage} was damaged" in r.stdout, r.stdout
    assert _keys(out) == keys  # recomputed under the same keys
    rec = json.loads(sorted((out / "runs").glob("*.json"))[-1].read_text())
    for demo, stage in damage:
        e = rec["demos"][demo][stage]
        assert e["status"] == "computed", (demo, stage, e)
        (rep,) = e["repaired"]
        assert rep["stage"] == stage and rep["code"] in ("artifact.unreadable", "artifact.schema_mismatch"), rep
        moved = rep["quarantined"]
        assert moved.startswith(str(out / "quarantine" / demo / stage)) and open(moved, "rb").read()
        assert json.loads(open(moved[: -len(".parquet")] + ".json").read())["code"] == rep["code"]
        assert store.verify(demo, stage, keys[(demo, stage)])["key"] == keys[(demo, stage)]
    assert rec["demos"]["d1"]["ingest"]["repaired"][0]["code"] == "artifact.schema_mismatch"
    r = howtransfer("status", out, "--json")
    assert r.returncode == 0
    assert {(x["demo"], x["stage"]) for x in json.loads(r.stdout)["repaired"]} == set(damage)
    r = howtransfer("status", out)
    assert "repaired: calibration, ingest (damaged" in r.stdout and "repaired: d1/calibration was damaged" in r.stdout
    r = howtransfer("convert", corpus, "--out", out, *UNTIL, env=harness_env())  # and now all is cached again
    rec = json.loads(sorted((out / "runs").glob("*.json"))[-1].read_text())
    assert {e["status"] for st in rec["demos"].values() for e in st.values()} == {"cached"}


def test_rerun_repairs_a_damaged_upstream_artifact(converted):
    corpus, out = converted
    keys = _keys(out)
    damaged_data_page(ArtifactStore(str(out)).path("d0", "ingest", keys[("d0", "ingest")]))
    r = howtransfer("rerun", "calibration", "--out", out, "--quiet", env=harness_env())
    assert r.returncode == 0, r.stderr[-3000:]
    rec = json.loads(sorted((out / "runs").glob("*.json"))[-1].read_text())
    assert rec["demos"]["d0"]["ingest"]["status"] == "computed" and rec["demos"]["d0"]["ingest"]["repaired"]
    assert rec["demos"]["d1"]["ingest"]["status"] == "cached"
    assert len(list((out / "quarantine" / "d0" / "ingest").glob("*.parquet"))) == 1


def test_damage_found_when_a_later_stage_loads_it_is_repaired_in_that_stage(converted):
    """The cache check passed, then the file was damaged: calibration, loading ingest, moves it
    aside, recomputes it (same key) and goes on; without the stage graph that is a failure."""
    from schemas.config import build_config
    from tasks.base import CACHED, StageResult, run_stage
    from tasks.registry import SCHEMAS, STAGE_BY_NAME

    corpus, out = converted
    keys = _keys(out)
    store = ArtifactStore(str(out))
    up = {"ingest": StageResult("d0", "ingest", CACHED, keys[("d0", "ingest")])}
    kw = dict(corpus=corpus, store=store, config=build_config(), upstream=up, schemas=SCHEMAS, force=True)
    damaged_data_page(store.path("d0", "ingest", keys[("d0", "ingest")]))
    r = run_stage(STAGE_BY_NAME["calibration"], "d0", **kw)
    assert r.status == "failed" and r.error["code"] == "artifact.unreadable"  # no graph: nothing to recompute with
    r = run_stage(STAGE_BY_NAME["calibration"], "d0", graph=STAGE_BY_NAME, **kw)
    assert r.status == "computed" and r.key == keys[("d0", "calibration")], r
    assert [x["stage"] for x in r.repaired] == ["ingest"] and r.repaired[0]["code"] == "artifact.unreadable"
    assert store.verify("d0", "ingest", keys[("d0", "ingest")], SCHEMAS["ingest"])
    assert len(list((out / "quarantine" / "d0" / "ingest").glob("*.parquet"))) == 1
