"""A run killed mid-stage, and two runs on one output folder at once, leave only valid artifacts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from corpus_factory import make_demo

from storage.runs import list_runs, run_state
from storage.store import ArtifactStore
from tasks.registry import SCHEMAS

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("prefect_harness")]


def _env() -> dict[str, str]:
    from prefect.settings import get_current_settings

    env = dict(os.environ)
    env["PREFECT_API_URL"] = str(get_current_settings().api.url)  # share the session's test server
    return env


def _convert(corpus: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "flows.cli", "convert", str(corpus), "--out", str(out), "--quiet", "--until", "calibration"],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _all_valid(out: Path) -> int:
    store = ArtifactStore(out)
    arts = store.list_artifacts()
    for demo, stage, key in arts:
        store.load(demo, stage, key, SCHEMAS[stage])  # raises on any schema or footer problem
        assert store.provenance(demo, stage, key)["key"] == key
    return len(arts)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("crash") / "corpus"
    for i in range(6):
        make_demo(root, f"d{i}", kind="mp4", n_frames=240, size=(320, 240), seed=i)
    return root


def test_sigkill_mid_run_then_rerun_completes(corpus, tmp_path):
    out = tmp_path / "out"
    proc = _convert(corpus, out)
    deadline = time.time() + 240
    while time.time() < deadline and not list((out / "artifacts").glob("*/*/*.parquet")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    store = ArtifactStore(out)
    (rid,) = list_runs(store)  # the killed run's record, written when it started (issue 15 item 5)
    assert not store.read_json(f"runs/{rid}.json")["finished"], "the killed run finished before it was killed"
    assert run_state(store.read_json(f"runs/{rid}.json")) == "interrupted"
    done = len(list((out / "artifacts").glob("*/*/*.parquet")))
    assert 0 < done < 12
    _all_valid(out)
    again = _convert(corpus, out)
    log, _ = again.communicate(timeout=600)
    assert again.returncode == 0, log
    assert _all_valid(out) == 12


def test_two_converts_on_one_folder_at_once(corpus, tmp_path):
    out = tmp_path / "out"
    procs = [_convert(corpus, out) for _ in range(2)]
    for p in procs:
        log, _ = p.communicate(timeout=600)
        assert p.returncode == 0, log
    assert _all_valid(out) == 12
    assert len(list_runs(ArtifactStore(out))) == 2
