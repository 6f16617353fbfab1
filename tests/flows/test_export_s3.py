"""Export from an artifact store on S3 (issue 15 item 8, issue 13): ``convert --out s3://…`` then
``export lerobot s3://…`` and ``export dp3 s3://…``, as a user runs them (subprocesses), against
moto's S3 server on 127.0.0.1 started by the test (credentials and endpoint through the standard
``AWS_*`` variables).

The export reads only the store: the corpus folder is moved away before exporting, as on a
machine that has the bucket but not the recordings. The LeRobot dataset loads with lerobot and
holds one episode per episode the replay verified (``evaluate replay --json`` read from the same
bucket); the DP3 store opens with zarr. A successful export prints only our lines (FFmpeg's
encoder statistics go to the export's log), and an unchanged export does nothing."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_runner import harness_env, howtransfer

from flows.sample_corpus import sample_corpus

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("prefect_harness")]
BIN = Path(sys.executable).parent
FAST = ["--set", "hands_2d.backend=precomputed", "--quiet"]
# loose replay checks, as in tests/flows/test_export.py: the export is under test, not the replay's success rate
LOOSE = [f"--set=replay.{k}={v}" for k, v in (("table_penetration_m", 0.05), ("off_path_m", 0.3), ("slip_m", 0.2),
                                              ("place_m", 0.3), ("drop_s", 5.0), ("sim_lift_m", 0.001))]


def _ours(line: str) -> bool:
    """A line the export itself prints: a demo left out, the counts line, where its log is."""
    return line.startswith(("left out ", "log: ")) or " verified -> " in line


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ok(r: subprocess.CompletedProcess, code: int = 0) -> subprocess.CompletedProcess:
    assert r.returncode == code, f"exit {r.returncode}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def s3_run(tmp_path_factory):
    """A 3-demo corpus converted through replay into s3://howto/store on a moto server; yields
    (root, env, report of `evaluate replay`), the corpus already moved away."""
    root = tmp_path_factory.mktemp("export_s3")
    port = _free_port()
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("AWS_")}, **harness_env(),
           "AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1",
           "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}", "HF_HUB_OFFLINE": "1"}
    log = (root / "s3.log").open("w")
    server = subprocess.Popen([str(BIN / "moto_server"), "-H", "127.0.0.1", "-p", str(port)], env=env,
                              stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        t0 = time.monotonic()
        while socket.socket().connect_ex(("127.0.0.1", port)) != 0:
            assert server.poll() is None and time.monotonic() - t0 < 60, (root / "s3.log").read_text()[-2000:]
            time.sleep(0.3)
        import boto3

        boto3.client("s3", endpoint_url=env["AWS_ENDPOINT_URL"], aws_access_key_id="testing",
                     aws_secret_access_key="testing", region_name="us-east-1").create_bucket(Bucket="howto")
        corpus = root / "corpus"
        sample_corpus(corpus, demos=3, seed=5150, tasks=["pick_place", "drop", "neg_wave"], size=(320, 240), workers=1)
        _ok(howtransfer("convert", corpus, "--out", "s3://howto/store", *FAST, *LOOSE, env=env, timeout=1800))
        report = json.loads(_ok(howtransfer("evaluate", "replay", "s3://howto/store", "--json", "--no-clips",
                                            env=env, timeout=900)).stdout)
        corpus.rename(root / "corpus-elsewhere")  # the export must not need the recordings
        yield root, env, report
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(30)
        log.close()


def test_lerobot_export_from_an_s3_store_loads_with_lerobot(s3_run):
    root, env, report = s3_run
    ds_dir, verified = root / "dataset", report["overall"]["verified"]
    args = ("export", "lerobot", "s3://howto/store", "--dataset", ds_dir, "--repo-id", "local/s3", "--image-size", "128x96")
    r = howtransfer(*args, env=env, timeout=1800)
    if verified == 0:
        _ok(r, 1)
        assert "no verified episode" in r.stdout and not ds_dir.exists()
        pytest.skip(f"the replay verified none of {report['overall']['episodes']} episodes: {report['overall']['reasons']}")
    _ok(r)
    assert f"-> {verified} verified -> dataset {verified} episodes" in r.stdout
    noise = [ln for ln in r.stderr.splitlines() if ln.strip() and not _ours(ln)]
    assert not noise, noise[:5]  # FFmpeg's encoder lines went to the log named on the last line
    log = Path(r.stderr.strip().splitlines()[-1].removeprefix("log: "))
    assert log.is_file() and "libx264" in log.read_text()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/s3", root=ds_dir)
    assert ds.num_episodes == verified
    sample = ds[ds.num_frames // 2]
    assert tuple(sample["observation.state"].shape) == (8,)
    assert tuple(sample["observation.images.left"].shape) == (3, 96, 128)
    assert float(sample["observation.images.left"].std()) > 0.02  # rendered, not black
    again = _ok(howtransfer(*args, env=env, timeout=600))
    assert "unchanged" in again.stdout


def test_dp3_export_from_an_s3_store_opens_with_zarr(s3_run):
    import zarr

    root, env, report = s3_run
    z = root / "dp3.zarr"
    r = howtransfer("export", "dp3", "s3://howto/store", "--zarr", z, env=env, timeout=1800)
    if report["overall"]["verified"] == 0:
        _ok(r, 1)
        pytest.skip("the replay verified no episode")
    _ok(r)
    ends = zarr.open(str(z), mode="r")["meta"]["episode_ends"][:]
    assert ends.dtype == np.int64 and len(ends) >= 1 and np.all(np.diff(ends) > 0)
    assert zarr.open(str(z), mode="r")["data"]["point_cloud"].shape == (ends[-1], 1024, 6)
