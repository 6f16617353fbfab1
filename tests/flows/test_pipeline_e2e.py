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
    assert main(["convert", str(corpus), "--out", str(out), *FAST]) == 0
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


def test_evaluate_reports_follow_their_json_contracts(synth, capsys):
    import json

    corpus, out = synth
    capsys.readouterr()
    assert main(["evaluate", "hands", str(out), "--corpus", str(corpus), "--json"]) == 0
    hands = json.loads(capsys.readouterr().out)
    assert set(hands["demos"]) == {"s0000_pick_place", "s0001_neg_wave"}
    for block in (hands["overall"], *hands["demos"].values()):
        assert set(block["detection_rate"]) == {"left", "right"}
        assert all(0.0 <= r <= 1.0 for r in block["detection_rate"].values())
        assert block["reprojection_median_px"] >= 0.0
        for k in ("position_rmse_mm", "rotation_median_deg", "jitter"):
            assert set(block[k]) == {"raw", "smoothed"}
    assert main(["evaluate", "contacts", str(out), "--json"]) == 0  # corpus taken from the run record
    contacts = json.loads(capsys.readouterr().out)
    for metric in ("SR(3)", "SR(5)", "SR(10)", "MAE", "MoF", "IoU", "Precision", "F1"):
        assert metric in contacts["overall"], metric
    gt = json.loads((corpus / "s0000_pick_place" / "annotations.json").read_text())["contacts"]
    assert contacts["demos"]["s0000_pick_place"]["ground_truth"] == gt
    assert contacts["demos"]["s0001_neg_wave"]["ground_truth"] == []
    assert all(isinstance(iv, list) and len(iv) == 2 for d in contacts["demos"].values() for iv in d["predicted"])
    assert "upstream.failed" not in contacts["failed"].values()  # a failed demo is listed with its root cause


def _tables(out, demo):
    """stage -> (key, rows as JSON text (NaN-safe), schema metadata) of a demo's latest run."""
    import json

    import pyarrow.parquet as pq

    from storage.store import ArtifactStore

    store = ArtifactStore(str(out))
    res = {}
    for name, e in latest_run(out)["demos"][demo].items():
        if e["status"] in ("computed", "cached"):
            t = pq.read_table(store.path(demo, name, e["key"]))
            res[name] = (e["key"], json.dumps(t.to_pylist()), t.schema.metadata)
    return res


def test_a_demo_alone_gives_the_bytes_it_gave_beside_another(synth, tmp_path):
    """No native object (optical flow, detectors) carries state from one demo to the next:
    converting one demo alone, in one worker, reproduces every value and metadata entry
    the corpus run (two demos, two threads) published for it."""
    corpus, out = synth
    alone = tmp_path / "alone"
    main(["convert", str(corpus), "--out", str(alone), *FAST, "--workers", "1", "--demos", "s0000_pick_place"])
    a, b = _tables(out, "s0000_pick_place"), _tables(alone, "s0000_pick_place")
    assert set(a) == set(b) and "object_capsule" in a
    for name in a:
        assert a[name] == b[name], name


def test_robot_stages_plan_the_grasp_demo_and_say_why_the_negative_has_none(synth):
    """trajectories and episodes are computed for every demo; the grasp demo gets episodes that
    start with a transit and contain its contact segment, a QA picture is written, and the
    negative publishes empty artifacts noted episodes.no_segments."""
    import json

    from storage.store import ArtifactStore
    from tasks.registry import SCHEMAS

    _, out = synth
    rec = latest_run(out)["demos"]
    store = ArtifactStore(str(out))
    pos = rec["s0000_pick_place"]
    assert pos["trajectories"]["status"] in ("computed", "cached") and pos["episodes"]["status"] in ("computed", "cached")
    segs = [r for r in store.load("s0000_pick_place", "contacts", pos["contacts"]["key"]).to_pylist() if r["kind"] == "contact"]
    ep = store.load("s0000_pick_place", "episodes", pos["episodes"]["key"], SCHEMAS["episodes"])
    meta = json.loads(ep.schema.metadata[b"episodes"])
    if segs:  # the pick-and-place demo normally has one
        assert 1 <= len(meta["episodes"]) <= 10
        rows = [r for r in ep.to_pylist() if r["episode"] == 0]
        assert rows[0]["phase"] == "transit" and {"approach", "close", "contact", "open", "retreat"} <= {r["phase"] for r in rows}
        assert (out / "diagnostics" / "s0000_pick_place" / "trajectories.png").stat().st_size > 10_000
    neg = rec["s0001_neg_wave"]
    for name in ("trajectories", "episodes"):
        assert neg[name]["status"] in ("computed", "cached"), neg[name]
        assert store.load("s0001_neg_wave", name, neg[name]["key"]).num_rows == 0
    assert neg["episodes"]["note"]["code"] == "episodes.no_segments"


def test_rerun_of_trajectories_recomputes_exactly_it_and_what_reads_it(synth):
    corpus, out = synth
    before = latest_run(out)["demos"]
    assert main(["rerun", "trajectories", "--out", str(out), "--quiet"]) == 0
    assert downstream_of("trajectories") == {"trajectories", "episodes", "replay"}
    for demo, stages in _status(out).items():
        for name, st in stages.items():
            if before[demo][name]["status"] in ("computed", "cached"):
                assert st == ("computed" if name in downstream_of("trajectories") else "cached"), (demo, name, st)


def test_evaluate_json_exits_0_every_time_as_a_subprocess(synth):
    """A user's script runs `evaluate … --json` and trusts its exit code (issue 15: it aborted with
    134 after printing complete JSON in about two runs of three)."""
    import json
    import os
    import subprocess
    import sys

    from prefect.settings import get_current_settings

    _, out = synth
    env = dict(os.environ, PREFECT_API_URL=str(get_current_settings().api.url))
    for i in range(10):
        what = ("contacts", "replay")[i % 2]
        extra = ["--no-clips"] if what == "replay" else []
        r = subprocess.run([sys.executable, "-m", "flows.cli", "evaluate", what, str(out), "--json", *extra],
                           env=env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, (i, what, r.returncode, r.stderr[-2000:])
        assert "overall" in json.loads(r.stdout)


def test_the_planners_object_model_is_a_key_that_reaches_the_opening_widths(synth, tmp_path):
    """trajectories.object_model picks the solid the grasps are corrected onto and the opening is
    sized for (set together with replay.object_model): "cloud" (the mask-area radius, ~1.4× the
    default cylinder's) must change the pick's widths, and only trajectories and later recompute."""
    import shutil

    from storage.store import ArtifactStore

    corpus, src = synth
    out = tmp_path / "copy"
    shutil.copytree(src, out)

    def widths():
        e = latest_run(out)["demos"]["s0000_pick_place"]["trajectories"]
        t = ArtifactStore(str(out)).load("s0000_pick_place", "trajectories", e["key"])
        return sorted({w for w in t.column("object_width_m").to_pylist() if w is not None})

    base = widths()
    if not base:
        pytest.skip("the pick-and-place demo of this corpus has no sized grasp")
    assert main(["convert", str(corpus), "--out", str(out), *FAST, "--until", "trajectories",
                 "--set", "trajectories.object_model=cloud"]) == 0
    st = _status(out)["s0000_pick_place"]
    assert st["trajectories"] == "computed" and st["contacts"] == "cached"
    assert widths() != base
