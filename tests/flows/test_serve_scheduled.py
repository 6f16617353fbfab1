"""`howtransfer serve` against a real local Prefect server (`prefect server start`), as the README
tells an operator to run it (issue 15 item 6): the deployment's schedule fires, each run converts
the corpus as it is then, and a demo added to the corpus is converted by the next run while the
other demos are cache hits. Runs only up to `ingest` to stay short; the schedule, not the stages,
is under test."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flows.sample_corpus import sample_corpus

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _records(out: Path) -> list[dict]:
    runs = sorted((out / "runs").glob("*.json"), key=os.path.getmtime) if (out / "runs").is_dir() else []
    out_ = []
    for f in runs:
        try:
            out_.append(json.loads(f.read_text()))
        except json.JSONDecodeError:  # being written
            pass
    return out_


def _wait(pred, timeout_s: float, what: str, logs: list[Path]):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        got = pred()
        if got:
            return got
        time.sleep(1.0)
    tails = "\n".join(f"--- {p}:\n{p.read_text()[-2000:]}" for p in logs if p.exists())
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}\n{tails}")


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def test_a_served_deployment_runs_on_its_schedule_and_picks_up_a_new_demo(tmp_path):
    src, corpus, out = tmp_path / "all", tmp_path / "corpus", tmp_path / "out"
    sample_corpus(src, demos=2, seed=777, tasks=["pick_place", "neg_wave"], size=(160, 120), workers=1)
    first, second = sorted(p.name for p in src.iterdir() if p.is_dir())
    corpus.mkdir()
    shutil.copytree(src / first, corpus / first)
    port = _free_port()
    api = f"http://127.0.0.1:{port}/api"
    env = dict(os.environ, PREFECT_HOME=str(tmp_path / "prefect"), PREFECT_API_URL=api,
               PREFECT_SERVER_ANALYTICS_ENABLED="false")
    server_log, serve_log = tmp_path / "server.log", tmp_path / "serve.log"
    server = subprocess.Popen([str(BIN / "prefect"), "server", "start", "--host", "127.0.0.1", "--port", str(port)],
                              env=env, stdout=server_log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)
    serve = None
    try:
        import urllib.request

        def healthy():
            try:
                return urllib.request.urlopen(f"{api}/health", timeout=2).status == 200
            except OSError:
                return False

        _wait(healthy, 180, "the Prefect server", [server_log])
        serve = subprocess.Popen([sys.executable, "-m", "flows.cli", "serve", str(corpus), "--out", str(out),
                                  "--interval", "10", "--until", "ingest", "--set", "hands_2d.backend=precomputed"],
                                 env=env, stdout=serve_log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)

        def scheduled_with(demo, status):
            return [r for r in _records(out) if r.get("command") == "scheduled"
                    and r["demos"].get(demo, {}).get("ingest", {}).get("status") == status]

        _wait(lambda: scheduled_with(first, "computed"), 240, f"a scheduled run converting {first}", [serve_log, server_log])
        shutil.copytree(src / second, corpus / second)  # the corpus grows while the deployment is served
        runs = _wait(lambda: scheduled_with(second, "computed"), 240, f"a scheduled run converting {second}",
                     [serve_log, server_log])
        assert runs[-1]["demos"][first]["ingest"]["status"] == "cached"  # the unchanged demo is a cache hit
        assert serve.poll() is None, serve_log.read_text()[-2000:]  # still serving
    finally:
        if serve is not None:
            _stop(serve)
        _stop(server)
