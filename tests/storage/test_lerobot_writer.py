"""LeRobotExport: write -> load with lerobot's defaults, lineage, idempotency, crash safety, refusal."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from storage.lerobot_writer import (
    LINEAGE_PATH,
    MARKER_PATH,
    EpisodeFrames,
    ExportError,
    LeRobotExport,
    existing_content_key,
)

W, H, T, FPS = 64, 48, 30, 10
VIEWS = ["left", "right"]
STATE = [f"tcp_{a}" for a in ("x", "y", "z", "qx", "qy", "qz", "qw")] + ["opening"]
ACTION = [f"a{i}" for i in range(7)]
EXTRA = {"observation.environment_state": ["obj_x", "obj_y", "obj_z"]}
REPO = "howtransfer/test"


def images(seed: int, n: int = T) -> np.ndarray:
    """(n, H, W, 3) uint8: colour gradients plus a bright square moving across (not black, codec-friendly)."""
    yy, xx = np.mgrid[0:H, 0:W]
    out = np.empty((n, H, W, 3), np.uint8)
    for t in range(n):
        out[t, ..., 0] = 30 + xx * 3
        out[t, ..., 1] = 30 + yy * 4 + t
        out[t, ..., 2] = 40 + 20 * (seed % 8)
        x0 = (2 * t + 7 * seed) % (W - 12)
        out[t, 10:22, x0:x0 + 12] = (240, 240, 40)
    return out


def episode(i: int, n: int = T, **kw) -> EpisodeFrames:
    rng = np.random.default_rng(i)
    args = dict(state=rng.normal(size=(n, len(STATE))).astype(np.float32),
                action=rng.normal(size=(n, len(ACTION))),  # float64: the writer converts
                images={v: images(i + 3 * k, n) for k, v in enumerate(VIEWS)},
                task=f"pick the cube {i % 2}",
                lineage={"demo": f"demo_{i}", "segment": i, "score": 0.25 * i, "verified": True,
                         "upstream": {"replay": "abc", "n": i}},
                extra_state={"observation.environment_state": rng.normal(size=(n, 3))})
    args.update(kw)
    return EpisodeFrames(**args)


def export(path: Path, key: str, n_episodes: int = 2, **kw) -> Path:
    with LeRobotExport(path, REPO, FPS, STATE, ACTION, VIEWS, (W, H), EXTRA, content_key=key, **kw) as ex:
        for i in range(n_episodes):
            ex.add_episode(episode(i))
    return path


def tmp_folders(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(".tmp-"))


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> Path:
    return export(tmp_path_factory.mktemp("lerobot") / "ds", "key-1")


@pytest.fixture(scope="module")
def loaded(written):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(REPO, root=written)  # lerobot's default options: torchcodec decodes


def test_loads_with_lerobot_defaults(written, loaded):
    ds = loaded
    assert ds.video_backend == "torchcodec", "torchcodec is lerobot's default here (make sysdeps installs FFmpeg)"
    assert ds.num_episodes == 2 and ds.num_frames == 2 * T and len(ds) == 2 * T
    assert ds.fps == FPS
    feats = ds.meta.features
    assert feats["observation.state"]["names"] == STATE and feats["action"]["names"] == ACTION
    assert feats["observation.environment_state"]["names"] == EXTRA["observation.environment_state"]
    assert ds.meta.video_keys == [f"observation.images.{v}" for v in VIEWS]
    item = ds[T + 5]
    assert item["observation.state"].shape == (len(STATE),) and str(item["observation.state"].dtype) == "torch.float32"
    assert item["action"].shape == (len(ACTION),) and str(item["action"].dtype) == "torch.float32"
    assert item["observation.environment_state"].shape == (3,)
    assert item["episode_index"].item() == 1 and item["frame_index"].item() == 5
    assert item["task"] == "pick the cube 1" and ds[0]["task"] == "pick the cube 0"
    np.testing.assert_allclose(item["observation.state"].numpy(), episode(1).state[5])
    np.testing.assert_allclose(item["action"].numpy(), episode(1).action[5])
    for k, v in enumerate(VIEWS):
        img = item[f"observation.images.{v}"]
        assert tuple(img.shape) == (3, H, W) and str(img.dtype) == "torch.float32"
        decoded = img.numpy().transpose(1, 2, 0) * 255.0
        expected = images(1 + 3 * k)[5].astype(np.float64)
        assert decoded.mean() > 40  # not black
        err = np.abs(decoded - expected).mean()
        assert err < 6.0, f"decoded frame differs from the written one by {err:.1f} levels (beyond codec loss)"
        assert np.abs(decoded - images(1 + 3 * k)[15]).mean() > 2 * err  # and it is that frame, not another


def test_marker_lineage_and_image_stats(written):
    assert existing_content_key(written) == "key-1"
    marker = json.loads((written / MARKER_PATH).read_text())
    assert marker["episodes"] == 2 and marker["frames"] == 2 * T and marker["fps"] == FPS
    rows = pq.read_table(written / LINEAGE_PATH).to_pylist()
    assert rows == [{"episode_index": i, "demo": f"demo_{i}", "segment": i, "score": 0.25 * i, "verified": True,
                     "upstream": json.dumps({"n": i, "replay": "abc"}, separators=(",", ":"))} for i in range(2)]
    # lerobot 0.4.4 writes std 0 for uint8 images; the writer puts the real per-channel std in stats.json
    stats = json.loads((written / "meta" / "stats.json").read_text())
    for k, v in enumerate(VIEWS):
        px = np.concatenate([images(i + 3 * k) for i in range(2)]).reshape(-1, 3) / 255.0
        std = np.array(stats[f"observation.images.{v}"]["std"]).ravel()
        np.testing.assert_allclose(std, px.std(0), rtol=1e-6)
        mean = np.array(stats[f"observation.images.{v}"]["mean"]).ravel()
        np.testing.assert_allclose(mean, px.mean(0), atol=1e-3)


def test_image_stats_subsampling_is_scoped_to_the_export():
    from lerobot.datasets import compute_stats

    from storage.lerobot_writer import subsampled_image_stats

    original = compute_stats.auto_downsample_height_width
    shape = lambda h, w: compute_stats.auto_downsample_height_width(np.zeros((3, h, w), np.uint8)).shape  # noqa: E731
    with subsampled_image_stats(True):
        with subsampled_image_stats(True):  # re-entrant
            assert shape(192, 256) == (3, 96, 128)
        assert shape(192, 256) == (3, 96, 128)
        assert shape(480, 640) == (3, 120, 160) and shape(48, 64) == (3, 48, 64)  # lerobot's own rule
    assert compute_stats.auto_downsample_height_width is original and shape(192, 256) == (3, 192, 256)


def test_idempotent_replace_and_killed_export(tmp_path):
    ds = export(tmp_path / "ds", "key-a")
    assert existing_content_key(ds) == "key-a"
    # same content key: the caller skips; a new key replaces the dataset in place
    export(ds, "key-b", n_episodes=3)
    assert existing_content_key(ds) == "key-b"
    assert json.loads((ds / "meta" / "info.json").read_text())["total_episodes"] == 3
    assert tmp_folders(tmp_path) == []
    # an exception inside the context after two episodes: the previous dataset stays, no temp folder
    with pytest.raises(RuntimeError, match="killed"):
        with LeRobotExport(ds, REPO, FPS, STATE, ACTION, VIEWS, (W, H), EXTRA, content_key="key-c") as ex:
            ex.add_episode(episode(0))
            ex.add_episode(episode(1))
            assert len(tmp_folders(tmp_path)) == 1
            raise RuntimeError("killed")
    assert existing_content_key(ds) == "key-b" and tmp_folders(tmp_path) == []
    assert json.loads((ds / "meta" / "info.json").read_text())["total_episodes"] == 3


def dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_leftovers_of_a_killed_run_are_cleaned_and_an_aside_dataset_restored(tmp_path):
    ds = export(tmp_path / "ds", "key-a")
    pid = dead_pid()
    stale = tmp_path / f".tmp-ds-new-{pid}-0123abcd"
    (stale / "data").mkdir(parents=True)
    other = tmp_path / ".tmp-other-new-1-0123abcd"  # another dataset's: not ours to touch
    other.mkdir()
    # killed between "rename the old aside" and "rename the new in": the dataset sits aside
    aside = tmp_path / f".tmp-ds-old-{pid}-89abcdef"
    os.rename(ds, aside)
    assert existing_content_key(ds) is None
    export(ds, "key-b")
    assert existing_content_key(ds) == "key-b"
    assert tmp_folders(tmp_path) == [other.name]


def test_refuses_a_folder_we_did_not_write(tmp_path, written):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("precious")
    with pytest.raises(ExportError, match="not a dataset written by howtransfer") as exc:
        export(foreign, "k")
    assert exc.value.code == "export.not_our_dataset"
    assert (foreign / "notes.txt").read_text() == "precious" and tmp_folders(tmp_path) == []
    # a lerobot dataset without our marker is foreign too
    import shutil

    theirs = tmp_path / "theirs"
    shutil.copytree(written, theirs)
    (theirs / MARKER_PATH).unlink()
    with pytest.raises(ExportError) as exc:
        export(theirs, "k")
    assert exc.value.code == "export.not_our_dataset" and (theirs / "meta" / "info.json").is_file()
    assert existing_content_key(theirs) is None and existing_content_key(tmp_path / "absent") is None


def test_no_episodes_leaves_nothing(tmp_path):
    with pytest.raises(ExportError) as exc:
        export(tmp_path / "ds", "k", n_episodes=0)
    assert exc.value.code == "export.no_episodes"
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_bad_episode_reports_every_problem(tmp_path):
    bad = episode(0, state=np.zeros((T, 3), np.float32), images={"left": images(0)[:, :, :10]}, task="")
    with LeRobotExport(tmp_path / "ds", REPO, FPS, STATE, ACTION, VIEWS, (W, H), EXTRA, content_key="k") as ex:
        with pytest.raises(ExportError) as exc:
            ex.add_episode(bad)
        ex.abort()
    assert exc.value.code == "export.bad_episode"
    for part in ("state: expected float (30, 8)", "image views ['left'] != ['left', 'right']",
                 "images['left']: expected uint8 (30, 48, 64, 3)", "task must be"):
        assert part in str(exc.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_bad_spec(tmp_path):
    with pytest.raises(ExportError, match="fps 29.97") as exc:
        LeRobotExport(tmp_path / "ds", REPO, 29.97, STATE, ACTION, ["a/b"], (W, H), {"state2": ["x"]},
                      content_key="k")
    assert exc.value.code == "export.bad_spec"
    assert "image_views" in str(exc.value) and "extra_state 'state2'" in str(exc.value)


KILL_SCRIPT = """
import importlib.util, sys
sys.path.insert(0, {repo!r})
spec = importlib.util.spec_from_file_location("writer_test", {test_file!r})
t = importlib.util.module_from_spec(spec)
spec.loader.exec_module(t)
with t.LeRobotExport({path!r}, t.REPO, t.FPS, t.STATE, t.ACTION, t.VIEWS, (t.W, t.H), t.EXTRA, content_key="new") as ex:
    ex.add_episode(t.episode(0))
    print("one episode written", flush=True)
    sys.stdin.readline()  # the test kills us here
"""


@pytest.mark.slow
def test_sigkill_mid_export_keeps_the_previous_dataset(tmp_path, repo_root):
    ds = export(tmp_path / "ds", "old")
    code = KILL_SCRIPT.format(repo=str(repo_root), test_file=__file__, path=str(ds))
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True)
    try:
        assert p.stdout.readline().strip() == "one episode written"
    finally:
        p.kill()
        p.wait()
    assert existing_content_key(ds) == "old" and len(tmp_folders(tmp_path)) == 1
    export(ds, "next")
    assert existing_content_key(ds) == "next" and tmp_folders(tmp_path) == []


TRAIN_POLICIES = {
    "act": ["--policy.type=act", "--policy.pretrained_backbone_weights=null"],  # else it downloads ResNet weights
    "diffusion": ["--policy.type=diffusion"],
}


@pytest.mark.slow
@pytest.mark.parametrize("policy", sorted(TRAIN_POLICIES))
def test_lerobot_train_runs_on_the_export(tmp_path, policy):
    """lerobot-train (ACT, Diffusion Policy) trains 3 CPU steps offline on an exported dataset."""
    import math
    import re

    ds = export(tmp_path / "ds", "k")
    cmd = [str(Path(sys.executable).parent / "lerobot-train"), *TRAIN_POLICIES[policy],
           "--policy.device=cpu", "--policy.push_to_hub=false", f"--dataset.repo_id={REPO}", f"--dataset.root={ds}",
           f"--output_dir={tmp_path / 'train'}", "--steps=3", "--batch_size=2", "--num_workers=0", "--log_freq=1",
           "--eval_freq=0", "--save_checkpoint=false", "--wandb.enable=false"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf"),
           "HF_LEROBOT_HOME": str(tmp_path / "lerobot")}
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    log = res.stdout + res.stderr
    assert res.returncode == 0, log[-3000:]
    assert "'video_backend': 'torchcodec'" in log  # lerobot's default decoder, no --dataset.video_backend
    losses = [float(x) for x in re.findall(r"step:\d+ .*?loss:([-+0-9.eE]+|nan|inf)", log)]
    assert len(losses) == 3 and all(math.isfinite(x) for x in losses), losses
