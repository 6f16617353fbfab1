"""Hand-stage figures: MediaPipe frames/s per view, wrist_track s / 1000 frames, accuracy.

    .venv/bin/python bench/hands_bench.py [--frames 150] [--no-mediapipe]

1. hands_2d: MediaPipe HandLandmarker (VIDEO mode) frames/s per view on the real two-view
   recording ../shared/data/real/handpose3d_two_view (720x720), first ``--frames`` frames;
2. wrist_track: CPU seconds per 1000 frames (tests/hands/hand_sim.py scene);
3. accuracy with the default simulated detector: position RMSE [mm], median rotation error
   [deg], jitter ratio raw / smoothed, on the hand_sim scene and on the synthetic corpus
   generator's default demos (howtransfer.synth), for the stage defaults, the paper-literal
   smoother (root joint, constant acceleration) and ``measurement_noise_translation=1e-4``.
   The pipeline-level figures of issue 4 are in bench/hands_accuracy_bench.py.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]

from hands import real_corpus  # noqa: E402
from hands.hand_sim import simulate_detections, trajectory  # noqa: E402

from howtransfer.evaluation.hands import HandsEvalInput, evaluate_hands  # noqa: E402
from howtransfer.geometry import se3  # noqa: E402
from howtransfer.hands.active_hand import select_active_hand  # noqa: E402
from howtransfer.hands.config import Hands2DConfig, WristTrackConfig  # noqa: E402
from howtransfer.hands.reconstruct import reconstruct_wrist_track  # noqa: E402
from howtransfer.hands.types import HandDetection  # noqa: E402

CONFIGS = {
    "stage defaults": WristTrackConfig(),  # paper Q, R; palm_fit; constant-snap model
    "paper-literal": WristTrackConfig(wrist_estimate="root_joint", motion_model="constant_acceleration"),
    "palm_fit + R_t=1e-4": WristTrackConfig(wrist_estimate="palm_fit", measurement_noise_translation=1e-4),
}


def bench_mediapipe(n_frames: int) -> None:
    from howtransfer.hands.mediapipe_backend import detect_hands_mediapipe

    model = REPO / ".cache" / "models" / "hand_landmarker.task"
    if not model.is_file() or not real_corpus.HANDPOSE3D.is_dir():
        print(f"hands_2d mediapipe: skipped (model {model.is_file()}, real data {real_corpus.HANDPOSE3D.is_dir()})")
        return
    for i, view in enumerate(real_corpus.VIEWS):
        frames = list(real_corpus.read_video_rgb(real_corpus.HANDPOSE3D / "media" / f"cam{i}_test.mp4", n_frames))
        t0 = time.perf_counter()
        dets = list(detect_hands_mediapipe(iter(frames), 30.0, Hands2DConfig(), model_asset_path=str(model)))
        dt = time.perf_counter() - t0
        print(f"hands_2d mediapipe {view}: {len(frames) / dt:.1f} frames/s (720x720, {len(frames)} frames, "
              f"{len({d.frame for d in dets})} with a hand, incl. model load)")


def bench_speed() -> None:
    scene = trajectory(1000, seed=11)
    _, views = select_active_hand(simulate_detections(scene, seed=12), 1000, "right", 150.0)
    cams = {c.name: c for c in scene.cameras}
    for name, cfg in CONFIGS.items():
        best = min(_timed(views, cams, cfg) for _ in range(3))
        print(f"wrist_track ({name}): {best:.2f} s CPU per 1000 frames")


def _timed(views, cams, cfg) -> float:
    t0 = time.process_time()
    reconstruct_wrist_track(views, cams, 30.0, cfg)
    return time.process_time() - t0


def _row(label: str, r: dict) -> str:
    p, q, j = r["position_rmse_mm"], r["rotation_median_deg"], r["jitter"]
    return (f"  {label:24s} pos RMSE {p['raw']:6.2f} -> {p['smoothed']:6.2f} mm   rot median {q['raw']:5.2f} -> "
            f"{q['smoothed']:5.2f} deg   jitter / {j['raw'] / j['smoothed']:5.1f}")


def _input(views, wt, T_world_wrist, mask=None) -> HandsEvalInput:
    p, q = se3.to_pos_quat(T_world_wrist)
    gt = np.concatenate([p, q], 1)
    if mask is not None:
        gt[~mask] = np.nan
    return HandsEvalInput({v: vh.detected for v, vh in views.items()}, wt.reproj_err_px, wt.pos_raw, wt.pos,
                          wt.quat_xyzw_raw, wt.quat_xyzw, gt)


def bench_accuracy() -> None:
    print("accuracy, hand_sim scene (sigma 2.5 px, 5 % dropout, 4 gross frames per view), 4 x 600 frames:")
    for name, cfg in CONFIGS.items():
        demos = {}
        for seed in range(4):
            scene = trajectory(600, seed=seed)
            _, views = select_active_hand(simulate_detections(scene, seed=seed + 10), 600, "right", 150.0)
            wt = reconstruct_wrist_track(views, {c.name: c for c in scene.cameras}, 30.0, cfg)
            demos[f"sim{seed}"] = _input(views, wt, scene.T_world_wrist_seq)
        print(_row(name, evaluate_hands(demos)["overall"]))
    try:
        from howtransfer.synth import TASK_FAMILIES, SynthConfig, generate_demo
    except ImportError as exc:
        print(f"synthetic corpus generator unavailable: {exc}")
        return
    print("accuracy, synthetic corpus generator defaults (seed 0, one demo per task family), overall:")
    gen = [generate_demo(0, i, fam, SynthConfig()) for i, fam in enumerate(TASK_FAMILIES)]
    for name, cfg in CONFIGS.items():
        all_frames, measured_only = {}, {}
        for d in gen:
            dets = {v: [HandDetection(int(f), float(s), det.handedness, k.reshape(21, 2).astype(float))
                        for f, s, k in zip(det.frame, det.score, det.keypoints_2d, strict=True)]
                    for v, det in d.detections.items()}
            label, views = select_active_hand(dets, d.n_frames, "right", 150.0)
            wt = reconstruct_wrist_track(views, d.cameras, d.fps, cfg, handedness=label)
            all_frames[d.demo_id] = _input(views, wt, d.T_world_wrist)
            measured_only[d.demo_id] = _input(views, wt, d.T_world_wrist, wt.measured)
        print(_row(name + ", all valid", evaluate_hands(all_frames)["overall"]))
        print(_row(name + ", measured", evaluate_hands(measured_only)["overall"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--no-mediapipe", action="store_true")
    args = ap.parse_args()
    if not args.no_mediapipe:
        bench_mediapipe(args.frames)
    bench_speed()
    bench_accuracy()


if __name__ == "__main__":
    main()
