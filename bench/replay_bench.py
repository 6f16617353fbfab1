"""Replay figures (issue 12) on a converted corpus: the verdicts, why episodes fail, and the
physics speed.

    .venv/bin/python bench/replay_bench.py [--out /tmp/replay_bench] [--corpus /tmp/contact_bench/corpus]
                                           [--speed-episodes 20] [--ablate] [--embodiment both]

Reads the latest run record of ``--out``. When ``--out`` holds no run through ``replay`` (a fresh
machine: ``make bench``), the corpus (default: the contact benchmark's seed-9100 corpus, generated
when absent with ``--demos`` / ``--seed``) is first converted with the simulated detector
(``hands_2d.backend=precomputed``) through ``replay``. Prints:

- verdicts: episodes by verdict / first failing check, per task family; the first failure
  when table collisions are set aside; how many episodes fail each check at any time; the
  lowest gripper geom and phase of the table collisions;
- diagnosis against the ground truth (synthetic corpora: the objects are regenerated from the
  annotations' generator seed and index): per contact segment of each demo's episode 0, at
  the last ``close`` step, the true object centre in the TCP frame along the approach axis
  (negative: the TCP is past the centre, the grasp is too deep) and along the closing axis,
  the closing axis' vertical component (a Panda hand is 20 cm wide along it), the commanded
  opening against the object's true width along the closing axis, and the fitted cylinder's
  radius against the true radius;
- speed: ``--speed-episodes`` episodes replayed one at a time in this process pinned to one
  core, simulated seconds per wall second (per episode: median; and in total), and the share
  of scene building, mujoco.rollout and the per-step readings + checks;
- ``--ablate``: the verdict tally recomputed in this process with the table check relaxed to
  1 cm and off, with ``object_model=cloud``, and with ``embodiment=panda`` (the arm's reach).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from howtransfer.geometry.so3 import quat_to_matrix  # noqa: E402
from howtransfer.replay import checks as C  # noqa: E402
from howtransfer.replay import gripper as G  # noqa: E402
from howtransfer.replay import replay as RP  # noqa: E402
from howtransfer.replay.config import ReplayConfig  # noqa: E402
from storage.runs import latest_run  # noqa: E402
from storage.store import ArtifactStore  # noqa: E402
from tasks.base import StageContext  # noqa: E402
from tasks.registry import SCHEMAS, STAGE_BY_NAME  # noqa: E402
from tasks.replay import load_replay_inputs  # noqa: E402


def _counter(c: collections.Counter) -> str:
    return ", ".join(f"{k} {v}" for k, v in c.most_common())


def ensure_converted(args) -> None:
    """Convert the corpus through ``replay`` into ``args.out`` unless its latest run has replay."""
    try:
        rec = latest_run(args.out)
        if any("replay" in st for st in rec["demos"].values()):
            return
    except Exception:  # no run yet  # noqa: BLE001
        pass
    from flows.convert import convert
    from flows.sample_corpus import sample_corpus
    from schemas.config import build_config

    corpus = args.corpus or Path("/tmp/contact_bench/corpus")
    if not any(corpus.glob("*/demo.json")):
        print(f"generating {args.demos} demos (seed {args.seed}) into {corpus}")
        sample_corpus(corpus, demos=args.demos, seed=args.seed, workers=2)
    t0 = time.perf_counter()
    convert(corpus, str(args.out), config=build_config({}, ["hands_2d.backend=precomputed"]))
    print(f"converted {corpus} through replay into {args.out} in {time.perf_counter() - t0:.0f} s")


def replay_meta(out: Path) -> tuple[dict, list[tuple[str, dict]]]:
    """(run record, [(demo, replay metadata)]) of the latest run's replay artifacts."""
    rec = latest_run(out)
    store = ArtifactStore(str(out))
    import pyarrow.parquet as pq

    metas = []
    for demo, st in sorted(rec["demos"].items()):
        e = st.get("replay")
        if not e or e["status"] not in ("computed", "cached"):
            print(f"  {demo}: replay {e['status'] if e else 'absent'} {e.get('error') if e else ''}")
            continue
        metas.append((demo, json.loads(pq.read_schema(store.path(demo, "replay", e["key"])).metadata[b"replay"])))
    return rec, metas


def tally(metas: list[tuple[str, dict]]) -> None:
    verdict, fam = collections.Counter(), collections.defaultdict(collections.Counter)
    rest, anytime, low = collections.Counter(), collections.Counter(), collections.Counter()
    for demo, m in metas:
        for e in m["episodes"]:
            r = e["reason"] or C.VERIFIED
            verdict[r] += 1
            fam[demo.split("_", 1)[1]][r] += 1
            codes = [f["code"] for f in e["failures"]]
            rest[next((c for c in codes if c != C.TABLE_COLLISION), C.VERIFIED)] += 1
            anytime.update(set(codes))
            if r == C.TABLE_COLLISION:
                low[f"{e['metrics']['table_clearance_min_geom']} in {e['metrics']['table_clearance_min_phase']}"] += 1
    n = sum(verdict.values())
    print(f"{n} episodes of {len(metas)} demos: verified {verdict[C.VERIFIED]} ({100 * verdict[C.VERIFIED] / max(n, 1):.0f} %)")
    print(f"  by verdict: {_counter(verdict)}")
    for f, c in sorted(fam.items()):
        print(f"    {f:12s} {_counter(c)}")
    print(f"  first failure, table collisions set aside: {_counter(rest)}")
    print(f"  episodes failing each check at any time: {_counter(anytime)}")
    clr = [e["metrics"]["table_clearance_min_m"] for _, m in metas for e in m["episodes"]
           if e["metrics"]["table_clearance_min_m"] is not None]
    if clr:
        q = np.percentile(np.array(clr) * 1000, [10, 25, 50, 75, 90])
        print("  lowest gripper point above the table [mm], p10 / p25 / median / p75 / p90: "
              + " / ".join(f"{v:.1f}" for v in q))
    print(f"  table collisions, lowest geom and phase: {_counter(low)}")


def contexts(rec: dict, out: Path, corpus: Path):
    store = ArtifactStore(str(out))
    for demo, st in sorted(rec["demos"].items()):
        if any(st.get(s, {}).get("status") not in ("computed", "cached") for s in STAGE_BY_NAME["replay"].inputs):
            continue
        up = {s: (st[s]["key"], SCHEMAS[s]) for s in STAGE_BY_NAME["replay"].inputs}
        yield demo, StageContext(demo, corpus, store, ReplayConfig(), up)


def _true_objects(corpus: Path, demo: str):
    """{object id: SceneObject} regenerated from the annotations, or None (not synthetic)."""
    from howtransfer.synth import scene as S
    from howtransfer.synth.config import SynthConfig

    p = corpus / demo / "annotations.json"
    if not p.is_file():
        return None, None
    a = json.loads(p.read_text())
    g = a.get("generator") or {}
    if "seed" not in g:
        return a, None
    ss = np.random.SeedSequence([g["seed"], g["index"]]).spawn(4)
    sc = S.sample_scene(a["task_family"], np.random.default_rng(ss[0]), SynthConfig())
    return a, {o.object_id: o for o in sc.objects}


def _width_along(obj, R_obj: np.ndarray, axis: np.ndarray) -> float:
    """The object's (first primitive's) extent [m] along a world axis."""
    pr = obj.prims[0]
    a = R_obj.T @ axis
    if pr.type == "box":
        return float(2 * np.abs(a) @ np.asarray(pr.size))
    if pr.type == "sphere":
        return 2 * pr.size[0]
    r, hh = pr.size  # cylinder / capsule about z
    return float(2 * r * np.sqrt(max(0.0, 1 - a[2] ** 2)) + 2 * hh * abs(a[2]))


def diagnosis(rec: dict, out: Path, corpus: Path) -> None:
    depth, along, vert, opening, radius = [], [], [], [], []
    for demo, ctx in contexts(rec, out, corpus):
        a, objs = _true_objects(corpus, demo)
        if objs is None:
            continue
        inp = load_replay_inputs(ctx)
        if not inp.episodes:
            continue
        ep = inp.episodes[0]
        ph = np.asarray(ep.phase)
        models, seg_objs = RP.episode_objects(ep, inp, ReplayConfig())
        for k, s, _ in inp.segments:
            close = np.flatnonzero((ep.segment == k) & (ph == "close"))
            if not len(close) or k >= len(a["manipulated"]):
                continue
            i = close[-1]
            oid = a["manipulated"][k]
            obj = objs[oid]
            T = np.asarray(a["objects"][oid][s], float)
            R_obj = quat_to_matrix(T[3:])
            R = quat_to_matrix(ep.quat_xyzw[i])
            rel = R.T @ (T[:3] - ep.position_m[i])
            depth.append(rel[2])
            along.append(abs(rel[1]))
            vert.append(abs(R[2, 1]))
            opening.append(ep.gripper_m[close[0] - 1] - _width_along(obj, R_obj, R[:, 1]))
            so = next((x for x in seg_objs if x.segment == k), None)
            if so is not None and so.object >= 0 and obj.prims[0].type in ("cylinder", "sphere") and models[so.object].kind == "cylinder":
                radius.append(models[so.object].size_m[0] / obj.prims[0].size[0])
    if not depth:
        print("  no ground truth (not a synthetic corpus)")
        return

    def q(x, scale=100.0):
        v = np.percentile(np.array(x) * scale, [10, 50, 90])
        return f"p10 {v[0]:.1f} / median {v[1]:.1f} / p90 {v[2]:.1f}"

    print(f"  {len(depth)} segments (episode 0 of each demo), at the last close step:")
    print(f"    true object centre along the approach axis from the TCP [cm]: {q(depth)} "
          f"(< 0 past the centre: {np.mean(np.array(depth) < 0) * 100:.0f} %)")
    print(f"    |offset along the closing axis| [cm]: {q(along)}")
    print(f"    |vertical component of the closing axis|: {q(vert, 1.0)} (> 0.5: {np.mean(np.array(vert) > 0.5) * 100:.0f} %)")
    print(f"    commanded opening - true width along the closing axis [cm]: {q(opening)} "
          f"(< 0, cannot straddle it: {np.mean(np.array(opening) < 0) * 100:.0f} %)")
    if radius:
        print(f"    fitted cylinder radius / true radius (cylinders, mugs, spheres): {q(radius, 1.0)}")


def speed(rec: dict, out: Path, corpus: Path, n_episodes: int, embodiment: str = "floating") -> None:
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass
    cfg = ReplayConfig(threads=1, embodiment=embodiment)
    spent = {"rollout": 0.0, "arm": 0.0}
    orig, orig_arm = G.GripperScene.rollout, RP.arm_check

    def timed(self, *a, **k):
        t = time.perf_counter()
        try:
            return orig(self, *a, **k)
        finally:
            spent["rollout"] += time.perf_counter() - t

    def timed_arm(*a, **k):
        t = time.perf_counter()
        try:
            return orig_arm(*a, **k)
        finally:
            spent["arm"] += time.perf_counter() - t

    G.GripperScene.rollout = timed
    RP.arm_check = timed_arm
    rates, build, total, sim = [], 0.0, 0.0, 0.0
    try:
        for _, ctx in contexts(rec, out, corpus):
            inp = load_replay_inputs(ctx)
            for ep in inp.episodes[:2]:
                if len(rates) >= n_episodes:
                    break
                t0 = time.perf_counter()
                objects, _ = RP.episode_objects(ep, inp, cfg)
                RP.build_scene(inp, objects, ep, cfg)
                t1 = time.perf_counter()
                RP.replay_episode(ep, inp, cfg)  # builds its own scene again
                t2 = time.perf_counter()
                build += t1 - t0
                total += t2 - t1
                sim += ep.time_s[-1]
                rates.append(ep.time_s[-1] / (t2 - t1))
            if len(rates) >= n_episodes:
                break
    finally:
        G.GripperScene.rollout, RP.arm_check = orig, orig_arm
    if not rates:
        print("  no episode to time")
        return
    print(f"  embodiment={embodiment}: {len(rates)} episodes, {sim:.0f} s simulated, one core: median {statistics.median(rates):.0f}x real time "
          f"per episode (min {min(rates):.0f}x, max {max(rates):.0f}x), {sim / total:.0f}x in total; "
          f"{total / len(rates):.2f} s per episode")
    print(f"  of the wall time: scene build + compile {build / total * 100:.0f} %, mujoco.rollout "
          f"{spent['rollout'] / total * 100:.0f} %, Panda IK + checks {spent['arm'] / total * 100:.0f} %, readings + checks "
          f"{(total - build - spent['rollout'] - spent['arm']) / total * 100:.0f} %")


def ablate(rec: dict, out: Path, corpus: Path) -> None:
    variants = {"default": ReplayConfig(), "table 1 cm": ReplayConfig(table_penetration_m=0.01),
                "table check off": ReplayConfig(table_penetration_m=1.0), "object_model=cloud": ReplayConfig(object_model="cloud"),
                "embodiment=panda": ReplayConfig(embodiment="panda")}
    inputs = [load_replay_inputs(ctx) for _, ctx in contexts(rec, out, corpus)]
    for name, cfg in variants.items():
        c = collections.Counter()
        for inp in inputs:
            for e in RP.run(inp, cfg).episodes:
                c[e.reason or C.VERIFIED] += 1
        print(f"  {name:20s} {_counter(c)}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/replay_bench"))
    ap.add_argument("--corpus", type=Path, default=None, help="default: the run's, else /tmp/contact_bench/corpus")
    ap.add_argument("--demos", type=int, default=44, help="demos of a generated corpus")
    ap.add_argument("--seed", type=int, default=9100, help="seed of a generated corpus")
    ap.add_argument("--speed-episodes", type=int, default=20)
    ap.add_argument("--ablate", action="store_true")
    ap.add_argument("--embodiment", choices=("floating", "panda", "both"), default="both",
                    help="which embodiment's speed to time (both: floating, then panda)")
    args = ap.parse_args(argv)
    ensure_converted(args)
    rec, metas = replay_meta(args.out)
    corpus = args.corpus or Path(rec["corpus"])
    print(f"replay verdicts ({args.out}, run {rec['run_id']}):")
    tally(metas)
    print("diagnosis against the ground truth:")
    diagnosis(rec, args.out, corpus)
    print("speed:")
    for emb in (("floating", "panda") if args.embodiment == "both" else (args.embodiment,)):
        speed(rec, args.out, corpus, args.speed_episodes, emb)
    if args.ablate:
        print("ablations (recomputed here):")
        ablate(rec, args.out, corpus)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
