"""Per-demo pipelining (issue 15 item 7): a demo's next stage starts when its own inputs are
done, not when every demo has finished the stage before.

The bookkeeping (flows.convert.Pipeline, run_pipeline) is tested on a fake executor whose
completion order the test chooses; the flow test makes one demo's ingest wait until the other
demo's last stage has been reported, which under one wave per stage can never happen."""

from __future__ import annotations

import dataclasses
import threading

import pytest
from corpus_factory import two_demo_corpus

from flows.cli import main
from flows.convert import Pipeline, run_pipeline
from flows.progress import hooked
from storage.runs import latest_run
from tasks.base import COMPUTED, FAILED, StageResult
from tasks.registry import STAGE_BY_NAME, stages_until


class FakeRunner:
    """Submissions complete in the order ``pick`` chooses among those under way."""

    def __init__(self, pick, fail=()):
        self.pick, self.fail = pick, set(fail)
        self.under_way: list[tuple[str, str]] = []
        self.max_under_way = 0
        self.submitted: list[tuple[str, str, tuple[str, ...]]] = []
        self.completed: list[tuple[str, str]] = []

    def submit(self, demo, stage, upstream):
        self.submitted.append((demo, stage, tuple(sorted(upstream))))
        self.under_way.append((demo, stage))
        self.max_under_way = max(self.max_under_way, len(self.under_way))
        return (demo, stage)

    def first_done(self, futures):
        fut = self.pick(futures)
        self.under_way.remove(fut)
        self.completed.append(fut)
        return fut

    def result_of(self, fut, demo, stage):
        return StageResult(demo, stage, FAILED if fut in self.fail else COMPUTED)


STAGES = stages_until("contacts")


def _drive(demos, pick, max_in_flight, fail=()):
    fake = FakeRunner(pick, fail)
    pipe = Pipeline(demos, STAGES)
    run_pipeline(pipe, fake.submit, fake.first_done, fake.result_of, max_in_flight)
    return pipe, fake


def test_a_demo_stuck_in_its_first_stage_does_not_hold_the_others():
    demos = ["a", "b", "c"]

    def never_a_while_others_run(futures):  # a's ingest completes only when nothing else is under way
        others = [f for f in futures if f[0] != "a"]
        return others[0] if others else futures[0]

    pipe, fake = _drive(demos, never_a_while_others_run, max_in_flight=2)
    first_a = fake.completed.index(("a", "ingest"))
    for d in ("b", "c"):  # every stage of b and c finished before a's ingest
        assert {s for dd, s in fake.completed[:first_a] if dd == d} == {s.name for s in STAGES}, d
    assert pipe.finished() and len(pipe.results) == len(demos) * len(STAGES)
    assert fake.max_under_way <= 2


def test_each_stage_gets_exactly_its_own_demos_inputs_and_starts_only_after_them():
    pipe, fake = _drive(["a", "b"], lambda futures: futures[-1], max_in_flight=3)
    done_before: dict[tuple[str, str], int] = {}
    for i, (demo, stage, upstream) in enumerate(fake.submitted):
        want = tuple(sorted(STAGE_BY_NAME[stage].inputs))
        assert upstream == want, (demo, stage)
        done_before[(demo, stage)] = i
    for demo, stage in fake.completed:  # an input completed before its consumer was submitted
        for u in STAGE_BY_NAME[stage].inputs:
            assert fake.completed.index((demo, u)) < fake.completed.index((demo, stage))
    assert fake.max_under_way <= 3


def test_earlier_demos_go_first_so_demos_finish_end_to_end():
    demos = [f"d{i}" for i in range(6)]
    _, fake = _drive(demos, lambda futures: futures[0], max_in_flight=2)  # oldest submission first
    last_stage = STAGES[-1].name
    finish = [fake.completed.index((d, last_stage)) for d in demos]
    assert finish == sorted(finish)  # demos complete in corpus order
    # the first demo is complete long before the last demo's first stage would be in a wave run
    assert finish[0] < len(demos) * len(STAGES) // 2


def test_a_failed_stage_leaves_the_other_demos_whole():
    _, fake = _drive(["a", "b"], lambda futures: futures[0], max_in_flight=2, fail={("a", "calibration")})
    assert {s for d, s in fake.completed if d == "b"} == {s.name for s in STAGES}
    # a's later stages are still handed to run_stage, which reports them blocked (tasks/base.py)
    assert {s for d, s in fake.completed if d == "a"} == {s.name for s in STAGES}


def test_a_demo_named_twice_runs_once():
    pipe, fake = _drive(["a", "a"], lambda futures: futures[0], max_in_flight=2)
    assert len(fake.submitted) == len(STAGES) and pipe.finished()


@pytest.mark.usefixtures("prefect_harness")
def test_in_the_flow_one_demos_slow_ingest_does_not_hold_the_other_demos_next_stage(tmp_path, monkeypatch):
    """d0's ingest waits until d1's calibration (its next stage) has been reported to the
    progress hooks. One wave per stage could only start d1's calibration after d0's ingest, so
    there the wait would time out and the order below would be reversed."""
    corpus = two_demo_corpus(tmp_path / "corpus")
    released = threading.Event()
    order: list[tuple[str, str, str]] = []
    ingest = STAGE_BY_NAME["ingest"]

    def slow_for_d0(ctx):
        if ctx.demo_id == "d0":
            released.wait(timeout=90)
        return ingest.compute(ctx)

    def hook(r):
        order.append((r.demo, r.stage, r.status))
        if (r.demo, r.stage) == ("d1", "calibration"):
            released.set()

    monkeypatch.setitem(STAGE_BY_NAME, "ingest", dataclasses.replace(ingest, compute=slow_for_d0))
    out = tmp_path / "out"
    with hooked(hook):
        rc = main(["convert", str(corpus), "--out", str(out), "--quiet", "--workers", "2", "--until", "calibration"])
    assert rc == 0
    assert released.is_set(), "d1's calibration never finished while d0's ingest was running"
    seen = [(d, s) for d, s, _ in order]
    assert seen.index(("d1", "calibration")) < seen.index(("d0", "ingest"))
    assert sorted(order) == sorted((d, s, "computed") for d in ("d0", "d1") for s in ("ingest", "calibration"))
    rec = latest_run(str(out))  # the run record is whole, in corpus order
    assert list(rec["demos"]) == ["d0", "d1"]
    assert {s: e["status"] for s, e in rec["demos"]["d0"].items()} == {"ingest": "computed", "calibration": "computed"}
