"""Corpus conversion through Prefect: caching, failure isolation, runners, reproducibility.

These run the corpus-level stages (``--until calibration``) on tiny hand-made corpora; the
method stages run end to end in tests/flows/test_pipeline_e2e.py.
"""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest
from corpus_factory import make_bad_corpus, make_demo, two_demo_corpus

from flows.cli import main
from storage.runs import latest_run
from storage.store import ArtifactStore

pytestmark = pytest.mark.usefixtures("prefect_harness")
UNTIL = ["--until", "calibration"]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return two_demo_corpus(tmp_path_factory.mktemp("flow") / "corpus")


def _statuses(out):
    rec = latest_run(out)
    return {d: {s: e["status"] for s, e in st.items()} for d, st in rec["demos"].items()}


def test_bad_inputs_are_reported_and_the_good_demo_converts(tmp_path, capsys):
    expected = make_bad_corpus(tmp_path / "corpus")
    rc = main(["convert", str(tmp_path / "corpus"), "--out", str(tmp_path / "out"), "--quiet", *UNTIL])
    assert rc == 1
    capsys.readouterr()
    assert main(["status", str(tmp_path / "out"), "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert set(status) == {"run_id", "demos", "without_segments", "repaired", "unfinished"}
    assert status["repaired"] == [] and status["unfinished"] == []
    assert status["without_segments"] == {"count": 0, "by_reason": {}, "demos": {}}  # failures are not notes
    demos = status["demos"]
    assert all(e["status"] == "computed" for e in demos["good"].values())
    for demo, code in expected.items():
        assert demos[demo]["ingest"]["status"] == "failed", demo
        assert demos[demo]["ingest"]["error"]["code"] == code, demo
        assert demo in demos[demo]["ingest"]["error"]["message"]
        assert all(e["status"] == "blocked" for s, e in demos[demo].items() if s != "ingest")


def test_second_convert_computes_nothing(corpus, tmp_path):
    out = str(tmp_path / "out")
    assert main(["convert", str(corpus), "--out", out, "--quiet", *UNTIL]) == 0
    assert main(["convert", str(corpus), "--out", out, "--quiet", *UNTIL]) == 0
    assert {s for st in _statuses(out).values() for s in st.values()} == {"cached"}


def test_demos_and_until_select_the_work(corpus, tmp_path):
    out = str(tmp_path / "out")
    assert main(["convert", str(corpus), "--out", out, "--quiet", "--demos", "d1", "--until", "ingest"]) == 0
    assert _statuses(out) == {"d1": {"ingest": "computed"}}


def test_usage_and_config_errors_exit_2(corpus, tmp_path):
    out = str(tmp_path / "out")
    assert main(["convert", str(corpus), "--out", out, "--set", "ingest.bogus=1"]) == 2
    assert main(["convert", str(corpus), "--out", out, "--set", "hands_2d.backend=nosuch"]) == 2
    assert main(["convert", str(corpus), "--out", out, "--until", "nosuchstage"]) == 2
    assert main(["rerun", "ingest", "--out", out]) == 2  # nothing to rerun yet
    assert main(["convert", str(corpus / "nope"), "--out", out]) == 2


def test_an_unexpected_crash_exits_3_not_1(tmp_path, monkeypatch, capsys):
    """Exit 1 means "some demo failed" and `make demo` accepts it; a crash must not look like that."""
    from flows import cli

    def boom(args):
        raise RuntimeError("no OpenGL")

    monkeypatch.setitem(cli.COMMANDS, "status", boom)
    assert main(["status", str(tmp_path)]) == 3
    assert "no OpenGL" in capsys.readouterr().err


def test_rerun_recomputes_the_stage_and_only_what_changes(corpus, tmp_path):
    out = str(tmp_path / "out")
    assert main(["convert", str(corpus), "--out", out, "--quiet", *UNTIL]) == 0
    assert main(["rerun", "calibration", "--out", out, "--quiet", "--demos", "d0"]) == 0
    assert _statuses(out) == {"d0": {"ingest": "cached", "calibration": "computed"}}


def _keys_and_tables(out):
    store = ArtifactStore(out)
    return {(d, s): (k, pq.read_table(store.path(d, s, k)).to_pylist()) for d, s, k in store.list_artifacts()}


def test_two_output_folders_hold_identical_keys_and_tables(corpus, tmp_path):
    for name in ("a", "b"):
        assert main(["convert", str(corpus), "--out", str(tmp_path / name), "--quiet", *UNTIL]) == 0
    assert _keys_and_tables(tmp_path / "a") == _keys_and_tables(tmp_path / "b")


@pytest.mark.slow
@pytest.mark.parametrize("runner", ["process", "dask"])
def test_other_runners_give_the_same_keys(corpus, tmp_path, runner):
    assert main(["convert", str(corpus), "--out", str(tmp_path / "t"), "--quiet", *UNTIL]) == 0
    assert main(["convert", str(corpus), "--out", str(tmp_path / runner), "--quiet", "--runner", runner, *UNTIL]) == 0
    a = {k: v[0] for k, v in _keys_and_tables(tmp_path / "t").items()}
    b = {k: v[0] for k, v in _keys_and_tables(tmp_path / runner).items()}
    assert a == b and len(a) == 4


def test_scheduled_flow_picks_up_new_demos(tmp_path):
    from flows.convert import scheduled_convert
    from schemas.config import build_config

    corpus, out = tmp_path / "corpus", str(tmp_path / "out")
    make_demo(corpus, "first")
    cfg = build_config().model_dump(mode="json")
    scheduled_convert(str(corpus), out, cfg, "calibration")
    make_demo(corpus, "second", seed=5)
    rec = scheduled_convert(str(corpus), out, cfg, "calibration")
    assert {d: {s: e["status"] for s, e in st.items()} for d, st in rec["demos"].items()} == {
        "first": {"ingest": "cached", "calibration": "cached"},
        "second": {"ingest": "computed", "calibration": "computed"}}
