"""Generate the default synthetic corpus, print timings, write a contact sheet PNG.

    MUJOCO_GL=egl .venv/bin/python bench/synth_bench.py [--demos 11] [--out DIR] [--docs]

Prints wall time, CPU time and frames rendered per second (both views counted), then draws a
few demos' frames (decoded back from the written videos) with the ground-truth keypoints
projected through demo.json's calibration: bench/out/contact_sheet.png (--docs: also
docs/contact_sheet.png, the README picture).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import av  # noqa: E402
import cv2  # noqa: E402
import numpy as np  # noqa: E402

from flows.sample_corpus import DEFAULT_DEMOS, sample_corpus  # noqa: E402
from howtransfer.geometry.camera import CameraModel  # noqa: E402
from howtransfer.synth.hand import BONES  # noqa: E402

PALM = ((0, 1), (0, 5), (0, 17), (5, 9), (9, 13), (13, 17))
SHEET_FAMILIES = ("pick_place", "pour", "lay_down", "tool_use", "multi_stage", "neg_close_air")
TILE = (400, 300)


def _frame(video: Path, index: int) -> np.ndarray:
    with av.open(str(video)) as c:
        for i, f in enumerate(c.decode(video=0)):
            if i == index:
                return f.to_ndarray(format="rgb24")
    raise IndexError(index)


def _draw(rgb: np.ndarray, uv: np.ndarray) -> np.ndarray:
    img = np.ascontiguousarray(rgb[..., ::-1])
    fin = np.isfinite(uv).all(axis=1)
    for a, b in BONES + PALM:
        if fin[a] and fin[b]:
            cv2.line(
                img,
                tuple(np.round(uv[a]).astype(int)),
                tuple(np.round(uv[b]).astype(int)),
                (60, 255, 60),
                1,
                cv2.LINE_AA,
            )
    for k in np.nonzero(fin)[0]:
        cv2.circle(
            img, tuple(np.round(uv[k]).astype(int)), 2, (0, 0, 255) if k else (255, 0, 0), -1, cv2.LINE_AA
        )
    return img


def contact_sheet(corpus: Path, demo_ids: list[str]) -> np.ndarray:
    """(rows * 300, 800, 3) BGR: per demo both views at a frame inside its first contact."""
    rows = []
    for demo_id in demo_ids:
        d = corpus / demo_id
        spec = json.loads((d / "demo.json").read_text())
        ann = json.loads((d / "annotations.json").read_text())
        n = len(ann["keypoints_3d"])
        if ann["contacts"]:
            f = (ann["contacts"][0][0] + ann["contacts"][0][1]) // 2
        else:  # negatives: the moment of most closure, or the middle
            f = int(np.argmax(ann["closure"])) if max(ann["closure"]) > 0.3 else n // 2
        f = min(f, n - 1)
        kp = np.asarray(ann["keypoints_3d"][f]).reshape(21, 3)
        tiles = []
        for view, v in spec["views"].items():
            cam = CameraModel(view, v["K"], v["dist"], v["T_world_camera"], tuple(v["image_size"]))
            img = cv2.resize(
                _draw(_frame(d / v["video"], f), cam.project(kp)), TILE, interpolation=cv2.INTER_AREA
            )
            state = "in contact" if any(a <= f <= b for a, b in ann["contacts"]) else "no contact"
            cv2.putText(
                img,
                f"{demo_id} {view} f{f} {state}",
                (6, 18),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
            tiles.append(img)
        rows.append(np.hstack(tiles))
    return np.vstack(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=DEFAULT_DEMOS)
    ap.add_argument("--out", type=Path, default=None, help="corpus folder (default: a temp folder, deleted)")
    ap.add_argument("--docs", action="store_true", help="also write docs/contact_sheet.png")
    args = ap.parse_args()
    tmp = None
    corpus = args.out
    if corpus is None:
        tmp = tempfile.mkdtemp(prefix="synth_bench_")
        corpus = Path(tmp) / "corpus"
    t0 = time.time()
    ids = sample_corpus(
        corpus,
        demos=args.demos,
        seed=0,
        progress=lambda i, n, d: print(f"  [{i}/{n}] {d} {time.time() - t0:.1f} s", flush=True),
    )
    wall = time.time() - t0
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    n_frames = sum(len(json.loads((corpus / i / "annotations.json").read_text())["closure"]) for i in ids)
    rendered = 2 * n_frames
    load = os.getloadavg()[0]
    print(f"default corpus: {len(ids)} demos, {n_frames} frames x 2 views, {n_frames / 30:.1f} s of video")
    print(
        f"wall {wall:.1f} s | worker CPU {ru.ru_utime + ru.ru_stime:.1f} s | {rendered / wall:.1f} frames rendered/s (both views) | load avg {load:.1f}"
    )
    fam_ids = [
        next(i for i in ids if i.endswith(f)) for f in SHEET_FAMILIES if any(i.endswith(f) for i in ids)
    ]
    sheet = contact_sheet(corpus, fam_ids)
    out = REPO / "bench" / "out"
    out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out / "contact_sheet.png"), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"contact sheet: {out / 'contact_sheet.png'}")
    if args.docs:
        shutil.copy(out / "contact_sheet.png", REPO / "docs" / "contact_sheet.png")
        print("copied to docs/contact_sheet.png")
    if tmp:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
