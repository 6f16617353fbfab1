"""The whole stage graph on a small synthetic corpus: caching and exact invalidation by --set."""

from __future__ import annotations

import pytest

from flows.cli import main
from flows.sample_corpus import sample_corpus
from storage.runs import latest_run
from tasks.registry import STAGES, downstream_of

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("prefect_harness")]
FAST = ["--set", "hands_2d.backend=precomputed", "--quiet"]


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("e2e")
    sample_corpus(root / "corpus", demos=2, seed=4242, tasks=["pick_place", "neg_wave"], size=(320, 240), workers=1)
    out = root / "out"
    main(["convert", str(root / "corpus"), "--out", str(out), *FAST])
    return root / "corpus", out


def _status(out):
    return {d: {s: e["status"] for s, e in st.items()} for d, st in latest_run(out)["demos"].items()}


def test_every_stage_of_every_demo_has_a_result(synth):
    _, out = synth
    rec = latest_run(out)
    assert set(rec["demos"]) and all(set(st) == {s.name for s in STAGES} for st in rec["demos"].values())
    for demo, stages in rec["demos"].items():
        for name in ("ingest", "calibration", "hands_2d", "wrist_track"):
            assert stages[name]["status"] == "computed", (demo, name, stages[name]["error"])


def test_set_recomputes_exactly_that_stage_and_downstream_then_back_is_cached(synth):
    corpus, out = synth
    before = latest_run(out)["demos"]
    ok = lambda st: st in ("computed", "cached")  # noqa: E731
    assert main(["convert", str(corpus), "--out", str(out), *FAST]) in (0, 1)
    assert {s for st in _status(out).values() for s in st.values() if ok(s)} == {"cached"}
    changed = downstream_of("wrist_track")
    main(["convert", str(corpus), "--out", str(out), *FAST, "--set", "wrist_track.outlier_gate_m=0.05"])
    for demo, stages in _status(out).items():
        for name, st in stages.items():
            if before[demo][name]["status"] not in ("computed", "cached"):
                continue
            assert st == ("computed" if name in changed else "cached"), (demo, name, st)
    main(["convert", str(corpus), "--out", str(out), *FAST])
    after = latest_run(out)["demos"]
    for demo, stages in after.items():
        for name, e in stages.items():
            if before[demo][name]["status"] in ("computed", "cached"):
                assert e["status"] == "cached" and e["key"] == before[demo][name]["key"], (demo, name)
