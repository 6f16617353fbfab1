"""Single-view wrist error (issue 14): frames one view sees vs frames both views see.

    .venv/bin/python bench/hands_mono_bench.py [--demos 11] [--seed 9200] [--occluder 1.2] [--real]

1. Synthetic stress corpus, no rendering needed (howtransfer.synth with ``occluder_s``: a panel hides
   the hand from one view for ``--occluder`` s inside the longest grasp; one demo per family; the
   simulated detector with its metric 3D hand keypoints, ``keypoints_3d_hand``): wrist position
   error of the smoothed track [mm] against the ground truth, median / p90, in the frames measured
   in stereo, in the single-view frames, and over the occluded windows whatever measured them, for
   ``wrist_track.single_view=false`` (the paper: interpolate), the default (``mono_pose=palm``), the
   default without smoothing the view's 2D keypoints before the solve, and ``mono_pose=hand``; the
   same corpus without the occluder (single-view frames from dropouts).
2. ``--real``: the handpose3d two-view recording (../shared) with MediaPipe; 1 s windows (every
   2 s) cut out of one view, the other view alone measures them; error against the full stereo
   track in those windows (calibration units: the recording's calibration is ~4.4x too small,
   so multiply by ~4.4 for millimetres).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]

import numpy as np  # noqa: E402

from howtransfer.hands.active_hand import select_active_hand  # noqa: E402
from howtransfer.hands.config import WristTrackConfig  # noqa: E402
from howtransfer.hands.reconstruct import reconstruct_wrist_track  # noqa: E402
from howtransfer.hands.types import HandDetection  # noqa: E402
from howtransfer.synth import TASK_FAMILIES, SynthConfig, generate_demo  # noqa: E402

CONFIGS = {
    "interpolate (single_view=false)": WristTrackConfig(single_view=False),
    "mono, palm (default)": WristTrackConfig(),
    "mono, palm, 2D not smoothed first (mono_keypoint_smooth_s=0)": WristTrackConfig(mono_keypoint_smooth_s=0.0),
    "mono, detector hand (mono_pose=hand)": WristTrackConfig(mono_pose="hand"),
}


def _views(d):
    dets = {v: [HandDetection(int(f), float(s), det.handedness, k.reshape(21, 2).astype(float),
                              bbox=b.astype(float), keypoints_3d_hand=k3.reshape(21, 3).astype(float))
                for f, s, k, b, k3 in zip(det.frame, det.score, det.keypoints_2d, det.bbox, det.keypoints_3d_hand,
                                          strict=True)]
            for v, det in d.detections.items()}
    return select_active_hand(dets, d.n_frames, "right", 150.0, relabel_tracks=True)


def _fmt(e) -> str:
    e = np.asarray(e)
    return "-" if len(e) == 0 else f"{np.median(e):5.1f} / {np.percentile(e, 90):5.1f} (n {len(e)})"


def synthetic(n: int, seed: int, occluder: float) -> None:
    for occ in (occluder, 0.0):
        demos = [generate_demo(seed, i, TASK_FAMILIES[i % len(TASK_FAMILIES)], SynthConfig(occluder_s=occ))
                 for i in range(n)]
        print(f"\nsynthetic, seed {seed}, {n} demos, occluder {occ} s: smoothed wrist error [mm] median / p90")
        print("| wrist_track | stereo frames | single-view frames | occluded windows (all frames) | raw single-view |")
        print("|---|---|---|---|---|")
        for name, cfg in CONFIGS.items():
            st, mo, win, raw = [], [], [], []
            for d in demos:
                label, views = _views(d)
                wt = reconstruct_wrist_track(views, d.cameras, d.fps, cfg, handedness=label)
                gt = d.T_world_wrist[:, :3, 3]
                e = 1000 * np.linalg.norm(wt.pos - gt, axis=1)
                er = 1000 * np.linalg.norm(wt.pos_raw - gt, axis=1)
                src = np.array([str(s) for s in wt.source])
                st += list(e[src == "stereo"])
                m = np.char.startswith(src, "mono:")
                mo += list(e[m])
                raw += list(er[m])
                if d.occluder:
                    a, b = d.occluder["frames"]
                    w = np.zeros(d.n_frames, bool)
                    w[a:b + 1] = True
                    win += list(e[w & wt.valid])
            print(f"| {name} | {_fmt(st)} | {_fmt(mo)} | {_fmt(win)} | {_fmt(raw)} |")


def real() -> None:
    from hands import real_corpus

    from howtransfer.hands.config import Hands2DConfig
    from howtransfer.hands.mediapipe_backend import detect_hands_mediapipe

    model = REPO / ".cache" / "models" / "hand_landmarker.task"
    if not model.is_file() or not real_corpus.HANDPOSE3D.is_dir():
        print("\nreal: skipped (needs `make models` and ../shared/data/real/handpose3d_two_view)")
        return
    cams = real_corpus.cameras()
    dets = {}
    for i, view in enumerate(real_corpus.VIEWS):
        frames = list(real_corpus.read_video_rgb(real_corpus.HANDPOSE3D / "media" / f"cam{i}_test.mp4"))
        dets[view] = list(detect_hands_mediapipe(iter(frames), 30.0, Hands2DConfig(hand="auto"),
                                                 model_asset_path=str(model)))
    T = len(frames)
    label, views = select_active_hand(dets, T, "auto", 150.0, relabel_tracks=True)
    ref = reconstruct_wrist_track(views, cams, 30.0, WristTrackConfig(single_view=False), handedness=label)
    gap = np.zeros(T, bool)
    for a in range(20, T - 40, 60):
        gap[a:a + 30] = True
    print("\nreal handpose3d, 1 s windows cut from one view: wrist vs the full stereo track, median / p90 "
          "[calibration units x 1000; x ~4.4 for mm]")
    print("| wrist_track | cam1 cut (cam0 alone) | cam0 cut (cam1 alone) |")
    print("|---|---|---|")
    for name, cfg in CONFIGS.items():
        cells = []
        for hide in ("cam1", "cam0"):
            v2 = {**views, hide: replace(views[hide], detected=views[hide].detected & ~gap)}
            wt = reconstruct_wrist_track(v2, cams, 30.0, cfg, handedness=label)
            sel = gap & ref.measured
            cells.append(_fmt(1000 * np.linalg.norm(wt.pos[sel] - ref.pos[sel], axis=1)))
        print(f"| {name} | {cells[0]} | {cells[1]} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=len(TASK_FAMILIES))
    ap.add_argument("--seed", type=int, default=9200)
    ap.add_argument("--occluder", type=float, default=1.2)
    ap.add_argument("--real", action="store_true")
    a = ap.parse_args()
    synthetic(a.demos, a.seed, a.occluder)
    if a.real:
        real()


if __name__ == "__main__":
    import tempfile

    from flows.output import native_stderr_to_log

    with native_stderr_to_log(Path(tempfile.gettempdir()) / "howtransfer-hands_mono_bench.log"):  # MediaPipe's C++ INFO lines
        main()
