"""The rest-test estimators tried for issue 12, session 12 (docs/RESULTS.md, "Session 12: object
binding of tall objects"), on synthetic two-view silhouettes of cylinders and boxes: the object's
lowest point over the table [cm] by

- old: the masks' triangulated centroid height − equivalent-disc radius;
- max: the highest of the two views' floors (the intersection; what object_capsule uses where no
  view is hidden by the hand);
- min: the lowest of them (the union);
- mincomp: the lowest, each pixel's height moved back by the narrower silhouette's half-width.

    .venv/bin/python bench/rest_variants.py
    .venv/bin/python bench/rest_variants.py --store /tmp/shared/s9100_ours --corpus /tmp/shared/c9100

With ``--store`` / ``--corpus``: the same estimators on every stored grasp candidate's two
reference masks (the hand region is not stored, so none of these leaves a hidden view out).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parent.parent), str(Path(__file__).resolve().parent.parent / "tests")]

from corpus_factory import orbit_camera  # noqa: E402

from howtransfer.contact.binding import MIN_RAY_AXIS_SIN, triangulate_masks  # noqa: E402
from howtransfer.geometry.camera import CameraModel  # noqa: E402

RIGS = [(60, 30, 110, 55), (20, 45, 80, 62), (150, 28, 200, 40), (-30, 35, 30, 50), (0, 50, 60, 70)]  # azimuth, elevation per view [deg]
SCALE = 0.5


def silhouette(cam: CameraModel, pts: np.ndarray) -> np.ndarray:
    uv = (cam.project(pts) + 0.5) * SCALE - 0.5
    m = np.zeros((int(480 * SCALE), int(640 * SCALE)), np.uint8)
    cv2.fillConvexPoly(m, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    return m.astype(bool)


def cylinder(base, radius, height) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)], axis=1)
    return np.concatenate([np.asarray(base) + ring, np.asarray(base) + ring + [0.0, 0.0, height]])


def box(base, half, yaw) -> np.ndarray:
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (0, 2)]) * np.asarray(half)
    return np.asarray(base) + corners @ R.T


def floors(cams, masks, X, n, q=2.0) -> dict[str, float]:
    per = []
    for cam, m in zip(cams, masks):
        ys, xs = np.nonzero(m)
        o, d = cam.ray_world(np.stack([(xs + 0.5) / SCALE - 0.5, (ys + 0.5) / SCALE - 0.5], axis=1))
        c = d @ n
        sin2 = 1 - c * c
        ok = sin2 >= MIN_RAY_AXIS_SIN**2
        d, c, sin2 = d[ok], c[ok], sin2[ok]
        w = o - X
        s = (w @ n - c * (d @ w)) / sin2
        u = np.cross(d, n)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        lat = u @ w
        per.append((s, np.abs(c) / np.sqrt(sin2), 0.5 * (np.percentile(lat, 100 - q) - np.percentile(lat, q))))
    h = float(X @ n)
    raw = [np.percentile(s, q) for s, _, _ in per]
    wmin = min(hw for _, _, hw in per)
    comp = [np.percentile(s + wmin * t, q) for s, t, _ in per]
    return {"max": h + max(raw), "min": h + min(raw), "mincomp": h + min(comp)}


def stored(store: Path, corpus: Path) -> None:
    import json

    import pyarrow.parquet as pq

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from object_model_bench import _latest_keys

    from howtransfer.contact import rle

    print("| demo | t_g | stored reason | old | max | min | mincomp |")
    print("|---|---|---|---|---|---|---|")
    for demo, keys in sorted(_latest_keys(store).items()):
        if "object_capsule" not in keys:
            continue
        meta = json.loads((corpus / demo / "demo.json").read_text())
        n = np.asarray(meta["table"]["normal"], float)
        n, h = n / np.linalg.norm(n), float(meta["table"]["height"])
        cams = {v: CameraModel(v, c["K"], c["dist"], c["T_world_camera"], tuple(c["image_size"])) for v, c in meta["views"].items()}
        views = sorted(cams)[:2]
        art = store / "artifacts" / demo
        cand = {r["candidate"]: r for r in pq.read_table(art / "object_capsule.interactions" / f"{keys['object_capsule']}.parquet").to_pylist()}
        masks: dict[int, dict] = {}
        for r in pq.read_table(art / "object_capsule.reference_masks" / f"{keys['object_capsule']}.parquet").to_pylist():
            if r["mask_rle"] is not None:
                masks.setdefault(r["candidate"], {})[r["view"]] = rle.decode(r["mask_rle"], (r["mask_h"], r["mask_w"]))
        for k, ms in sorted(masks.items()):
            if not all(v in ms for v in views):
                continue
            global SCALE
            SCALE = ms[views[0]].shape[0] / cams[views[0]].image_size[1]
            X, _gap, rs = triangulate_masks([cams[v] for v in views], [ms[v] for v in views], SCALE)
            f = floors([cams[v] for v in views], [ms[v] for v in views], X, n)
            print(f"| {demo} | {cand[k]['grasp_frame']} | {cand[k]['reason'] or 'bound'} | {100 * (X @ n - h - np.mean(rs)):.1f} | "
                  f"{100 * (f['max'] - h):.1f} | {100 * (f['min'] - h):.1f} | {100 * (f['mincomp'] - h):.1f} |")


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--store")
    ap.add_argument("--corpus")
    a = ap.parse_args()
    if a.store:
        stored(Path(a.store), Path(a.corpus))
        return
    n = np.array([0.0, 0.0, 1.0])
    objects = [("bottle 3x20 cm on the table", lambda: cylinder([0.02, -0.01, 0], 0.03, 0.20), 0.0),
               ("mug 4x9.4 cm held 10 cm up", lambda: cylinder([0, 0.01, 0.10], 0.04, 0.094), 0.10),
               ("mug held 7 cm up", lambda: cylinder([0, 0.01, 0.07], 0.04, 0.094), 0.07),
               ("lid 6x1.5 cm held 8 cm up", lambda: cylinder([0, 0, 0.08], 0.06, 0.015), 0.08),
               ("tool 20x2.4x1.2 cm lying", lambda: box([0, 0, 0], [0.10, 0.012, 0.006], 0.3), 0.0),
               ("box 6 cm on the table", lambda: box([0, 0, 0], [0.03, 0.03, 0.03], 0.7), 0.0)]
    print("| rig (az, el, az, el) | object | true bottom | old | max | min | mincomp |")
    print("|---|---|---|---|---|---|---|")
    for rig in RIGS:
        cams = [orbit_camera("left", rig[0], rig[1]), orbit_camera("right", rig[2], rig[3])]
        for name, pts, bottom in objects:
            masks = [silhouette(c, pts()) for c in cams]
            X, _gap, rs = triangulate_masks(cams, masks, SCALE)
            f = floors(cams, masks, X, n)
            print(f"| {rig} | {name} | {100 * bottom:.1f} | {100 * (X[2] - np.mean(rs)):.1f} | {100 * f['max']:.1f} | "
                  f"{100 * f['min']:.1f} | {100 * f['mincomp']:.1f} |")


if __name__ == "__main__":
    main()
