"""Scale-out (issue 15 item 8): ``--runner dask --dask-address`` against a ``distributed``
cluster of separate worker processes, with the artifact store on S3 (``--out s3://bucket/p``).

Everything runs as a user would: moto's S3 server on 127.0.0.1, ``dask scheduler`` and ``dask
worker --nworkers 2`` as processes of their own (credentials and endpoint through the standard
``AWS_*`` variables, which the workers get too), and ``howtransfer convert / convert / rerun /
status / evaluate`` as subprocesses. The workers, not the CLI process, compute the stages: the
scheduler's task counts say so."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_runner import REPO, harness_env
from cli_runner import howtransfer as _howtransfer

from flows.sample_corpus import sample_corpus

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("prefect_harness")]
BIN = Path(sys.executable).parent
UNTIL = "wrist_track"  # hands from the corpus's detections: cheap, and `evaluate hands` can score it
STAGES = ("ingest", "calibration", "hands_2d", "wrist_track")


def howtransfer(*args, **kw) -> subprocess.CompletedProcess:
    t0 = time.monotonic()
    r = _howtransfer(*args, **kw)
    print(f"{time.monotonic() - t0:6.1f} s  howtransfer {' '.join(map(str, args[:3]))}: exit {r.returncode}")
    return r


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, proc: subprocess.Popen, log: Path, timeout_s: float = 60) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode}:\n{log.read_text()[-3000:]}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.3)
    raise AssertionError(f"nothing listens on {port} after {timeout_s} s:\n{log.read_text()[-3000:]}")


def _start(cmd: list[str], env: dict, log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=env, cwd=REPO, stdout=log.open("w"), stderr=subprocess.STDOUT,
                            start_new_session=True)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def _keys(s3, bucket: str) -> list[str]:
    pages = s3.get_paginator("list_objects_v2").paginate(Bucket=bucket)
    return sorted(o["Key"] for page in pages for o in page.get("Contents", []))


def _ok(r: subprocess.CompletedProcess, code: int = 0) -> subprocess.CompletedProcess:
    assert r.returncode == code, f"exit {r.returncode}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
    return r


def test_dask_cluster_with_the_store_on_s3_convert_rerun_status_evaluate(tmp_path):
    corpus = tmp_path / "corpus"
    sample_corpus(corpus, demos=2, seed=4242, tasks=["pick_place", "pour"], size=(160, 120), workers=1)
    demos = sorted(p.name for p in corpus.iterdir() if p.is_dir())
    s3_port, sched_port = _free_port(), _free_port()
    s3_env = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1",
              "AWS_ENDPOINT_URL": f"http://127.0.0.1:{s3_port}"}
    base = {k: v for k, v in os.environ.items() if not k.startswith(("AWS_", "PREFECT_API_URL"))}
    # the workers import flows/tasks from this checkout; every process uses the session's Prefect server
    # (as on a real cluster: one PREFECT_API_URL for the CLI and the workers)
    env = {**base, **s3_env, **harness_env(), "PYTHONPATH": str(REPO)}
    addr = f"tcp://127.0.0.1:{sched_port}"
    procs: list[subprocess.Popen] = []
    try:
        procs.append(_start([str(BIN / "moto_server"), "-H", "127.0.0.1", "-p", str(s3_port)], env, tmp_path / "s3.log"))
        _wait_port(s3_port, procs[-1], tmp_path / "s3.log")
        procs.append(_start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(sched_port),
                             "--no-dashboard"], env, tmp_path / "scheduler.log"))
        _wait_port(sched_port, procs[-1], tmp_path / "scheduler.log")
        procs.append(_start([str(BIN / "dask"), "worker", addr, "--nworkers", "2", "--nthreads", "1",
                             "--no-dashboard", "--local-directory", str(tmp_path / "dask")], env,
                            tmp_path / "workers.log"))
        import boto3
        from distributed import Client

        s3 = boto3.client("s3", endpoint_url=s3_env["AWS_ENDPOINT_URL"], aws_access_key_id="testing",
                          aws_secret_access_key="testing", region_name="us-east-1")
        s3.create_bucket(Bucket="howto")
        with Client(addr, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            worker_pids = set(client.run(os.getpid).values())
        assert len(worker_pids) == 2 and os.getpid() not in worker_pids

        out = "s3://howto/runs-a"
        run = ("--runner", "dask", "--dask-address", addr, "--quiet", "--set", "hands_2d.backend=precomputed")

        # usage errors first: a corpus URL, a bucket that does not exist (exit 2, before anything starts)
        r = _ok(howtransfer("convert", "s3://howto/corpus", "--out", out, *run, env=env), 2)
        assert "config.bad_corpus" in r.stderr and "must be a local folder" in r.stderr
        r = _ok(howtransfer("convert", corpus, "--out", "s3://no-such-bucket/p", *run, env=env), 2)
        assert "config.bad_out" in r.stderr

        r = _ok(howtransfer("convert", corpus, "--out", out, "--until", UNTIL, *run, env=env, timeout=900))
        for d in demos:
            assert d in r.stdout
        with Client(addr, timeout=60) as client:  # the stages ran on the workers: 2 demos x 4 stages
            computed = client.run_on_scheduler(
                lambda dask_scheduler: {name: tp.state_counts.get("memory", 0)
                                        for name, tp in dask_scheduler.task_prefixes.items()})
        assert sum(computed.values()) >= len(demos) * len(STAGES), computed

        keys = _keys(s3, "howto")
        for d in demos:
            for st in STAGES:
                assert any(k.startswith(f"runs-a/artifacts/{d}/{st}/") and k.endswith(".parquet") for k in keys), (d, st)
        runs = [k for k in keys if k.startswith("runs-a/runs/") and k.endswith(".json")]
        logs = [k for k in keys if k.startswith("runs-a/logs/") and k.endswith(".log")]
        assert len(runs) == 1  # one log per command that got as far as a run id (the bad corpus's too)
        run_id = Path(runs[0]).stem
        rec = json.loads(s3.get_object(Bucket="howto", Key=runs[0])["Body"].read())
        print(f"flow {rec['seconds']:.1f} s; stage seconds {sum(e['seconds'] for v in rec['demos'].values() for e in v.values()):.1f}")
        assert f"runs-a/logs/{run_id}.log" in logs
        assert f"log: {out}/logs/{run_id}.log" in r.stdout

        st = json.loads(_ok(howtransfer("status", out, "--json", env=env)).stdout)
        assert {d: {s: e["status"] for s, e in v.items()} for d, v in st["demos"].items()} == \
            {d: dict.fromkeys(STAGES, "computed") for d in demos}

        # unchanged corpus: planned in the CLI from S3, nothing computed, no flow
        _ok(howtransfer("convert", corpus, "--out", out, "--until", UNTIL, *run, env=env))
        st = json.loads(_ok(howtransfer("status", out, "--json", env=env)).stdout)
        assert {e["status"] for v in st["demos"].values() for e in v.values()} == {"cached"}

        _ok(howtransfer("rerun", "wrist_track", "--out", out, *run, env=env, timeout=900))
        st = json.loads(_ok(howtransfer("status", out, "--json", env=env)).stdout)
        for d in demos:
            assert {s: e["status"] for s, e in st["demos"][d].items()} == \
                {"ingest": "cached", "calibration": "cached", "hands_2d": "cached", "wrist_track": "computed"}

        ev = json.loads(_ok(howtransfer("evaluate", "hands", out, "--json", env=env)).stdout)
        assert set(ev["demos"]) == set(demos) and not ev.get("failed")
        for d in demos:
            assert 0 < ev["demos"][d]["position_rmse_mm"]["smoothed"] < 50, ev["demos"][d]

        r = _ok(howtransfer("status", out, env=env))
        assert all(d in r.stdout for d in demos)
        assert len([k for k in _keys(s3, "howto") if k.startswith("runs-a/runs/")]) == 3
    finally:
        for p in reversed(procs):
            _stop(p)
