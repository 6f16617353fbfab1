"""Trajectory figures (issue 11) on a synthetic corpus with ground truth: how close the onset TCP
of the propagated (base) and the contact-refined trajectory is to the manipulated object, and
what the trajectories + episodes stages cost.

    .venv/bin/python bench/traj_bench.py [--corpus /tmp/contact_bench/corpus] [--out /tmp/traj_bench]
                                         [--demos 44 --seed 9100] [--backend keypoints|template]

The corpus is generated when absent (the contact benchmark's seed-9100 corpus by default; no
test uses that seed), converted with the precomputed detections up to ``episodes``. Per contact
segment that overlaps a ground-truth contact, mode 0 at the onset frame s, against the true
object at s (its primitives regenerated from the annotations' generator seed and index):

- along / across: distance from the TCP to the object's centre along the closing axis (+y of
  the TCP) and across it [cm];
- between: the TCP lies between the object's two sides along the closing axis (the object's
  extent projected on the axis contains the TCP) — the issue's figure;
- on the line: stricter, the closing line through the TCP (points within 1 cm of it, a finger
  pad's half width) meets the object on both sides of the TCP: the jaws would touch it.

Speed: both stages recomputed in this process, one demo at a time (one core), seconds per
second of video, with and without the QA picture.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

PAD_HALF_WIDTH_M = 0.01  # the jaws touch what lies within a pad's half width of the closing line


def object_points(obj, T_world_object: np.ndarray, n: int = 6000, seed: int = 0) -> np.ndarray:
    """(n, 3) points filling the object's primitives, world [m]."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    pts = []
    for pr in obj.prims:
        m = n // len(obj.prims)
        if pr.type == "box":
            p = rng.uniform(-1, 1, (m, 3)) * np.asarray(pr.size)
        elif pr.type == "sphere":
            d = rng.normal(size=(m, 3))
            p = d / np.linalg.norm(d, axis=1, keepdims=True) * pr.size[0] * rng.uniform(0, 1, (m, 1)) ** (1 / 3)
        else:  # cylinder / capsule (radius, half-height) about z
            r, hh = pr.size
            a = rng.uniform(0, 2 * np.pi, m)
            rr = r * np.sqrt(rng.uniform(0, 1, m))
            p = np.c_[rr * np.cos(a), rr * np.sin(a), rng.uniform(-hh, hh, m)]
        R = Rotation.from_quat(pr.quat_xyzw).as_matrix()
        pts.append(p @ R.T + np.asarray(pr.pos))
    P = np.concatenate(pts)
    return P @ T_world_object[:3, :3].T + T_world_object[:3, 3]


def tcp_vs_object(p: np.ndarray, q: np.ndarray, P: np.ndarray, centre: np.ndarray) -> tuple[float, float, bool, bool]:
    """(along [m], across [m], between, on the line) of a TCP pose (p, q xyzw) against object points P."""
    from howtransfer.geometry.so3 import quat_to_matrix

    y = quat_to_matrix(q)[:, 1]
    d = centre - p
    along = abs(float(d @ y))
    across = float(np.linalg.norm(d - (d @ y) * y))
    r = P - p
    s = r @ y
    near = np.linalg.norm(r - s[:, None] * y, axis=1) <= PAD_HALF_WIDTH_M
    on_line = bool(near.any() and s[near].min() < 0 < s[near].max())
    return along, across, bool(s.min() < 0 < s.max()), on_line


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--corpus", default="/tmp/contact_bench/corpus")
    ap.add_argument("--out", default="/tmp/traj_bench")
    ap.add_argument("--demos", type=int, default=44)
    ap.add_argument("--seed", type=int, default=9100)
    ap.add_argument("--backend", default="keypoints", choices=("keypoints", "template"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()

    from flows.convert import convert
    from flows.sample_corpus import sample_corpus
    from howtransfer.synth import SynthConfig, generate_demo
    from schemas.config import build_config
    from storage.store import ArtifactStore
    from tasks.base import StageResult, run_stage
    from tasks.registry import SCHEMAS, get_stage

    corpus = Path(a.corpus)
    if not any(corpus.glob("*/demo.json")):
        sample_corpus(corpus, demos=a.demos, seed=a.seed, workers=a.workers)
    out = Path(a.out) / a.backend
    config = build_config({}, ["hands_2d.backend=precomputed", f"grasps.backend={a.backend}"])
    t0 = time.perf_counter()
    rec = convert(corpus, str(out), config=config, until="episodes", workers=a.workers)
    print(f"converted {len(rec['demos'])} demos to episodes in {time.perf_counter() - t0:.0f} s")
    store = ArtifactStore(str(out))

    rows = {"base": [], "refined": []}
    n_seg = n_matched = n_refined = n_episodes = 0
    reasons: dict[str, int] = {}
    speed, speed_nopic = [], []
    cpu, cpu_nopic = [], []  # the same in CPU seconds of this thread: what one core spends, whatever the load
    for demo, st in sorted(rec["demos"].items()):
        tr, ep = st["trajectories"], st["episodes"]
        if tr["status"] not in ("computed", "cached"):
            reasons[f"failed: {(tr.get('error') or {}).get('code')}"] = reasons.get(f"failed: {(tr.get('error') or {}).get('code')}", 0) + 1
            continue
        ann = json.loads((corpus / demo / "annotations.json").read_text())
        tab = store.load(demo, "trajectories", tr["key"], SCHEMAS["trajectories"])
        segs = json.loads(tab.schema.metadata[b"trajectories"])["segments"]
        n_episodes += len(json.loads(store.load(demo, "episodes", ep["key"]).schema.metadata[b"episodes"])["episodes"])
        gen = ann["generator"]
        sd = generate_demo(gen["seed"], gen["index"], ann["task_family"], SynthConfig())
        for oid, poses in ann["objects"].items():  # the regenerated scene is the recorded one
            assert np.allclose(sd.T_world_objects[oid][0][:3, 3], poses[0][:3], atol=1e-3), (demo, oid)
        t = tab.to_pylist()
        for s in segs:
            n_seg += 1
            if s["reason"]:
                reasons[s["reason"]] = reasons.get(s["reason"], 0) + 1
            ov = [i for i, (g0, g1) in enumerate(ann["contacts"]) if g0 <= s["release"] and s["onset"] <= g1]
            if not ov:
                continue
            oid = ann["manipulated"][ov[0]]
            T_obj = sd.T_world_objects[oid][s["onset"]]
            P = object_points(sd.scene.object(oid), T_obj)
            centre = P.mean(axis=0)
            first = {r["kind"]: r for r in t if r["segment"] == s["segment"] and r["mode"] == 0 and r["frame"] == s["onset"]
                     and r["kind"] in ("base", "refined")}
            if "base" not in first:
                continue
            n_matched += 1
            n_refined += "refined" in first
            for kind in ("base", "refined"):
                r = first.get(kind, first["base"])  # an unrefined segment keeps its base trajectory
                rows[kind].append(tcp_vs_object(np.array(r["position"]), np.array(r["quat_xyzw"]), P, centre))
        # speed: both stages recomputed here, one demo at a time
        n_frames = len(ann["wrist"])
        video_s = n_frames / json.loads((corpus / demo / "demo.json").read_text())["fps"]
        for pic, acc, cacc in ((True, speed, cpu), (False, speed_nopic, cpu_nopic)):
            cfg = build_config({}, ["hands_2d.backend=precomputed", f"grasps.backend={a.backend}", f"episodes.qa_picture={str(pic).lower()}"])
            ups = {k: StageResult(demo, k, "cached", v["key"]) for k, v in st.items()}
            t1, c1 = time.perf_counter(), time.thread_time()
            for name in ("trajectories", "episodes"):
                stage = get_stage(name)
                res = run_stage(stage, demo, corpus=corpus, store=store, config=cfg, upstream={i: ups[i] for i in stage.inputs},
                                schemas=SCHEMAS, force=True)
                ups[name] = res
            acc.append((time.perf_counter() - t1) / video_s)
            cacc.append((time.thread_time() - c1) / video_s)

    print(f"backend {a.backend}: {n_seg} segments, {n_matched} overlap a ground-truth contact, {n_refined} refined; "
          f"{n_episodes} episodes; reasons {reasons}")
    for kind in ("base", "refined"):
        v = np.array(rows[kind], float)
        if len(v):
            print(f"  {kind:8s} onset TCP to the true object centre: along the closing axis median {np.median(v[:, 0]) * 100:.1f} cm, "
                  f"across {np.median(v[:, 1]) * 100:.1f} cm; between the object's two sides {v[:, 2].mean() * 100:.0f} %; "
                  f"closing line through the object {v[:, 3].mean() * 100:.0f} %")
    if speed:
        print(f"  speed (one core): trajectories + episodes {statistics.median(speed):.3f} s per video second (median, max "
              f"{max(speed):.3f}); without the QA picture {statistics.median(speed_nopic):.3f} (max {max(speed_nopic):.3f}); "
              f"CPU of this thread {statistics.median(cpu):.3f} / {statistics.median(cpu_nopic):.3f} (with / without the picture)")


if __name__ == "__main__":
    main()
