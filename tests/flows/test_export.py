"""The product end to end (issues 12, 13): a small synthetic corpus converted through replay, then
`evaluate replay`, `export lerobot` and `export dp3` run as a user runs them (subprocesses).

Whatever the replay verifies is exported: the LeRobot dataset loads with lerobot's default
options, has one episode per verified replay episode, the replayed frame count, the feature
names, dtypes and shapes, the demos' task strings and non-black images; the DP3 store reads the
way DP3's ReplayBuffer reads it. When nothing verifies the export exits 1 and writes nothing.
A second export of unchanged inputs does nothing; a folder that is not ours is refused (exit 2).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from flows.sample_corpus import sample_corpus

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("prefect_harness")]
FAST = ["--set", "hands_2d.backend=precomputed", "--quiet"]
# loose replay checks (documented config keys): the export is under test here, not the replay's success
# rate on 320x240 demos, so most episodes that hold their object verify and the writers have work
LOOSE = [f"--set=replay.{k}={v}" for k, v in (("table_penetration_m", 0.05), ("off_path_m", 0.3), ("slip_m", 0.2),
                                              ("place_m", 0.3), ("drop_s", 5.0), ("sim_lift_m", 0.001))]


def _cli(*args: str) -> subprocess.CompletedProcess:
    from prefect.settings import get_current_settings

    env = dict(os.environ, PREFECT_API_URL=str(get_current_settings().api.url), HF_HUB_OFFLINE="1")
    return subprocess.run([sys.executable, "-m", "flows.cli", *args], env=env, capture_output=True, text=True, timeout=1800)


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    sample_corpus(root / "corpus", demos=3, seed=5150, tasks=["pick_place", "drop", "neg_wave"], size=(320, 240), workers=1)
    r = _cli("convert", str(root / "corpus"), "--out", str(root / "out"), *FAST, *LOOSE)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = _cli("evaluate", "replay", str(root / "out"), "--json")
    assert rep.returncode == 0, rep.stderr[-3000:]
    return root, json.loads(rep.stdout)


def test_evaluate_replay_reports_every_episode_with_a_verdict(converted):
    root, report = converted
    o = report["overall"]
    assert o["episodes"] == sum(len(d["episodes"]) for d in report["demos"].values()) > 0
    assert o["verified"] + sum(o["reasons"].values()) == o["episodes"]
    assert all(e["verified"] == (e["reason"] is None) for d in report["demos"].values() for e in d["episodes"])
    assert all(r.startswith("replay.") for r in o["reasons"])
    for clip in report["clips"]:  # the first verified and first failed episode of each demo
        assert clip.endswith(".mp4") and os.path.getsize(clip) > 1000


def test_the_replay_table_has_a_row_per_demo_with_its_counts(converted):
    """Without --json: one row per demo that was replayed (full id), per family and overall,
    with its episode and verified counts and a column per failure reason (the codes without
    ``replay.``), fitting 100 columns."""
    root, report = converted
    env_cols = dict(os.environ, COLUMNS="100")
    from prefect.settings import get_current_settings

    env_cols.update(PREFECT_API_URL=str(get_current_settings().api.url))
    r = subprocess.run([sys.executable, "-m", "flows.cli", "evaluate", "replay", str(root / "out"), "--no-clips"],
                       env=env_cols, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = r.stdout.splitlines()
    assert max(map(len, lines)) <= 100
    header = next(ln for ln in lines if "episodes" in ln)
    assert "verified" in header and "rate" in header
    for demo, d in report["demos"].items():
        row = next(ln for ln in lines if f" {demo} " in ln)
        cells = [c.strip() for c in row.split("│")[2:-1]]
        assert cells[:2] == [str(len(d["episodes"])), str(sum(e["verified"] for e in d["episodes"]))], row
    for reason in report["overall"]["reasons"]:
        assert reason.removeprefix("replay.") in r.stdout


def test_lerobot_export_holds_exactly_the_verified_episodes(converted):
    root, report = converted
    out, ds_dir = root / "out", root / "dataset"
    r = _cli("export", "lerobot", str(out), "--dataset", str(ds_dir), "--repo-id", "local/test", "--image-size", "128x96")
    verified = report["overall"]["verified"]
    if verified == 0:  # nothing to export is a clear message, and nothing is left behind
        assert r.returncode == 1 and "no verified episode" in r.stdout and not ds_dir.exists()
        pytest.skip(f"the replay verified none of {report['overall']['episodes']} episodes: {report['overall']['reasons']}")
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"-> {verified} verified -> dataset {verified} episodes" in r.stdout
    assert "Traceback" not in r.stderr
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/test", root=ds_dir)  # lerobot's default options (torchcodec video decoding)
    assert ds.num_episodes == verified
    assert ds.features["observation.state"]["names"][:3] == ["tcp_x", "tcp_y", "tcp_z"]
    assert ds.features["action"]["dtype"] == "float32" and tuple(ds.features["action"]["shape"]) == (8,)
    views = sorted(k for k in ds.features if k.startswith("observation.images."))
    assert views == ["observation.images.left", "observation.images.right"]
    sample = ds[ds.num_frames // 2]
    assert tuple(sample["observation.state"].shape) == (8,) and str(sample["observation.state"].dtype) == "torch.float32"
    img = sample[views[0]]
    assert tuple(img.shape) == (3, 96, 128) and float(img.std()) > 0.02  # a rendered scene, not a black frame
    tasks = {json.loads((root / "corpus" / d / "demo.json").read_text())["task"] for d in report["demos"]
             if any(e["verified"] for e in report["demos"][d]["episodes"])}
    assert set(ds.meta.tasks.index) == tasks
    again = _cli("export", "lerobot", str(out), "--dataset", str(ds_dir), "--repo-id", "local/test", "--image-size", "128x96")
    assert again.returncode == 0 and "unchanged" in again.stdout


def test_dp3_export_reads_like_dp3s_replay_buffer(converted):
    import zarr

    root, report = converted
    z = root / "dp3.zarr"
    r = _cli("export", "dp3", str(root / "out"), "--zarr", str(z))
    if report["overall"]["verified"] == 0:
        assert r.returncode == 1 and not z.exists()
        pytest.skip("the replay verified no episode")
    assert r.returncode == 0, r.stderr[-3000:]
    root_g = zarr.open(str(z), mode="r")
    ends = root_g["meta"]["episode_ends"][:]
    assert ends.dtype == np.int64 and np.all(np.diff(ends) > 0)
    for key, shape, dtype in (("point_cloud", (1024, 6), np.float32), ("state", (8,), np.float32),
                              ("action", (8,), np.float32), ("img", (84, 84, 3), np.uint8), ("depth", (84, 84), np.float32)):
        a = root_g["data"][key]
        assert a.shape == (ends[-1], *shape) and a.dtype == dtype, key
    pc = root_g["data"]["point_cloud"][0]
    assert (np.abs(pc[:, :3]).sum(axis=1) > 0).sum() > 500  # the work area is seen


def test_a_folder_that_is_not_ours_is_refused_and_left_alone(converted, tmp_path):
    root, report = converted
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    r = _cli("export", "lerobot", str(root / "out"), "--dataset", str(foreign))
    if report["overall"]["verified"] == 0:
        assert r.returncode == 1
    else:
        assert r.returncode == 2 and "export.not_our_dataset" in r.stderr, r.stderr[-2000:]
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_with_the_panda_the_dataset_also_holds_the_arms_joint_positions(converted, tmp_path):
    """`--set replay.embodiment=panda` on the cached conversion recomputes only the replay; the export
    then carries observation.joint_positions (7 named joints) beside observation.state."""
    import shutil

    root, _ = converted
    out = tmp_path / "out"
    shutil.copytree(root / "out", out)  # the module's conversion stays as the other tests read it
    # the arm's reach tolerance loosened like LOOSE's checks: this test is about the export of the joints
    r = _cli("convert", str(root / "corpus"), "--out", str(out), *FAST, *LOOSE, "--set", "replay.embodiment=panda",
             "--set", "replay.arm_pos_tol_m=0.05", "--set", "replay.arm_rot_tol_rad=0.5")
    assert r.returncode == 0, r.stderr[-3000:]
    rec = json.loads(sorted((out / "runs").glob("*.json"), key=os.path.getmtime)[-1].read_text())
    computed = {s for st in rec["demos"].values() for s, e in st.items() if e["status"] == "computed"}
    assert computed == {"replay"}, computed
    rep = json.loads(_cli("evaluate", "replay", str(out), "--json", "--no-clips").stdout)
    ds_dir = tmp_path / "dataset"
    r = _cli("export", "lerobot", str(out), "--dataset", str(ds_dir), "--repo-id", "local/panda", "--image-size", "64x48")
    if rep["overall"]["verified"] == 0:
        pytest.skip(f"the Panda replay verified none of {rep['overall']['episodes']} episodes: {rep['overall']['reasons']}")
    assert r.returncode == 0, r.stderr[-3000:]
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/panda", root=ds_dir)
    f = ds.features["observation.joint_positions"]
    assert f["dtype"] == "float32" and tuple(f["shape"]) == (7,) and f["names"] == [f"panda_joint{i}" for i in range(1, 8)]
    q = ds[ds.num_frames // 2]["observation.joint_positions"]
    assert tuple(q.shape) == (7,) and bool((q.abs() < 3.2).all())  # radians inside the Panda's joint ranges
    assert ds.meta.robot_type == "franka_panda"


def test_a_scheduled_run_with_export_keeps_the_dataset_current_as_the_corpus_grows(converted, tmp_path):
    """`howtransfer serve --export DIR` runs flows.convert.scheduled_convert on its schedule: each run
    lists the corpus anew, converts (cache hits for what is unchanged) and exports. A run over an
    unchanged corpus leaves the dataset as it is; a demo added to the corpus is in the next dataset."""
    import shutil

    import pyarrow.parquet as pq

    from flows.convert import scheduled_convert
    from schemas.config import PipelineConfig
    from storage.lerobot_writer import existing_content_key

    root, report = converted
    if report["overall"]["verified"] == 0:
        pytest.skip("the replay verified no episode")
    with_verified = sorted(d for d, v in report["demos"].items() if any(e["verified"] for e in v["episodes"]))
    corpus, out, ds = tmp_path / "corpus", tmp_path / "out", tmp_path / "dataset"
    shutil.copytree(root / "out", out)  # the artifacts are keyed by content: the copied corpus hits them
    corpus.mkdir()
    first = with_verified[0]  # the corpus starts with one demo that has verified episodes; the rest arrive later
    shutil.copytree(root / "corpus" / first, corpus / first)
    cfg = PipelineConfig.model_validate({"hands_2d": {"backend": "precomputed"},
                                         "replay": {"table_penetration_m": 0.05, "off_path_m": 0.3, "slip_m": 0.2,
                                                    "place_m": 0.3, "drop_s": 5.0, "sim_lift_m": 0.001}})
    export = {"dataset": str(ds), "repo_id": "local/sched", "image_size": [64, 48]}

    def run():
        s = scheduled_convert(str(corpus), str(out), cfg.model_dump(mode="json"), None, export)
        assert s["export"] == 0 and (ds / "meta").is_dir(), s
        lineage = pq.read_table(ds / "meta" / "howtransfer_lineage.parquet")
        return set(lineage.column("demo").to_pylist()), existing_content_key(ds)

    demos1, key1 = run()
    assert demos1 == {first}
    demos2, key2 = run()
    assert key2 == key1 and demos2 == demos1  # unchanged corpus: the dataset is left as it is
    for d in sorted(report["demos"]):
        if d != first:
            shutil.copytree(root / "corpus" / d, corpus / d)
    demos3, key3 = run()
    assert demos3 == set(with_verified)  # every demo with a verified episode, the new ones included
    assert (key3 != key1) == (len(with_verified) > 1)  # new verified episodes: a new dataset; none: left as it is


def test_export_messages_reach_the_terminal_after_a_run_sent_fd2_to_its_log(tmp_path, capfd):
    """`make demo` converts (third-party stderr goes to <out>/logs/…) and then exports in the same
    process: the export's summary line must still reach the user's terminal, not the log."""
    from flows import export as X
    from flows.output import third_party_to_log

    log = tmp_path / "logs" / "run.log"
    with third_party_to_log(log, keep=False):
        X._say("demos 2 -> dataset 3 episodes")
        os.write(2, b"third-party noise\n")
    err = capfd.readouterr().err
    assert "demos 2 -> dataset 3 episodes" in err and "third-party noise" not in err
    assert "third-party noise" in log.read_text() and "dataset 3 episodes" not in log.read_text()


def test_the_exports_counts_line_is_its_result_on_stdout(tmp_path, capfd):
    """The counts line is the export's result: stdout, as convert's summary, also while fd 2 goes
    to a run's log; a demo left out is a message on stderr."""
    from flows import export as X
    from flows.output import third_party_to_log

    with third_party_to_log(tmp_path / "logs" / "run.log", keep=False):
        X._result("2 demos -> 3 verified -> dataset 3 episodes")
        X._say("left out s0001: no verified episode")
    cap = capfd.readouterr()
    assert "dataset 3 episodes" in cap.out and "dataset 3 episodes" not in cap.err
    assert "left out s0001" in cap.err and "left out" not in cap.out
