"""``prefect.yaml`` (issue 15 item 6): the deployment Prefect users create with ``prefect deploy``.

The fast test checks the file against the flow it names (entrypoint imports, parameters bind to
the flow's signature, schedules parse). The slow one does what the README tells an operator: a
real ``prefect server start``, ``prefect work-pool create``, ``prefect deploy --all`` from the
repository, then a run of the deployment picked up by ``prefect worker start --run-once``, which
converts the corpus into the output folder the environment named."""

from __future__ import annotations

import importlib.util
import inspect
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from corpus_factory import two_demo_corpus

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
ENV = {"HOWTRANSFER_CORPUS": "/data/corpus", "HOWTRANSFER_OUT": "/data/out"}


def _deployment() -> dict:
    spec = yaml.safe_load((REPO / "prefect.yaml").read_text())
    assert [d["name"] for d in spec["deployments"]] == ["howtransfer-corpus"]
    return spec["deployments"][0]


def _flow(entrypoint: str):
    path, name = entrypoint.split(":")
    mod_spec = importlib.util.spec_from_file_location("entry_" + Path(path).stem, REPO / path)
    mod = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(mod)
    return getattr(mod, name)


def test_prefect_yaml_names_the_scheduled_flow_with_parameters_it_takes(monkeypatch):
    from prefect import Flow
    from prefect.client.schemas.schedules import CronSchedule
    from prefect.utilities.templating import apply_values

    dep = _deployment()
    flow = _flow(dep["entrypoint"])
    assert isinstance(flow, Flow) and flow.name == "howtransfer-scheduled-convert"
    sig = inspect.signature(flow.fn)
    for k, v in ENV.items():
        monkeypatch.setenv(k, v)
    params = apply_values(dep["parameters"], os.environ, remove_notset=False)  # as `prefect deploy` does
    assert params["corpus"] == "/data/corpus" and params["out"] == "/data/out"
    bound = sig.bind(**params)  # no unknown parameter, every required one given
    assert set(bound.arguments) == set(sig.parameters)  # and the file lists all of them, for operators to edit
    for s in dep["schedules"]:
        CronSchedule(cron=s["cron"], timezone=s.get("timezone"))
    assert dep["work_pool"]["name"]


def test_the_deployment_parameters_convert_with_the_paper_defaults(tmp_path, monkeypatch):
    """``config_json: {}`` in the file means the paper defaults, recorded in full in the run."""
    from flows import convert as conv
    from schemas.config import build_config

    seen = {}

    def fake_convert_flow(corpus, out, demos, until, config_json, *rest):
        seen.update(corpus=corpus, demos=demos, until=until, config=config_json)
        return {"demos": {}}

    monkeypatch.setattr(conv, "convert_flow", fake_convert_flow)
    corpus = two_demo_corpus(tmp_path / "corpus")
    params = {**_deployment()["parameters"], "corpus": str(corpus), "out": str(tmp_path / "out")}
    conv.scheduled_convert.fn(**params)
    assert seen == {"corpus": str(corpus), "demos": ["d0", "d1"], "until": None,
                    "config": build_config().model_dump(mode="json")}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def _prefect(*args, env, timeout=300) -> subprocess.CompletedProcess:
    r = subprocess.run([str(BIN / "prefect"), *args], env=env, cwd=REPO, capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, f"prefect {' '.join(args)}: exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.mark.slow
def test_prefect_deploy_all_then_a_worker_runs_the_deployment(tmp_path):
    corpus, out = two_demo_corpus(tmp_path / "corpus"), tmp_path / "out"
    port = _free_port()
    api = f"http://127.0.0.1:{port}/api"
    env = dict(os.environ, PREFECT_HOME=str(tmp_path / "prefect"), PREFECT_API_URL=api,
               PREFECT_SERVER_ANALYTICS_ENABLED="false", PYTHONPATH=str(REPO),
               HOWTRANSFER_CORPUS=str(corpus), HOWTRANSFER_OUT=str(out))
    server_log = tmp_path / "server.log"
    server = subprocess.Popen([str(BIN / "prefect"), "server", "start", "--host", "127.0.0.1", "--port", str(port)],
                              env=env, stdout=server_log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)
    try:
        import urllib.request

        t0 = time.monotonic()
        while True:
            try:
                if urllib.request.urlopen(f"{api}/health", timeout=2).status == 200:
                    break
            except OSError:
                pass
            assert time.monotonic() - t0 < 180 and server.poll() is None, server_log.read_text()[-3000:]
            time.sleep(1)
        _prefect("work-pool", "create", "howtransfer", "--type", "process", env=env)
        _prefect("--no-prompt", "deploy", "--all", env=env)
        name = "howtransfer-scheduled-convert/howtransfer-corpus"
        dep = json.loads(_prefect("deployment", "inspect", name, "--output", "json", env=env).stdout)
        assert dep["parameters"]["corpus"] == str(corpus) and dep["parameters"]["out"] == str(out)
        assert [s["schedule"]["cron"] for s in dep["schedules"]] == ["0 2 * * *"]
        assert dep["entrypoint"] == "flows/convert.py:scheduled_convert"
        # a run now (the nightly schedule would not fire during a test), with a short pipeline
        _prefect("deployment", "run", name, "--param", "until=calibration", env=env)
        _prefect("worker", "start", "--pool", "howtransfer", "--run-once", env=env, timeout=600)
        records = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
        assert [r["command"] for r in records] == ["scheduled"] and records[0]["finished"]
        assert {d: {s: e["status"] for s, e in st.items()} for d, st in records[0]["demos"].items()} == \
            {d: {"ingest": "computed", "calibration": "computed"} for d in ("d0", "d1")}
    finally:
        _stop(server)
