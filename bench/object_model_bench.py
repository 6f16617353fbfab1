"""Object-model size error (issue 12) on a synthetic corpus with ground truth: the replay scene's
object per bound grasp candidate against the true object: "cloud", the upright cylinder of the
mask-area radius' volume and the centroid height (``replay.object_model=volume``); "fitted",
that cylinder's radius from the taller of the centroid's and the hull box's heights, capped at
the hull box's mean footprint half extent (``fitted``, the cylinder of ``auto``, session 10);
"hull", the box fitted to the two-view visual hull (``hull``, howtransfer/contact/hull.py).

    .venv/bin/python bench/object_model_bench.py [--store /tmp/objects_out] [--corpus /tmp/contact_bench/corpus]

The store is a converted copy of the corpus (at least up to object_capsule; the newest run
record's keys are used). Without arguments on a fresh machine (``make bench``) it makes both:
the corpus as bench/contact_bench.py does (44 demos, seed 9100) and the store by converting it
up to object_capsule with the precomputed hands. The true object of a candidate is the annotated object nearest (in
the table plane) to the candidate's triangulated centroid, at the candidate's reference frame;
its primitives are regenerated from the annotations' generator seed and index (as in
bench/replay_bench.py). Sizes are compared in the table frame (z = the table normal) as sorted
footprint extents (long, short) and height, each the full extent [cm] of the model against the
true object's points (its primitives filled, bench/traj_bench.object_points); the volume ratio
model / true; the footprint yaw error [deg] for elongated objects (true long / short > 1.3); the
model's centre against the true object's centroid in the table plane [cm].
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))


def true_volume(obj) -> float:
    """Sum of the primitives' volumes [m³] (the mug's handle overlaps are ignored)."""
    v = 0.0
    for pr in obj.prims:
        if pr.type == "box":
            v += 8 * float(np.prod(pr.size))
        elif pr.type == "sphere":
            v += 4 / 3 * math.pi * pr.size[0] ** 3
        elif pr.type == "cylinder":
            v += math.pi * pr.size[0] ** 2 * 2 * pr.size[1]
        else:  # capsule
            v += math.pi * pr.size[0] ** 2 * 2 * pr.size[1] + 4 / 3 * math.pi * pr.size[0] ** 3
    return v


def footprint(P_table: np.ndarray) -> tuple[float, float, float, np.ndarray]:
    """(long, short extent, height [m], long axis (2,)) of points in the table frame: the extents
    of the smallest-area rectangle (1° steps) around the points' (x, y). Not their principal axes:
    a square footprint has no principal axes, and extents along an arbitrary pair of them reach
    up to its diagonal (√2 × its side)."""
    xy = P_table[:, :2] - P_table[:, :2].mean(axis=0)
    best = None
    for a in np.radians(np.arange(0.0, 90.0, 1.0)):
        ax = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        uv = xy @ ax
        ext = uv.max(axis=0) - uv.min(axis=0)
        if best is None or ext[0] * ext[1] < best[0]:
            best = (ext[0] * ext[1], ext, ax)
    _, ext, ax = best
    k = int(np.argmax(ext))
    return float(ext[k]), float(ext[1 - k]), float(P_table[:, 2].max()), ax[:, k]


def true_objects(corpus: Path, demo: str):
    """(annotations, {object id: SceneObject} regenerated from the generator seed), or (…, None)."""
    from howtransfer.synth import scene as S
    from howtransfer.synth.config import SynthConfig

    p = corpus / demo / "annotations.json"
    if not p.is_file():
        return None, None
    a = json.loads(p.read_text())
    g = a.get("generator") or {}
    if "seed" not in g or "objects" not in a:
        return a, None
    ss = np.random.SeedSequence([g["seed"], g["index"]]).spawn(4)
    sc = S.sample_scene(a["task_family"], np.random.default_rng(ss[0]), SynthConfig())
    return a, {o.object_id: o for o in sc.objects}


def _latest_keys(store: Path) -> dict[str, dict]:
    """{demo: {stage: key}} of the newest run record that converted every stage needed."""
    for f in sorted((store / "runs").glob("*.json"), reverse=True):
        rec = json.loads(f.read_text())
        keys = {d: {s: x["key"] for s, x in st.items() if x.get("status") in ("computed", "cached")}
                for d, st in rec["demos"].items()}
        if any("object_capsule" in k for k in keys.values()):
            return keys
    return {}


def _prepare(store: Path, corpus: Path) -> None:
    """Render the corpus (contact_bench's seed 9100) and convert it when they are absent."""
    if not corpus.is_dir():
        from flows.sample_corpus import sample_corpus

        print(f"rendering the benchmark corpus into {corpus} (44 demos, seed 9100)", file=sys.stderr)
        sample_corpus(corpus, demos=44, seed=9100, workers=2)
    if not (store / "runs").is_dir() or not _latest_keys(store):
        import os

        os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")  # not a line per task run
        from flows.convert import convert
        from schemas.config import build_config

        print(f"converting {corpus} into {store} up to object_capsule", file=sys.stderr)
        convert(corpus, str(store), config=build_config({}, ["hands_2d.backend=precomputed"]), until="object_capsule")


def collect(store_dir: Path, corpus: Path) -> list[dict]:
    """Per bound grasp candidate with ground truth: its masks, views, centroid, table plane, the
    true object's sizes, and the cloud cylinder's (the model before)."""
    from traj_bench import object_points

    from howtransfer.contact.config import SceneGeometryConfig
    from howtransfer.contact.hull import table_frame
    from howtransfer.geometry import se3
    from howtransfer.replay import scene as RS
    from howtransfer.replay.config import ReplayConfig
    from storage.store import ArtifactStore
    from tasks import inputs as I
    from tasks.base import StageContext
    from tasks.registry import SCHEMAS

    store = ArtifactStore(str(store_dir))
    rcfg = ReplayConfig(object_model="volume")
    out = []
    for demo, keys in sorted(_latest_keys(store_dir).items()):
        ann, objs = true_objects(corpus, demo)
        if objs is None or "object_capsule" not in keys:
            continue
        ctx = StageContext(demo, corpus, store, SceneGeometryConfig(),
                           {s: (keys[s], SCHEMAS[s]) for s in ("calibration", "object_capsule")})
        cams = ctx.cameras()
        normal, height = I.table_plane(ctx)
        masks = {m.grasp_frame: m for m in I.load_object_masks(ctx)}
        for c in I.bound_candidates(ctx):
            if c.reason or not np.isfinite(c.centroid_world_m).all():
                continue
            frame = min(masks[c.grasp_frame].frames.values()) if c.grasp_frame in masks else c.grasp_frame
            T_tab = table_frame(c.centroid_world_m, normal, height)
            best = None
            for oid, poses in ann["objects"].items():
                T = se3.from_pos_quat(np.asarray(poses[frame][:3]), np.asarray(poses[frame][3:]))
                Pt = (object_points(objs[oid], T, n=3000) - T_tab[:3, 3]) @ T_tab[:3, :3]
                d = float(np.min(np.linalg.norm(Pt[:, :2], axis=1)))
                if best is None or d < best[0]:
                    best = (d, oid, Pt)
            _, oid, Pt = best
            L, S, H, ax_true = footprint(Pt)
            row = {"demo": demo, "grasp_frame": c.grasp_frame, "object": oid, "kind": objs[oid].kind,
                   "true": {"dims_m": [L, S, H], "volume_m3": true_volume(objs[oid]), "elongated": L > 1.3 * S,
                            "long_axis": ax_true.tolist(), "centre_xy_m": Pt[:, :2].mean(axis=0).tolist()},
                   "_in": (masks.get(c.grasp_frame), cams, c.centroid_world_m, normal, height, T_tab, c.radius_m)}
            bc = RS.BoundCloud(c.grasp_frame, c.centroid_world_m, c.radius_m, np.zeros((0, 3)))
            if RS.cloud_problem(bc, normal, height, rcfg):
                row["cloud"] = None
            else:
                m = RS.fit_cylinder(bc, "o", normal, height, rcfg)
                r, hh = m.size_m
                row["cloud"] = {"dims_m": [2 * r, 2 * r, 2 * hh], "volume_m3": math.pi * r**2 * 2 * hh, "yaw_err_deg": None,
                                "centre_err_m": float(np.linalg.norm(Pt[:, :2].mean(axis=0)))}  # the centroid is the frame's origin
            out.append(row)
    return out


def measure(rows: list[dict], params) -> list[dict]:
    """The rows with the hull box of ``params`` (howtransfer.contact.hull.HullParams) as "hull"."""
    from howtransfer.contact.hull import fit_box
    from howtransfer.geometry.so3 import quat_to_matrix
    from howtransfer.replay import scene as RS
    from howtransfer.replay.config import ReplayConfig

    out = []
    for row in rows:
        masks, cams, centroid, normal, height, T_tab, radius = row["_in"]
        box = fit_box(masks, cams, centroid, normal, height, params) if masks is not None else None
        r = {k: v for k, v in row.items() if k != "_in"}
        hb = None if box is None else RS.HullBox(box.centre_world_m, box.quat_xyzw, box.half_extents_m)
        bc = RS.BoundCloud(row["grasp_frame"], centroid, radius, np.zeros((0, 3)), hb)
        if RS.cloud_problem(bc, normal, height, ReplayConfig(object_model="fitted")):
            r["fitted"] = None
        else:
            m = RS.fit_cylinder(bc, "o", normal, height, ReplayConfig(object_model="fitted"))
            rad, hh = m.size_m
            r["fitted"] = {"dims_m": [2 * rad, 2 * rad, 2 * hh], "volume_m3": math.pi * rad**2 * 2 * hh, "yaw_err_deg": None,
                           "centre_err_m": (row["cloud"] or {}).get("centre_err_m", float("nan"))}
        if box is None:
            r["hull"] = None
        else:
            R = T_tab[:3, :3].T @ quat_to_matrix(box.quat_xyzw)
            cosang = abs(float(R[:2, 0] @ np.asarray(row["true"]["long_axis"]))) / max(1e-9, float(np.linalg.norm(R[:2, 0])))
            r["hull"] = {"dims_m": (2 * box.half_extents_m).tolist(), "volume_m3": box.volume_m3,
                         "hull_volume_m3": box.hull_volume_m3, "yaw_err_deg": math.degrees(math.acos(min(1.0, cosang))),
                         "centre_err_m": float(np.linalg.norm(((box.centre_world_m - T_tab[:3, 3]) @ T_tab[:3, :3])[:2]
                                                              - row["true"]["centre_xy_m"]))}
        out.append(r)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--store", default="/tmp/objects_out")
    ap.add_argument("--corpus", default="/tmp/contact_bench/corpus")
    ap.add_argument("--json", default=None, help="also write the per-object rows here")
    a = ap.parse_args()
    _prepare(Path(a.store), Path(a.corpus))

    from howtransfer.contact.config import SceneGeometryConfig

    rows = measure(collect(Path(a.store), Path(a.corpus)), SceneGeometryConfig().hull_params())
    if not rows:
        print("no ground truth (not a synthetic corpus, or no bound object)")
        return
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    print(f"{len(rows)} bound objects, {len({r['demo'] for r in rows})} demos ({a.store})")

    def q(x):
        x = np.asarray([v for v in x if v is not None and np.isfinite(v)], float)
        return "n/a" if not len(x) else "median {:.2f} (p10 {:.2f}, p90 {:.2f}), n={}".format(
            *np.percentile(x, [50, 10, 90]), len(x))

    for model in ("cloud", "fitted", "hull"):
        ok = [r for r in rows if r[model] is not None]
        print(f"  {model}: a model for {len(ok)}/{len(rows)}")
        for k, name in ((0, "long"), (1, "short"), (2, "height")):
            print(f"    |{name} error| [cm]: {q([abs(r[model]['dims_m'][k] - r['true']['dims_m'][k]) * 100 for r in ok])}")
        print(f"    size error (mean |Δ| of the three) [cm]: "
              f"{q([np.mean(np.abs(np.subtract(r[model]['dims_m'], r['true']['dims_m']))) * 100 for r in ok])}")
        print(f"    volume / true: {q([r[model]['volume_m3'] / r['true']['volume_m3'] for r in ok])}")
        print(f"    centre error in the table plane [cm]: {q([r[model]['centre_err_m'] * 100 for r in ok])}")
        print(f"    yaw error, elongated [deg]: {q([r[model]['yaw_err_deg'] for r in ok if r['true']['elongated']])}")
    fam: dict[str, list] = defaultdict(list)
    for r in rows:
        fam[r["kind"]].append(r)
    print("  per true object kind: n, models cloud / hull, size error cloud → fitted → hull [cm] (median)")
    for kind, rs in sorted(fam.items()):
        def med(model, rs=rs):
            e = [np.mean(np.abs(np.subtract(r[model]["dims_m"], r["true"]["dims_m"]))) * 100 for r in rs if r[model]]
            return f"{np.median(e):.2f}" if e else "n/a"
        print(f"    {kind:9s} {len(rs):3d}  {sum(r['cloud'] is not None for r in rs):3d} / {sum(r['hull'] is not None for r in rs):3d}"
              f"   {med('cloud')} → {med('fitted')} → {med('hull')}")


if __name__ == "__main__":
    main()
