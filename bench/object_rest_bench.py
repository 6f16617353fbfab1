"""The object capsule's rest test per grasp candidate (issue 12, session 12) on a converted
synthetic store with ground truth: for every candidate with two reference masks, the reason it
was stored with, its clearance over the table by the old test (mask centroid's height − the
equivalent-disc radius) and by the new one (the lowest point of the two views' silhouettes on
the vertical through the centroid, binding.vertical_extent, stored by object_capsule v11 as
``clearance_m``; absent before), and the true object nearest to the centroid: its kind, height
and true bottom over the table (0 when it rests there); and how far the stored centroid is from
the one the two masks triangulate to (object_capsule.hidden_centroid moves it).

    .venv/bin/python bench/object_rest_bench.py --store /tmp/shared/s9100_ours --corpus /tmp/shared/c9100

Without ``--store`` / ``--corpus`` it renders contact_bench's corpus and converts it up to
object_capsule first, as bench/object_model_bench.py does.

Reads the stored candidates; nothing is reconverted. ``--json`` prints the rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))


def _candidates(store_dir: Path, demo: str, key: str) -> list[dict]:
    """object_capsule's interactions table as stored (any schema version: read by path)."""
    import pyarrow.parquet as pq

    return pq.read_table(store_dir / "artifacts" / demo / "object_capsule.interactions" / f"{key}.parquet").to_pylist()


def _triangulated(store_dir: Path, demo: str, key: str, meta: dict) -> dict[int, np.ndarray]:
    """Per candidate with two reference masks, the centroid the masks triangulate to (what the
    stored one is unless the hand hid the object's lower part in a view)."""
    import pyarrow.parquet as pq

    from howtransfer.contact import rle
    from howtransfer.contact.binding import triangulate_masks
    from howtransfer.geometry.camera import CameraModel

    cams = {v: CameraModel(v, c["K"], c["dist"], c["T_world_camera"], tuple(c["image_size"])) for v, c in meta["views"].items()}
    views = sorted(cams)[:2]
    masks: dict[int, dict[str, np.ndarray]] = {}
    for r in pq.read_table(store_dir / "artifacts" / demo / "object_capsule.reference_masks" / f"{key}.parquet").to_pylist():
        if r["mask_rle"] is not None:
            masks.setdefault(r["candidate"], {})[r["view"]] = rle.decode(r["mask_rle"], (r["mask_h"], r["mask_w"]))
    out = {}
    for k, ms in masks.items():
        if all(v in ms for v in views):
            scale = ms[views[0]].shape[0] / cams[views[0]].image_size[1]
            out[k] = triangulate_masks([cams[v] for v in views], [ms[v] for v in views], scale)[0]
    return out


def rows(store_dir: Path, corpus: Path) -> list[dict]:
    from object_model_bench import _latest_keys, true_objects
    from traj_bench import object_points

    from howtransfer.geometry import se3

    out = []
    for demo, keys in sorted(_latest_keys(store_dir).items()):
        if "object_capsule" not in keys:
            continue
        ann, objs = true_objects(corpus, demo)
        meta = json.loads((corpus / demo / "demo.json").read_text())
        n = np.asarray(meta["table"]["normal"], float)
        n, h = n / np.linalg.norm(n), float(meta["table"]["height"])
        tri = _triangulated(store_dir, demo, keys["object_capsule"], meta)
        for c in _candidates(store_dir, demo, keys["object_capsule"]):
            X = np.asarray(c["centroid_world"], float)
            row = {"demo": demo, "grasp_frame": int(c["grasp_frame"]), "reason": c["reason"], "airborne": bool(c["airborne"])}
            if c["candidate"] in tri and np.isfinite(X).all():
                row["centroid_moved_m"] = float(np.linalg.norm(X - tri[c["candidate"]]))
            if np.isfinite(X).all():
                row.update({"centroid_height_m": float(X @ n) - h, "radius_m": float(c["radius_m"]),
                            "old_clearance_m": float(X @ n) - h - float(c["radius_m"]),
                            "clearance_m": c.get("clearance_m")})
                if objs is not None and ann is not None:
                    best = None
                    for oid, poses in ann["objects"].items():
                        f = int(c["span_start"])
                        T = se3.from_pos_quat(np.asarray(poses[f][:3]), np.asarray(poses[f][3:]))
                        P = object_points(objs[oid], T, n=2000)
                        d = float(np.linalg.norm((P.mean(axis=0) - X) - ((P.mean(axis=0) - X) @ n) * n))
                        if best is None or d < best[0]:
                            best = (d, oid, P)
                    d, oid, P = best
                    z = P @ n - h
                    row.update({"object": oid, "kind": objs[oid].kind, "true_height_m": float(z.max() - z.min()),
                                "true_bottom_m": float(z.min()), "centroid_offset_m": d})
            out.append(row)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--store", default="/tmp/objects_out", help="a converted store (converted up to object_capsule when absent)")
    ap.add_argument("--corpus", default="/tmp/contact_bench/corpus", help="its corpus (rendered when absent: 44 demos, seed 9100)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    from object_model_bench import _prepare

    _prepare(Path(a.store), Path(a.corpus))
    rs = rows(Path(a.store), Path(a.corpus))
    if a.json:
        print(json.dumps(rs, indent=1))
        return
    cm = lambda x: "-" if x is None or not np.isfinite(x) else f"{100 * x:.1f}"  # noqa: E731
    from howtransfer.contact.config import ObjectCapsuleConfig

    margin = ObjectCapsuleConfig().rest_margin_m
    print(f"rest_margin_m {100 * margin:.1f} cm; heights over the table [cm]")
    print("| demo | t_g | reason | nearest true object (kind, height, bottom) | centroid's offset | centroid h | r | old: h − r | stored clearance | centroid moved |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rs:
        if "old_clearance_m" not in r:
            print(f"| {r['demo']} | {r['grasp_frame']} | {r['reason'] or 'bound'} | | | | | | | |")
            continue
        obj = f"{r.get('object', '?')} ({r.get('kind', '?')}, {cm(r.get('true_height_m'))}, {cm(r.get('true_bottom_m'))})"
        print(f"| {r['demo']} | {r['grasp_frame']} | {r['reason'] or 'bound'} | {obj} | {cm(r.get('centroid_offset_m'))} | {cm(r['centroid_height_m'])} "
              f"| {cm(r['radius_m'])} | {cm(r['old_clearance_m'])} | {cm(r['clearance_m'])} | {cm(r.get('centroid_moved_m'))} |")
    tri = [r for r in rs if "old_clearance_m" in r]
    reasons: dict[str, int] = {}
    for r in rs:
        reasons[r["reason"] or "bound"] = reasons.get(r["reason"] or "bound", 0) + 1
    print(f"\ncandidates: {len(rs)} ({', '.join(f'{k} {v}' for k, v in sorted(reasons.items()))}); triangulated: {len(tri)}, "
          f"over the margin by h − r: {sum(r['old_clearance_m'] > margin for r in tri)}")


if __name__ == "__main__":
    main()
