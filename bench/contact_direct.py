"""Direct (storage-free) contact benchmark on in-memory synthetic demos.

Generates demos with ``howtransfer.synth.demo.generate_demo`` (seeds no test uses), renders
them, builds a simple hand stream from the simulated detections (DLT per joint, SG-smoothed,
finger flexion as articulation: a stand-in for the wrist_track stage), runs the contact
method functions and prints a Table-1-like table. Used for fast iteration; the pipeline
benchmark is ``bench/contact_bench.py``.

    .venv/bin/python bench/contact_direct.py --demos 44 --seed 9100 [--noise 2.5 --dropout 0.05] [--jobs 2]

With ``--corpus CORPUS --artifacts OUT`` the demos are a corpus's instead, and the hand stream
is the pipeline's own (the latest run's ``wrist_track`` under OUT, read exactly as the contact
stages read it): e.g. a 2x-noise corpus converted ``--until wrist_track`` once, then the
contact method iterated on it in minutes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from howtransfer.contact import pipeline as P  # noqa: E402
from howtransfer.contact.carry import WristPose, carried_object  # noqa: E402
from howtransfer.contact.config import (  # noqa: E402
    ContactsConfig,
    EvidenceConfig,
    HandCuesConfig,
    ObjectCapsuleConfig,
    ObjectProposalsConfig,
    SceneGeometryConfig,
)
from howtransfer.contact.cues import (  # noqa: E402
    JOINT_GAP_S,
    articulation_for_closure,
    complete_joints,
    compute_hand_cues,
    fill_nan,
    smooth,
)
from howtransfer.errors import HowTransferError  # noqa: E402
from howtransfer.evaluation.contacts import evaluate, format_table  # noqa: E402

ROWS = {  # row -> {config section: overrides}
    "Threshold": {"contacts": {"method": "threshold"}},
    "ours w/o geometry": {"evidence": {"use_geometry": False}},
    "ours w/o motion": {"evidence": {"use_motion": False}},
    "ours": {},
}


def hand_stream(demo, cams, noise_px=2.5, dropout=0.05):
    """(valid (T,), joints (T, 21, 3), articulation (T, 15)) from per-view detections:
    the generator's when they cover most frames, else its clean projections with Gaussian
    noise ``noise_px`` and per-frame ``dropout`` (seeded by the demo)."""
    from howtransfer.geometry.triangulation import triangulate
    from howtransfer.hands.articulation import flexion_angles

    T = demo.n_frames
    views = sorted(cams)
    uv = np.full((len(views), T, 21, 2), np.nan)
    rng = np.random.default_rng([demo.seed, demo.index, 7])
    for vi, v in enumerate(views):
        d = demo.detections.get(v)
        if d is not None and len(d.frame) > 0.6 * T:
            uv[vi, d.frame] = d.keypoints_2d.reshape(-1, 21, 2)
        else:
            clean = demo.keypoints_2d_clean[v]
            keep = rng.random(T) >= dropout
            uv[vi, keep] = clean[keep] + rng.normal(0, noise_px, clean[keep].shape)
    joints = np.full((T, 21, 3), np.nan)
    for t in range(T):
        if np.isfinite(uv[:, t]).all():
            tr = triangulate([cams[v] for v in views], uv[:, t])
            joints[t] = tr.points_world
    valid = np.isfinite(joints).all(axis=(1, 2))
    js = joints.copy()
    if valid.sum() > 10:
        for j in range(21):
            for k in range(3):
                x = js[:, j, k]
                js[:, j, k] = smooth(x, 7)
        js[~valid] = np.nan
    return valid, js, flexion_angles(js)


def _save_inputs(path: Path, inp: dict) -> None:
    """Dev-loop scratch cache as .npz (arrays) + JSON (no pickle), written atomically."""
    cams = {v: {"K": c.K.tolist(), "dist": c.dist.tolist(), "T": c.T_world_camera.tolist(), "size": list(c.image_size)} for v, c in inp["cams"].items()}
    meta = {k: inp[k] for k in ("id", "family", "gt", "n", "fps", "render_s")} | {"cams": cams}
    arrays = {f"frames_{v}": np.stack(f) for v, f in inp["frames_small"].items()}
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, meta=np.array(json.dumps(meta)), valid=inp["valid"], joints=inp["joints"], artic=inp["artic"],
             wrist=inp.get("wrist", inp["joints"][:, 0]), **({"wrist_quat": inp["wrist_quat"]} if inp.get("wrist_quat") is not None else {}), **arrays)
    tmp.replace(path)


def _load_inputs(path: Path) -> dict:
    from howtransfer.geometry.camera import CameraModel

    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        inp = {k: meta[k] for k in ("id", "family", "gt", "n", "fps", "render_s")}
        inp["cams"] = {v: CameraModel(v, np.array(c["K"]), np.array(c["dist"]), np.array(c["T"]), tuple(c["size"])) for v, c in meta["cams"].items()}
        inp["frames_small"] = {v: list(z[f"frames_{v}"]) for v in meta["cams"]}
        inp["valid"], inp["joints"], inp["artic"] = z["valid"], z["joints"], z["artic"]
        inp["wrist"] = z["wrist"] if "wrist" in z else z["joints"][:, 0]
        inp["wrist_quat"] = z["wrist_quat"] if "wrist_quat" in z else None
    return inp


def prepare(seed, index, noise, dropout, family, cache=None):
    """Render one demo and build its hand stream; cached under ``cache`` (a dev-loop
    scratch folder, never an artifact) as .npz + JSON."""
    path = None if cache is None else Path(cache) / f"{seed}_{index}_{noise}_{dropout}_{family}.npz"
    if path is not None and path.exists():
        return _load_inputs(path)
    import cv2

    from howtransfer.synth.config import SynthConfig
    from howtransfer.synth.demo import generate_demo

    cfg = SynthConfig(detector_noise_px=noise, dropout=dropout)
    demo = generate_demo(seed, index, family, cfg)
    cams = demo.cameras
    pc = ObjectProposalsConfig()
    frames_small = {v: [] for v in cams}
    t0 = time.perf_counter()
    for _, rgb, _ in demo.frames():
        for v in cams:
            frames_small[v].append(cv2.resize(rgb[v], None, fx=pc.scale, fy=pc.scale, interpolation=cv2.INTER_AREA))
    t_render = time.perf_counter() - t0
    valid, joints, artic = hand_stream(demo, cams, noise, dropout)
    inp = {"id": demo.demo_id, "family": demo.task_family, "gt": [list(map(int, g)) for g in demo.contacts], "n": int(demo.n_frames),
           "fps": float(demo.fps), "cams": cams, "frames_small": frames_small, "valid": valid, "joints": joints, "artic": artic,
           "render_s": t_render}
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        _save_inputs(path, inp)
    return inp


def prepare_pipeline(corpus, artifacts, demo_id, cache=None):
    """Inputs of one corpus demo with the pipeline's hand stream (latest run's wrist_track,
    loaded by ``tasks.inputs.hand_stream``); cached like :func:`prepare`."""
    path = None if cache is None else Path(cache) / f"pipe_{Path(artifacts).name}_{demo_id}.npz"
    if path is not None and path.exists():
        inp = _load_inputs(path)
        if inp["wrist_quat"] is not None:
            return inp
        inp["wrist_quat"] = _wrist_quat(corpus, artifacts, demo_id)  # caches written before the quaternion was kept
        _save_inputs(path, inp)
        return inp
    from storage.runs import latest_run
    from storage.store import ArtifactStore
    from tasks.base import StageContext
    from tasks.inputs import hand_stream
    from tasks.registry import STAGES

    store = ArtifactStore(str(artifacts))
    rec = latest_run(store)["demos"][demo_id]
    schemas = {s.name: s.schema for s in STAGES}
    ctx = StageContext(demo_id, Path(corpus), store, None, {s: (rec[s]["key"], schemas[s]) for s in ("ingest", "calibration", "wrist_track")})
    info = ctx.demo_info()
    valid, joints, artic, wrist = hand_stream(ctx)
    quat = _wrist_quat(corpus, artifacts, demo_id)
    pc = ObjectProposalsConfig()
    t0 = time.perf_counter()
    frames_small = {v: [rgb for _, rgb in ctx.frames(v, scale=pc.scale)] for v in info["views"]}
    ann = json.loads((Path(corpus) / demo_id / "annotations.json").read_text())
    inp = {"id": demo_id, "family": ann.get("task_family", "unknown"), "gt": ann.get("contacts", []), "n": int(info["n_frames"]),
           "fps": float(info["fps"]), "cams": ctx.cameras(), "frames_small": frames_small, "valid": valid, "joints": joints,
           "artic": artic, "wrist": wrist, "wrist_quat": quat, "render_s": time.perf_counter() - t0}
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        _save_inputs(path, inp)
    return inp


def _wrist_quat(corpus, artifacts, demo_id) -> np.ndarray:
    """(T, 4) smoothed wrist orientation xyzw of the latest run's wrist_track (as tasks.inputs.wrist_pose)."""
    from storage.runs import latest_run
    from storage.store import ArtifactStore
    from tasks.base import StageContext
    from tasks.inputs import wrist_pose
    from tasks.registry import STAGES

    store = ArtifactStore(str(artifacts))
    rec = latest_run(store)["demos"][demo_id]
    schemas = {s.name: s.schema for s in STAGES}
    ctx = StageContext(demo_id, Path(corpus), store, None, {s: (rec[s]["key"], schemas[s]) for s in ("ingest", "calibration", "wrist_track")})
    return wrist_pose(ctx)[1]


OVERRIDES: dict[str, dict] = {}  # --set section.key=value (class name without "Config", lower case), inherited by the workers


def _cfg(cls, extra: dict | None = None):
    section = {"HandCuesConfig": "hand_cues", "ObjectProposalsConfig": "object_proposals", "ObjectCapsuleConfig": "object_capsule",
               "SceneGeometryConfig": "scene_geometry", "EvidenceConfig": "evidence", "ContactsConfig": "contacts"}[cls.__name__]
    return cls(**(OVERRIDES.get(section, {}) | (extra or {})))


def run_demo(args):
    if args[0] == "pipeline":
        inp = prepare_pipeline(*args[1:])
    else:
        inp = prepare(*args)
    cams, fps, frames_small = inp["cams"], inp["fps"], inp["frames_small"]
    valid, joints, artic = inp["valid"], inp["joints"], inp["artic"]
    joints = complete_joints(joints, fps, JOINT_GAP_S)  # as tasks/contact.py reads the hand (idempotent)
    valid = valid & np.isfinite(joints).all(axis=(1, 2))
    pc = _cfg(ObjectProposalsConfig)
    t0 = time.perf_counter()
    wrist = inp.get("wrist", joints[:, 0])  # the pipeline's smoothed wrist_pos (synthetic mode: the SG-smoothed joint)
    out = {"family": inp["family"], "gt": inp["gt"], "n": inp["n"], "render_s": inp["render_s"]}
    hc = _cfg(HandCuesConfig)
    cues = compute_hand_cues(valid, articulation_for_closure(artic, joints, valid, fps, hc), wrist, fps, hc)  # as the hand_cues stage
    kp = {v: P.project_joints(cams[v], joints) for v in cams}
    shape = frames_small[next(iter(cams))][0].shape[:2]
    actors = {v: P.actor_masks(kp[v], shape, pc) for v in cams}
    vms = P.view_models(frames_small, actors, cams, [0, 0, 1], 0.0, pc, wrist_world=joints[:, 0])
    props = P.object_proposals(frames_small, actors, kp, vms, cues.active_ranges, pc)
    preds = {}
    try:
        occ = _cfg(ObjectCapsuleConfig)
        wp = None if inp.get("wrist_quat") is None else WristPose(wrist, inp["wrist_quat"], [0, 0, 1])
        cap = P.object_capsule(frames_small=frames_small, actors=actors, vms=vms, proposals=props, cams=cams, joints_world=joints,
                               active_ranges=cues.active_ranges, table_normal=[0, 0, 1], table_height=0.0, pcfg=pc, cfg=occ,
                               kappa=cues.closure, fps=fps, wrist_speed=cues.wrist_speed, keypoints_px=None, wrist_pose=wp)
        d_int, coupled = P.interaction_support(cap.interactions, len(joints), occ)
        P.require_object_evidence(cap, coupled, [0, 0, 1], 0.0, occ)  # as the object_capsule stage
        g = P.scene_geometry(cap.centroid_world, cap.ray_gap, cap.radius, fill_nan_rows(wrist), fps, [0, 0, 1], 0.0, _cfg(SceneGeometryConfig), interaction_delta=d_int)
        ec = _cfg(EvidenceConfig)
        ev = P.final_evidence(cues=cues, tracks=cap.tracks, ref_area_px=cap.ref_area_px, mask_scale=cap.scale, cams=cams,
                              joints_world=joints, centroid_world=cap.centroid_world, radius=cap.radius, ray_gap=cap.ray_gap,
                              delta=g.delta, object_motion=g.z_motion, fps=fps, cfg=ec, coupled=coupled)
        for name, over in ROWS.items():
            cc = _cfg(ContactsConfig, over.get("contacts"))
            if cc.method == "threshold":
                dec, _ = P.threshold_baseline(joints, fps, cc)
            else:
                ecr = _cfg(EvidenceConfig, over.get("evidence"))
                f_hand, chi = P.decoded_chi(ev, fps, ecr)  # as the evidence stage stores it
                placed = None if wp is None else carried_object(cap.interactions, wp, fps, occ)[1]
                dec = P.contacts(dataclasses.replace(ev, f_hand=f_hand, chi=chi), fps, cc, use_geometry=ecr.use_geometry,
                                 use_motion=ecr.use_motion, wrist_speed=cues.wrist_speed, wrist_height=fill_nan_rows(wrist)[:, 2],
                                 placed=placed)
            preds[name] = [list(iv) for iv in dec.contacts]
        out["bound"] = {"pair": [cap.binding.chosen.i, cap.binding.chosen.j], "score": cap.binding.chosen.score, "centroid": cap.binding.chosen.centroid_world, "n_props": {v: len(p) for v, p in props.items()}}
        out["trace"] = {k: np.round(getattr(ev, k), 3).tolist() for k in ("kappa", "alpha", "mu", "delta", "xi", "f_hand", "f_motion", "f_geo", "chi")}
        out["trace"]["speed"] = np.round(cues.wrist_speed, 3).tolist()
        out["interactions"] = [{"span": list(it.span), "tg": it.grasp_frame, "score": P.displaced_score(it, occ), "reason": it.reason} for it in cap.interactions]
    except HowTransferError as e:
        out["error"] = e.code + ": " + e.reason
        for name, over in ROWS.items():
            cc = _cfg(ContactsConfig, over.get("contacts"))
            if cc.method == "threshold":
                dec, _ = P.threshold_baseline(joints, fps, cc)
                preds[name] = [list(iv) for iv in dec.contacts]
            else:
                preds[name] = []
    out["method_s"] = time.perf_counter() - t0
    out["pred"] = preds
    out["id"] = inp["id"]
    return out


def fill_nan_rows(x):
    return np.stack([fill_nan(x[:, k]) for k in range(x.shape[1])], axis=1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--demos", type=int, default=44)
    ap.add_argument("--seed", type=int, default=9100)
    ap.add_argument("--noise", type=float, default=2.5)
    ap.add_argument("--dropout", type=float, default=0.05)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--family", default=None)
    ap.add_argument("--dump", default=None)
    ap.add_argument("--cache", default=None, help="scratch folder for rendered inputs (dev loop)")
    ap.add_argument("--corpus", default=None, help="run a corpus's demos with the pipeline's hands (needs --artifacts)")
    ap.add_argument("--artifacts", default=None, help="artifact store holding a run with wrist_track for --corpus")
    ap.add_argument("--set", action="append", default=[], help="section.key=value (JSON value), e.g. contacts.place_release=false")
    a = ap.parse_args()
    for item in a.set:
        key, value = item.split("=", 1)
        section, name = key.split(".", 1)
        OVERRIDES.setdefault(section, {})[name] = json.loads(value)
    if a.corpus:
        ids = sorted(d.name for d in Path(a.corpus).iterdir() if (d / "demo.json").is_file())
        jobs = [("pipeline", a.corpus, a.artifacts, d, a.cache) for d in ids]
    else:
        jobs = [(a.seed, i, a.noise, a.dropout, a.family, a.cache) for i in range(a.demos)]
    with ProcessPoolExecutor(a.jobs) as ex:
        results = list(ex.map(run_demo, jobs))
    rows = {}
    for name in ROWS:
        demos = {r["id"]: {"predicted": r["pred"][name], "ground_truth": r["gt"], "n_frames": r["n"], "task_family": r["family"]} for r in results}
        rows[name] = evaluate(demos)
    print(format_table({k: v["overall"] for k, v in rows.items()}))
    for name, rep in rows.items():
        print(f"{name}: negatives without contact {rep['negatives']['no_contact_fraction']}")
    print("per family (ours):")
    print(format_table(rows["ours"]["families"]))
    errs = [r for r in results if "error" in r]
    print(f"errors: {len(errs)}", [(r["id"], r["error"]) for r in errs][:10])
    secs, frames = [r["method_s"] for r in results], [r["n"] for r in results]
    print(f"method seconds per demo: mean {np.mean(secs):.2f} max {np.max(secs):.2f}; frames mean {np.mean(frames):.0f}")
    for r in results:
        print(r["id"], "gt", r["gt"], "ours", r["pred"]["ours"], "thr", r["pred"]["Threshold"], r.get("error", ""))
    if a.dump:
        Path(a.dump).write_text(json.dumps(results))


if __name__ == "__main__":
    main()
