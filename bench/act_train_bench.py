"""ACT trained on the exported synthetic corpus for a fixed number of CPU steps (issue 13).

The first evidence that the exported data carries a learnable signal: lerobot's own
``lerobot-train`` trains a small ACT on a LeRobot export of the pipeline's verified episodes,
the per-step training loss is saved as a PNG, and the checkpoint lerobot saves is loaded back to
predict action chunks on held-out episodes, scored against two baselines that use no images:

- ``mean``: the mean action of the training episodes, for every frame;
- ``hold``: the current state as the action (the TCP pose held, the gripper command = the
  current opening) — strong for the first step of a chunk, weaker further out.

Usage (the dataset is an existing export, or built: ``howtransfer demo --out OUT`` then
``howtransfer export lerobot OUT --dataset WORK/dataset_WxH --image-size WxH``)::

    .venv/bin/python bench/act_train_bench.py                      # demo corpus, <= 30 min on 1 thread
    .venv/bin/python bench/act_train_bench.py --dataset DIR --steps 200
    .venv/bin/python bench/act_train_bench.py --out /data/out      # export a converted corpus

Chosen defaults (small enough for real progress in <= 30 min on one CPU thread):

- images 96x72 (exported at that size): ResNet-18 is the only backbone ACT takes and it sets the
  step cost (measured here under a load of 5-7: 256x192 6.3 s/step, 96x72 1.3, 64x48 0.9, where
  the rest of the step starts to dominate); the 3x4 feature map is 12 tokens a view;
- ``dim_model`` 256, 8 heads, feed-forward 1024, 2 encoder / 1 decoder / 2 VAE-encoder layers
  (lerobot's defaults 512 / 3200 / 4 / 1 / 4 are sized for a GPU and 100k steps);
- chunk 30 actions = 1 s at the export's 30 fps (ACT's default 100 at 50 Hz is 2 s);
- batch 8 (ACT's default), lr 1e-4 for the transformer and the backbone (from scratch: no
  pretrained ResNet offline; lerobot's 1e-5 presumes one), one data-loading process.

Held-out split: every ``--holdout-every``-th episode (index % n == n - 1) is left out of training
(``--dataset.episodes``); the normalisation statistics lerobot reads are those of the whole export.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
REPO_ID = "local/act_bench"
STEP_RE = re.compile(r"step:\S+ .*?loss:([-+0-9.eE]+|nan|inf).*?updt_s:([0-9.]+).*?data_s:([0-9.]+)")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--dataset", type=Path, help="an existing LeRobot export (used as is, at its image size)")
    src.add_argument("--out", type=Path, help="a converted output folder to export (default: WORK/demo, "
                                              "made with `howtransfer demo` when it has no run)")
    p.add_argument("--work", type=Path, default=Path("/tmp/act_bench"), help="scratch folder (default /tmp/act_bench)")
    p.add_argument("--png", type=Path, help="loss curve (default WORK/loss.png)")
    p.add_argument("--image-size", default="96x72", help="WxH of the export built here (default 96x72)")
    p.add_argument("--steps", type=int, default=1200)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--chunk-size", type=int, default=30)
    p.add_argument("--dim-model", type=int, default=256)
    p.add_argument("--dim-feedforward", type=int, default=1024)
    p.add_argument("--n-heads", type=int, default=8)
    p.add_argument("--encoder-layers", type=int, default=2)
    p.add_argument("--vae-encoder-layers", type=int, default=2)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--holdout-every", type=int, default=4, help="hold out episodes with index %% N == N-1")
    p.add_argument("--threads", type=int, default=1, help="torch threads (training and evaluation)")
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--eval-only", action="store_true", help="skip training: evaluate WORK/train's last checkpoint")
    return p.parse_args(argv)


def say(msg: str) -> None:
    print(msg, flush=True)


def run_cli(args: list[str], log: Path) -> None:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    env.setdefault("PYOPENGL_PLATFORM", env["MUJOCO_GL"])
    with open(log, "a") as f:
        r = subprocess.run([str(BIN / "howtransfer"), *args], stdout=f, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    if r.returncode not in (0, 1):  # 1: some demo failed (make demo accepts it)
        raise SystemExit(f"howtransfer {' '.join(args)} exited {r.returncode}; see {log}")


def build_dataset(a) -> Path:
    out = a.out or a.work / "demo"
    log = a.work / "build.log"
    if not (out / "runs").is_dir() or not any((out / "runs").glob("*.json")):
        say(f"converting the default corpus: howtransfer demo --out {out} (log {log})")
        run_cli(["demo", "--out", str(out), "--quiet"], log)
    ds = a.work / f"dataset_{a.image_size}"
    say(f"exporting: howtransfer export lerobot {out} --dataset {ds} --repo-id {REPO_ID} --image-size {a.image_size}")
    run_cli(["export", "lerobot", str(out), "--dataset", str(ds), "--repo-id", REPO_ID, "--image-size", a.image_size], log)
    if not (ds / "meta" / "info.json").is_file():
        raise SystemExit(f"no dataset at {ds} (no verified episode?); see {log}")
    return ds


def episode_split(ds: Path, every: int) -> tuple[list[int], list[int], dict]:
    info = json.loads((ds / "meta" / "info.json").read_text())
    n = info["total_episodes"]
    held = [i for i in range(n) if every > 0 and i % every == every - 1]
    train = [i for i in range(n) if i not in held]
    if not held or not train:
        raise SystemExit(f"{n} episodes: cannot hold out every {every}th and still train")
    return train, held, info


def train(a, ds: Path, train_eps: list[int], out_dir: Path, log: Path) -> list[tuple[float, float, float, float]]:
    """lerobot-train; returns per step (wall time since start [s], loss, update s, data s)."""
    if out_dir.exists():
        shutil.rmtree(out_dir)
    cmd = [str(BIN / "lerobot-train"), "--policy.type=act", "--policy.pretrained_backbone_weights=null",
           "--policy.device=cpu", "--policy.push_to_hub=false",
           f"--policy.chunk_size={a.chunk_size}", f"--policy.n_action_steps={a.chunk_size}",
           f"--policy.dim_model={a.dim_model}", f"--policy.dim_feedforward={a.dim_feedforward}",
           f"--policy.n_heads={a.n_heads}", f"--policy.n_encoder_layers={a.encoder_layers}",
           "--policy.n_decoder_layers=1", f"--policy.n_vae_encoder_layers={a.vae_encoder_layers}",
           f"--policy.optimizer_lr={a.lr}", f"--policy.optimizer_lr_backbone={a.lr}",
           f"--dataset.repo_id={REPO_ID}", f"--dataset.root={ds}",
           "--dataset.episodes=[" + ",".join(map(str, train_eps)) + "]",
           f"--output_dir={out_dir}", f"--steps={a.steps}", f"--batch_size={a.batch_size}", "--num_workers=0",
           "--log_freq=1", "--eval_freq=0", f"--save_freq={a.steps}", "--save_checkpoint=true",
           "--wandb.enable=false", f"--seed={a.seed}"]
    threads = str(a.threads)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "HF_HOME": str(a.work / "hf"),
           "HF_LEROBOT_HOME": str(a.work / "lerobot"), "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads,
           "TQDM_DISABLE": "1", "PYTHONUNBUFFERED": "1"}
    say("training: " + " ".join(cmd))
    steps = []
    t0 = time.monotonic()
    with open(log, "w") as f:
        f.write(" ".join(cmd) + "\n")
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True, bufsize=1)
        for line in p.stdout:
            f.write(line)
            m = STEP_RE.search(line)
            if m:
                steps.append((time.monotonic() - t0, float(m.group(1)), float(m.group(2)), float(m.group(3))))
                if len(steps) % max(1, a.steps // 10) == 0:
                    say(f"  step {len(steps)}/{a.steps}  loss {steps[-1][1]:.3f}  {steps[-1][0]:.0f} s")
        rc = p.wait()
    if rc != 0 or len(steps) != a.steps:
        raise SystemExit(f"lerobot-train exited {rc} after {len(steps)} logged steps; see {log}")
    return steps


def plot(steps, png: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    loss = np.array([s[1] for s in steps])
    x = np.arange(1, len(loss) + 1)
    w = max(1, len(loss) // 50)
    smooth = np.convolve(loss, np.ones(w) / w, mode="valid")
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(x, loss, lw=0.5, alpha=0.35, label="loss per step (L1 + 10 KL)")
    ax.plot(x[w - 1:], smooth, lw=1.8, label=f"moving mean ({w} steps)")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("training loss")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def evaluate(ds: Path, ckpt: Path, train_eps: list[int], held: list[int], info: dict, threads: int,
             train_stride: int = 5) -> dict:
    """L1 of the policy's action chunks vs the mean-action and hold-state baselines, per episode set."""
    import torch

    torch.set_num_threads(threads)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    policy = ACTPolicy.from_pretrained(ckpt)
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(ckpt))
    chunk = policy.config.chunk_size
    fps = info["fps"]
    names = info["features"]["action"]["names"]
    delta = {"action": [i / fps for i in range(chunk)]}

    full = LeRobotDataset(REPO_ID, root=ds, episodes=train_eps)
    acts = np.asarray(full.hf_dataset["action"], np.float64)
    mean_action, std_action = acts.mean(0), acts.std(0) + 1e-8

    def score(episodes: list[int], stride: int) -> dict:
        d = LeRobotDataset(REPO_ID, root=ds, episodes=episodes, delta_timestamps=delta)
        idx = list(range(0, len(d), stride))
        loader = torch.utils.data.DataLoader(torch.utils.data.Subset(d, idx), batch_size=16, num_workers=0)
        errs = {"policy": [], "mean": [], "hold": []}
        pads, eps = [], []
        with torch.inference_mode():
            for batch in loader:
                gt = batch["action"].double().numpy()  # (B, C, A), before the preprocessor normalises it
                pad = batch["action_is_pad"].numpy()
                state = batch["observation.state"].double().numpy()
                obs = {k: v for k, v in batch.items() if not k.startswith("action")}
                pred = post(policy.predict_action_chunk(pre(obs))).double().cpu().numpy()
                errs["policy"].append(np.abs(pred - gt))
                errs["mean"].append(np.abs(mean_action[None, None] - gt))
                errs["hold"].append(np.abs(state[:, None, :] - gt))
                pads.append(pad)
                eps.append(batch["episode_index"].numpy())
        pad, ep = np.concatenate(pads), np.concatenate(eps)
        valid = ~pad
        res = {"frames": len(idx), "episodes": episodes}
        groups = {"pos_mm": ([0, 1, 2], 1000.0), "quat": ([3, 4, 5, 6], 1.0), "grip_mm": ([7], 1000.0)}
        for name, e in errs.items():
            e = np.concatenate(e)  # (N, C, A)
            r = {}
            for g, (dims, scale) in groups.items():
                r[g + "_first"] = float(e[:, 0, dims].mean() * scale)
                r[g + "_chunk"] = float(e[..., dims].mean(-1)[valid].mean() * scale)
            en = e / std_action
            r["norm_first"] = float(en[:, 0].mean())
            r["norm_chunk"] = float(en.mean(-1)[valid].mean())
            pos = e[..., :3].mean(-1) * 1000.0
            r["pos_mm_chunk_per_episode"] = {int(k): float(pos[ep == k][valid[ep == k]].mean()) for k in np.unique(ep)}
            res[name] = r
        return res

    assert names[:3] == ["target_x", "target_y", "target_z"] and len(names) == 8, names
    return {"held_out": score(held, 1), "train": score(train_eps, train_stride)}


def main(argv=None) -> int:
    a = parse_args(argv)
    a.work.mkdir(parents=True, exist_ok=True)
    png = a.png or a.work / "loss.png"
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    t_all = time.monotonic()
    ds = a.dataset.resolve() if a.dataset else build_dataset(a)
    t_build = time.monotonic() - t_all
    train_eps, held, info = episode_split(ds, a.holdout_every)
    lengths = _episode_lengths(ds)
    say(f"dataset {ds}: {info['total_episodes']} episodes, {info['total_frames']} frames at {info['fps']} fps; "
        f"train episodes {train_eps} ({sum(lengths[i] for i in train_eps)} frames), "
        f"held out {held} ({sum(lengths[i] for i in held)} frames)")
    out_dir = a.work / "train"
    ckpt = out_dir / "checkpoints" / "last" / "pretrained_model"
    if a.eval_only:
        ev = evaluate(ds, ckpt, train_eps, held, info, a.threads)
        report_eval(ev)
        return 0
    steps = train(a, ds, train_eps, out_dir, a.work / "train.log")
    wall = steps[-1][0]
    loss = np.array([s[1] for s in steps])
    k = max(1, len(loss) // 10)
    per_step = np.array([s[2] + s[3] for s in steps])
    img = info["features"][next(f for f in info["features"] if f.startswith("observation.images."))]["shape"]
    title = (f"ACT, {a.steps} CPU steps ({a.threads} thread), batch {a.batch_size}, chunk {a.chunk_size}, "
             f"d={a.dim_model}, {img[1]}x{img[0]} x {sum(f.startswith('observation.images.') for f in info['features'])} views, "
             f"{len(train_eps)} train episodes")
    plot(steps, png, title)
    t_eval = time.monotonic()
    ev = evaluate(ds, ckpt, train_eps, held, info, a.threads)
    t_eval = time.monotonic() - t_eval

    say("")
    say(f"loss curve: {png}")
    say(f"steps {a.steps}, training wall time {wall:.0f} s (lerobot-train start to last step), "
        f"{(steps[-1][0] - steps[0][0]) / max(1, len(steps) - 1):.3f} s/step "
        f"(update {np.median([s[2] for s in steps]):.3f} + data {np.median([s[3] for s in steps]):.3f} s median)")
    say(f"loss: start {loss[:k].mean():.3f} (mean of first {k} steps), end {loss[-k:].mean():.3f} "
        f"(last {k}); min {loss.min():.3f}")
    report_eval(ev)
    summary = {"dataset": str(ds), "png": str(png), "steps": a.steps, "wall_s": wall,
               "s_per_step": (steps[-1][0] - steps[0][0]) / max(1, len(steps) - 1), "median_step_s": float(np.median(per_step)),
               "loss_start": float(loss[:k].mean()), "loss_end": float(loss[-k:].mean()), "eval": ev,
               "build_s": t_build, "eval_s": t_eval, "total_s": time.monotonic() - t_all, "args": {k2: str(v) for k2, v in vars(a).items()}}
    (a.work / "summary.json").write_text(json.dumps(summary, indent=1))
    say(f"dataset build {t_build:.0f} s, evaluation {t_eval:.0f} s, total {summary['total_s']:.0f} s; "
        f"figures in {a.work / 'summary.json'}, training log {a.work / 'train.log'}")
    bad = not all(math.isfinite(x) for x in loss)
    return 1 if bad else 0


def report_eval(ev: dict) -> None:
    for split, r in ev.items():
        say(f"{split}: {r['frames']} frames of episodes {r['episodes']}; L1 (first action of the chunk / whole chunk)")
        say(f"  {'':8} {'pos mm':>15} {'quat':>15} {'gripper mm':>15} {'normalised':>15}   pos mm chunk per episode")
        for name in ("policy", "mean", "hold"):
            m = r[name]
            per = "  ".join(f"{k}: {v:.1f}" for k, v in m["pos_mm_chunk_per_episode"].items()) if split == "held_out" else ""
            say(f"  {name:8} " + " ".join(f"{m[g + '_first']:7.3f}/{m[g + '_chunk']:7.3f}"
                                          for g in ("pos_mm", "quat", "grip_mm", "norm")) + "   " + per)


def _episode_lengths(ds: Path) -> dict[int, int]:
    import pyarrow.parquet as pq

    out = {}
    for f in sorted((ds / "meta" / "episodes").rglob("*.parquet")):
        t = pq.read_table(str(f), columns=["episode_index", "length"])
        out.update(zip(t.column("episode_index").to_pylist(), t.column("length").to_pylist()))
    return out


if __name__ == "__main__":
    sys.exit(main())
