"""The generic stage path: cache hits, config changes, forced reruns, failure isolation."""

from __future__ import annotations

import pyarrow as pa
import pytest
from corpus_factory import make_demo

from schemas.arrow import artifact_schema
from schemas.config import build_config
from storage.store import ArtifactStore
from tasks.base import Stage, run_stage, with_note
from tasks.ingest import CALIBRATION, INGEST

TOY_SCHEMA = artifact_schema("toy", 1, [pa.field("n", pa.int64(), nullable=False)])
calls = []


def _toy(ctx):
    calls.append(ctx.demo_id)
    return pa.table({"n": [ctx.table("calibration").num_rows]})


TOY = Stage("toy", "1", ("calibration",), TOY_SCHEMA, _toy, config_section="ingest")
SCHEMAS = {s.name: s.schema for s in (INGEST, CALIBRATION, TOY)}


def _run_all(corpus, store, config, demo="d", force=None):
    res = {}
    for st in (INGEST, CALIBRATION, TOY):
        res[st.name] = run_stage(st, demo, corpus=corpus, store=store, config=config,
                                 upstream={u: res[u] for u in st.inputs}, schemas=SCHEMAS, force=st.name == force)
    return res


@pytest.fixture
def setup(tmp_path):
    make_demo(tmp_path / "corpus", "d")
    calls.clear()
    return tmp_path / "corpus", ArtifactStore(tmp_path / "out")


def test_second_run_is_all_cached(setup):
    corpus, store = setup
    cfg = build_config()
    first = _run_all(corpus, store, cfg)
    assert [r.status for r in first.values()] == ["computed"] * 3
    second = _run_all(corpus, store, cfg)
    assert [r.status for r in second.values()] == ["cached"] * 3
    assert {k: r.key for k, r in first.items()} == {k: r.key for k, r in second.items()}
    assert calls == ["d"]


def test_config_change_recomputes_and_switching_back_finds_old_artifacts(setup):
    corpus, store = setup
    a = _run_all(corpus, store, build_config())
    b = _run_all(corpus, store, build_config(overrides=["ingest.min_views=1"]))
    assert all(r.status == "computed" for r in b.values()) and b["toy"].key != a["toy"].key
    c = _run_all(corpus, store, build_config())
    assert all(r.status == "cached" for r in c.values()) and c["toy"].key == a["toy"].key


def test_force_recomputes_one_stage_with_the_same_key(setup):
    corpus, store = setup
    a = _run_all(corpus, store, build_config())
    b = _run_all(corpus, store, build_config(), force="calibration")
    assert [b[s].status for s in ("ingest", "calibration", "toy")] == ["cached", "computed", "cached"]
    assert b["calibration"].key == a["calibration"].key


def test_deleted_artifact_is_recomputed_alone(setup):
    corpus, store = setup
    a = _run_all(corpus, store, build_config())
    store.remove("d", "calibration", a["calibration"].key)
    b = _run_all(corpus, store, build_config())
    assert [b[s].status for s in ("ingest", "calibration", "toy")] == ["cached", "computed", "cached"]


def test_failure_blocks_only_downstream(setup, tmp_path):
    corpus, store = setup
    (corpus / "d" / "demo.json").write_text("{")
    res = _run_all(corpus, store, build_config())
    assert res["ingest"].status == "failed" and res["ingest"].error["code"] == "demo.malformed_json"
    assert res["calibration"].status == "blocked" and res["toy"].status == "blocked"
    assert calls == []


def test_unexpected_exception_is_recorded_not_raised(setup):
    corpus, store = setup

    def boom(ctx):
        raise RuntimeError("kaput")

    bad = Stage("toy", "2", ("calibration",), TOY_SCHEMA, boom)
    res = _run_all(corpus, store, build_config())
    r = run_stage(bad, "d", corpus=corpus, store=store, config=build_config(),
                  upstream={"calibration": res["calibration"]}, schemas=SCHEMAS)
    assert r.status == "failed" and r.error == {"code": "internal.error", "message": "RuntimeError: kaput"}


def test_a_config_that_reads_fewer_inputs_is_not_blocked_by_the_others(setup):
    """contacts.method=threshold reads only the hand: a failed object stage must neither
    block it nor enter its key (the key must not change when that stage's result does)."""
    from tasks.base import StageResult
    from tasks.contact import CONTACTS

    corpus, store = setup
    res = _run_all(corpus, store, build_config())
    reads = lambda section: ("calibration",) if section.min_views == 1 else ("calibration", "evidence")  # noqa: E731
    st = Stage("toy", "3", ("calibration", "evidence"), TOY_SCHEMA, _toy, config_section="ingest", reads=reads)
    failed = StageResult("d", "evidence", "failed", error={"code": "contact.no_object", "message": "x"})
    up = {"calibration": res["calibration"], "evidence": failed}
    assert run_stage(st, "d", corpus=corpus, store=store, config=build_config(), upstream=up, schemas=SCHEMAS).status == "blocked"
    one = build_config(overrides=["ingest.min_views=1"])
    r = run_stage(st, "d", corpus=corpus, store=store, config=one, upstream=up, schemas=SCHEMAS)
    assert r.status == "computed"
    other = StageResult("d", "evidence", "computed", key="abc")
    r2 = run_stage(st, "d", corpus=corpus, store=store, config=one, upstream={**up, "evidence": other}, schemas=SCHEMAS)
    assert r2.status == "cached" and r2.key == r.key
    assert CONTACTS.reads(build_config(overrides=["contacts.method=threshold"]).contacts) == ("calibration", "wrist_track")
    assert CONTACTS.reads(build_config().contacts) == CONTACTS.inputs


def _noted(ctx):
    calls.append(ctx.demo_id)
    return with_note(pa.table({"n": pa.array([], pa.int64())}), "toy.nothing", "nothing to count")


NOTED = Stage("toy", "4", ("calibration",), TOY_SCHEMA, _noted, config_section="ingest")


def test_a_note_is_a_result_recorded_in_the_provenance_and_read_back_when_cached(setup):
    """A compute function may return with_note(table, code, message): the stage succeeds, the
    note goes into StageResult.note and the artifact's provenance (not the table's metadata),
    a cache hit reports the same note, and a downstream stage reads it with ctx.note."""
    from tasks.base import NOTE_META_KEY, StageContext

    corpus, store = setup
    cfg = build_config()
    res = _run_all(corpus, store, cfg)
    assert res["calibration"].note is None and "note" not in store.provenance("d", "calibration", res["calibration"].key)
    up = {"calibration": res["calibration"]}
    calls.clear()
    first = run_stage(NOTED, "d", corpus=corpus, store=store, config=cfg, upstream=up, schemas=SCHEMAS)
    assert first.status == "computed" and first.ok()
    assert first.note == {"code": "toy.nothing", "message": "nothing to count"}
    assert store.provenance("d", "toy", first.key)["note"] == first.note
    table = store.load("d", "toy", first.key, TOY_SCHEMA)
    assert table.num_rows == 0 and NOTE_META_KEY not in (table.schema.metadata or {})
    again = run_stage(NOTED, "d", corpus=corpus, store=store, config=cfg, upstream=up, schemas=SCHEMAS)
    assert again.status == "cached" and again.key == first.key and again.note == first.note
    assert calls == ["d"]
    ctx = StageContext("d", corpus, store, None, {"calibration": (res["calibration"].key, SCHEMAS["calibration"]),
                                                  "toy": (first.key, TOY_SCHEMA)})
    assert ctx.note("toy") == first.note and ctx.note("calibration") is None
    assert ctx.upstream_note() == first.note
    with pytest.raises(Exception, match="not declared"):
        ctx.note("evidence")


def test_run_records_carry_the_note_and_old_records_read_as_none():
    from flows.convert import demo_failed, status_entry
    from flows.summary import demo_note, without_segments, without_segments_line
    from tasks.base import StageResult

    no_obj = {"code": "contact.no_object", "message": "the bound object was never triangulated"}
    e = status_entry(StageResult("a", "contacts", "computed", key="k", note=no_obj))
    assert e["note"] == no_obj and not demo_failed({"contacts": e})
    old = {"contacts": {"status": "cached", "key": "k", "seconds": 0.1, "error": None}}  # before notes
    assert demo_note(old) is None
    record = {"demos": {"a": {"object_capsule": {**e, "note": no_obj}, "contacts": e},
                        "b": {"contacts": {**e, "note": {"code": "contacts.none", "message": "no contact segment found"}}},
                        "c": {"object_capsule": {**e, "note": no_obj}},  # --until object_capsule
                        "d": old,
                        "e": {"contacts": {"status": "blocked", "key": None, "seconds": 0, "error": {"code": "upstream.failed", "message": ""}, "note": None}}}}
    w = without_segments(record)
    assert w == {"count": 3, "by_reason": {"contact.no_object": 2, "contacts.none": 1},
                 "demos": {"a": "contact.no_object", "b": "contacts.none", "c": "contact.no_object"}}
    assert without_segments_line(record) == "demos without contact segments: 3 (contact.no_object 2, contacts.none 1)"
    assert without_segments_line({"demos": {"d": old}}) == "demos without contact segments: 0"


EXTRA_SCHEMA = artifact_schema("toy2.views", 1, [pa.field("view", pa.string(), nullable=False)])


def _toy2(ctx):
    from tasks.base import StageOutput

    calls.append(ctx.demo_id)
    views = ctx.table("calibration").column("view").to_pylist()
    return StageOutput(with_note(pa.table({"n": [len(views)]}), "toy.noted", "a note"),
                       {"views": pa.table({"view": views})})


TOY2 = Stage("toy2", "1", ("calibration",), TOY_SCHEMA, _toy2, extras=(("views", EXTRA_SCHEMA),))


def _reader(ctx):
    return pa.table({"n": [ctx.extra("toy2", "views", EXTRA_SCHEMA).num_rows]})


READER = Stage("reader", "1", ("toy2",), TOY_SCHEMA, _reader)


def _run_extras(corpus, store, stages=(INGEST, CALIBRATION, TOY2, READER)):
    res, schemas = {}, {**SCHEMAS, "toy2": TOY_SCHEMA, "reader": TOY_SCHEMA}
    for st in stages:
        res[st.name] = run_stage(st, "d", corpus=corpus, store=store, config=build_config(),
                                 upstream={u: res[u] for u in st.inputs}, schemas=schemas)
    return res


def test_a_stage_publishes_its_extra_tables_schema_checked_and_a_later_stage_reads_them(setup):
    """Issue 16: a per-demo structure a later stage reads is its own schema'd table with the
    stage's key (``<stage>.<name>``), not JSON in the main table's metadata."""
    corpus, store = setup
    res = _run_extras(corpus, store)
    assert res["toy2"].status == "computed" and res["toy2"].note == {"code": "toy.noted", "message": "a note"}
    views = store.load("d", "toy2.views", res["toy2"].key, EXTRA_SCHEMA)
    assert views.num_rows == store.load("d", "toy2", res["toy2"].key).column("n")[0].as_py() > 0
    assert store.load("d", "reader", res["reader"].key).column("n")[0].as_py() == views.num_rows
    again = _run_extras(corpus, store)
    assert again["toy2"].status == "cached" and again["toy2"].note == res["toy2"].note and calls == ["d"]


def test_a_missing_extra_table_is_not_a_cache_hit(setup):
    corpus, store = setup
    res = _run_extras(corpus, store)
    store.remove("d", "toy2.views", res["toy2"].key)
    again = _run_extras(corpus, store)
    assert again["toy2"].status == "computed" and again["toy2"].key == res["toy2"].key
    assert store.exists("d", "toy2.views", res["toy2"].key)


def test_an_extra_table_off_its_schema_fails_the_stage(setup):
    corpus, store = setup

    def wrong(ctx):
        from tasks.base import StageOutput

        return StageOutput(pa.table({"n": [1]}), {"views": pa.table({"view": [3]})})

    res = _run_extras(corpus, store, (INGEST, CALIBRATION))
    bad = Stage("toy2", "2", ("calibration",), TOY_SCHEMA, wrong, extras=(("views", EXTRA_SCHEMA),))
    r = run_stage(bad, "d", corpus=corpus, store=store, config=build_config(), upstream={"calibration": res["calibration"]},
                  schemas=SCHEMAS)
    assert r.status == "failed" and r.error["code"].startswith("artifact."), r.error
    assert not store.exists("d", "toy2", r.key)


def test_a_damaged_extra_table_is_quarantined_and_recomputed_when_a_later_stage_reads_it(setup):
    corpus, store = setup
    res = _run_extras(corpus, store)
    path = store.path("d", "toy2.views", res["toy2"].key)
    with open(path, "r+b") as f:
        f.write(b"garbage!")
    graph = {s.name: s for s in (INGEST, CALIBRATION, TOY2, READER)}
    schemas = {**SCHEMAS, "toy2": TOY_SCHEMA, "reader": TOY_SCHEMA}
    r = run_stage(READER, "d", corpus=corpus, store=store, config=build_config(), upstream={"toy2": res["toy2"]},
                  schemas=schemas, force=True, graph=graph)
    assert r.status == "computed", r.error
    assert [x["stage"] for x in r.repaired] == ["toy2.views"] and r.repaired[0]["quarantined"]
    assert store.load("d", "toy2.views", res["toy2"].key, EXTRA_SCHEMA).num_rows > 0
