"""Small hands (issue 14): MediaPipe detection rate per view, full frame vs regions of interest.

    MUJOCO_GL=egl .venv/bin/python bench/hands_small_bench.py [--demos 3] [--size 1280x720] [--distance 2.0,2.4]

Renders synthetic demos (howtransfer.synth, seed 0, one per family in order) with the cameras
``--distance`` m from the work area, so that at 1280x720 the palm (wrist and knuckles) is about
45 px wide, and runs the MediaPipe backend on both views with ``hands_2d.roi=off``, ``auto``, and
``auto`` followed by the second pass on missed frames (``hands_2d.gap_fill``, gapfill.py;
``--gap-clahe`` and ``--gap-min-confidence`` add its relaxed variants)
(work area from the calibration and the table plane, tasks/hands.py), then the active-hand choice
(right hand, labels made consistent along tracks). Per view: the share of frames in which the
hand is visible (>= half of its keypoints unoccluded and inside the image) with a detection within
15 px of it (median keypoint error against the true projection, any label), the share kept as
the active right hand (labels voted along each view's tracks; and also across the views with the
cameras, ``hands_2d.relabel_views``, the default), and milliseconds per frame, wall and this
process's CPU (``time.process_time``, all threads; one process, rendering excluded). Needs `make models`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from howtransfer.hands.active_hand import select_active_hand  # noqa: E402
from howtransfer.hands.config import Hands2DConfig  # noqa: E402
from howtransfer.hands.gapfill import fill_views  # noqa: E402
from howtransfer.hands.mediapipe_backend import RegionDetector, detect_hands_mediapipe  # noqa: E402
from howtransfer.hands.roi import work_area  # noqa: E402
from howtransfer.synth import TASK_FAMILIES, SynthConfig, generate_demo  # noqa: E402

MODEL = REPO / ".cache" / "models" / "hand_landmarker.task"
PALM = [0, 5, 9, 13, 17]  # wrist and the four knuckles
MODES = ("off", "auto", "gap")  # full frame; regions of interest; regions + the second pass on missed frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=3)
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--distance", default="2.0,2.4")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gap-clahe", action="store_true", help="second pass: also a CLAHE variant (hands_2d.gap_clahe)")
    ap.add_argument("--gap-min-confidence", type=float, default=None, help="second pass: hands_2d.gap_min_confidence")
    ap.add_argument("--gap-scale", type=float, default=None, help="second pass: hands_2d.gap_scale (region / box)")
    args = ap.parse_args()
    if not MODEL.is_file():
        sys.exit(f"MediaPipe model missing at {MODEL}: run `make models`")
    W, H = (int(x) for x in args.size.split("x"))
    lo, hi = (float(x) for x in args.distance.split(","))
    cfg = SynthConfig(image_size=(W, H), camera_distance_m=(lo, hi))
    tot: dict[tuple[str, str], list] = {}
    for i in range(args.demos):
        fam = TASK_FAMILIES[i % len(TASK_FAMILIES)]
        d = generate_demo(args.seed, i, fam, cfg)
        frames = {v: [] for v in d.cameras}
        for _, rgb, _ in d.frames():
            for v in rgb:
                frames[v].append(rgb[v])
        areas = work_area(d.cameras, [0.0, 0.0, 1.0], 0.0)
        palm = {v: np.median(np.ptp(d.keypoints_2d_clean[v][:, [0, 5, 9, 13, 17], 0], axis=1)) for v in d.cameras}
        dets, ms, cpu = {}, {}, {}  # "gap" starts from "auto"'s detections and times
        for mode in MODES:
            if mode == "gap":  # the second pass on the regions' detections (hands_2d.gap_fill=auto)
                hc = Hands2DConfig(gap_clahe=args.gap_clahe, gap_min_confidence=args.gap_min_confidence,
                                   gap_scale=args.gap_scale)
                t0, c0 = time.perf_counter(), time.process_time()
                with RegionDetector(hc, model_asset_path=str(MODEL)) as rd:
                    dets = fill_views(dets, {v: (lambda fs=frames[v]: enumerate(fs)) for v in d.cameras}, d.cameras,
                                      "right", {v: rd.view((areas.get(v) or (None, None))[1]) for v in d.cameras},
                                      memory=hc.gap_memory, patience=hc.gap_patience,
                                      skip_gaps=hc.gap_skip_frames(d.fps), factors=hc.gap_depth_factors,
                                      small_px={v: hc.small_hand_px(c.image_size) for v, c in d.cameras.items()},
                                      n_variants=len(rd.variants), n_frames=d.n_frames)
                extra = 1000 * (time.perf_counter() - t0) / (d.n_frames * len(d.cameras))
                extra_cpu = 1000 * (time.process_time() - c0) / (d.n_frames * len(d.cameras))
                ms = {v: ms[v] + extra for v in d.cameras}
                cpu = {v: cpu[v] + extra_cpu for v in d.cameras}
            else:
                hc = Hands2DConfig(roi=mode)
                dets, ms, cpu = {}, {}, {}
                for v in d.cameras:
                    t0, c0 = time.perf_counter(), time.process_time()
                    dets[v] = list(detect_hands_mediapipe(enumerate(frames[v]), d.fps, hc, model_asset_path=str(MODEL),
                                                          work_area=areas.get(v)))
                    ms[v] = 1000 * (time.perf_counter() - t0) / d.n_frames
                    cpu[v] = 1000 * (time.process_time() - c0) / d.n_frames
            _, views = select_active_hand(dets, d.n_frames, "right", hc.track_gate_px, relabel_tracks=True)
            _, views_x = select_active_hand(dets, d.n_frames, "right", hc.track_gate_px, relabel_tracks=True,
                                            cameras=d.cameras)
            for v, vh in views.items():
                vis = d.visible[v].mean(axis=1) >= 0.5
                found = np.zeros(d.n_frames, bool)  # the hand found, whatever its label
                palm_ok = np.zeros(d.n_frames, bool)  # ... judged on the wrist and 4 knuckles only
                anyd = np.zeros(d.n_frames, bool)  # a hand returned at all, however far off
                anyd[[x.frame for x in dets[v]]] = True
                for x in dets[v]:
                    err = np.linalg.norm(x.keypoints_2d - d.keypoints_2d_clean[v][x.frame], axis=-1)
                    found[x.frame] |= np.median(err) < 15.0
                    palm_ok[x.frame] |= np.median(err[PALM]) < 15.0
                if mode == "gap":  # what the second pass added: how many, and how many are within 15 px
                    e2 = [np.median(np.linalg.norm(x.keypoints_2d - d.keypoints_2d_clean[v][x.frame], axis=-1))
                          for x in dets[v] if x.source == "gap"]
                    if e2:
                        print(f"{d.demo_id} {v:5s} second pass: {len(e2)} hands added, median error "
                              f"{np.median(e2):.1f} px, {np.mean(np.array(e2) < 15):.2f} within 15 px")
                row = (vis.sum(), (found & vis).sum(), (vh.detected & vis).sum(), ms[v] * d.n_frames, d.n_frames,
                       (views_x[v].detected & vis).sum(), (palm_ok & vis).sum(), (anyd & vis).sum(),
                       cpu[v] * d.n_frames)
                tot.setdefault((mode, v), []).append(row)
                print(f"{d.demo_id} {v:5s} palm {palm[v]:4.0f} px  roi={mode:4s}: hand found (within 15 px) in "
                      f"{row[1] / row[0]:.2f} of {row[0]} visible frames, as the right hand in {row[2] / row[0]:.2f}, "
                      f"{ms[v]:.1f} ms/frame; with labels across views (relabel_views) {row[5] / row[0]:.2f}; "
                      f"palm joints within 15 px {row[6] / row[0]:.2f}; any hand returned {row[7] / row[0]:.2f}")
    print(f"\n{args.demos} demos, {W}x{H}, cameras {lo}-{hi} m: share of the frames with the hand visible in which it is "
          "found within 15 px (in brackets: kept as the active right hand after the label vote per view's "
          "tracks / after the vote across views, relabel_views)\n")
    print("| view | full frame (roi=off, gap_fill=off) | regions (roi=auto, gap_fill=off) | regions + second pass "
          "(roi=auto, gap_fill=auto) | ms wall / frame off / auto / + second pass | ms CPU / frame |")
    print("|---|---|---|---|---|---|")
    for v in ("left", "right"):
        cells = []
        for mode in MODES:
            a = np.sum(tot[(mode, v)], axis=0)
            cells.append((a[1] / a[0], a[2] / a[0], a[3] / a[4], a[5] / a[0], a[6] / a[0], a[7] / a[0], a[8] / a[4]))
        print(f"| {v} | " + " | ".join(f"{c[0]:.2f} ({c[1]:.2f} / {c[3]:.2f}) [{c[4]:.2f}; {c[5]:.2f}]"
                                       for c in cells) + " | "
              + " / ".join(f"{c[2]:.1f}" for c in cells) + " | " + " / ".join(f"{c[6]:.1f}" for c in cells) + " |")
    print("\n[in square brackets: the hand found with its wrist and 4 knuckles within 15 px (median), whatever "
          "its fingers; then any hand returned, however far off]")


if __name__ == "__main__":
    import tempfile

    from flows.output import native_stderr_to_log

    with native_stderr_to_log(Path(tempfile.gettempdir()) / "howtransfer-hands_small_bench.log"):  # MediaPipe's C++ INFO lines
        main()
