"""Speed of the MediaPipe hand stage (issue 14 item 4): milliseconds per view-frame, by part.

    .venv/bin/python bench/hands_speed_bench.py [--corpus DIR] [--demos 3] [--threads]

On the rendered videos of the default synthetic corpus (640x480, 30 fps; generated once into
.cache/corpora when absent), per view: decoding alone (PyAV, storage.video.iter_frames), then
decoding + MediaPipe HandLandmarker for several settings of hands_2d: num_hands 2 (before issue 14)
or 1 (the default now: in VIDEO mode the palm detector then runs only while no hand is tracked),
roi off / auto, and the default stage (num_hands 1, roi auto, then the second pass on missed frames,
``hands_2d.gap_fill``, both views of a demo, with the cameras and the work area from the table
plane, as tasks/hands.py runs them). CPU time of this process
(``time.process_time``) and wall time; one view at a time unless ``--threads`` (both views of a
demo in two threads, each with its own landmarker: wall time per view-frame). The machine's other
load shows in wall time, not in CPU time. Needs `make models`.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from howtransfer.hands.config import Hands2DConfig  # noqa: E402
from howtransfer.hands.mediapipe_backend import detect_hands_mediapipe  # noqa: E402
from storage.video import iter_frames  # noqa: E402

MODEL = REPO / ".cache" / "models" / "hand_landmarker.task"
SETTINGS = {
    "num_hands=2, roi=off (before)": Hands2DConfig(num_hands=2, roi="off"),
    "num_hands=2, roi=auto": Hands2DConfig(num_hands=2),
    "num_hands=1, roi=off": Hands2DConfig(num_hands=1, roi="off"),
    "num_hands=1, roi=auto, gap_fill=off": Hands2DConfig(num_hands=1),
}


def _videos(corpus: Path, n: int) -> list[tuple[Path, float]]:
    import json

    out = []
    for demo in sorted(p for p in corpus.iterdir() if (p / "demo.json").is_file())[:n]:
        meta = json.loads((demo / "demo.json").read_text())
        for v in meta["views"].values():
            out.append((demo / v["video"], float(meta["fps"])))
    return out


def _run(video: Path, fps: float, cfg: Hands2DConfig | None) -> tuple[int, float, float, int]:
    """(frames, cpu s, wall s, frames with a hand)."""
    c0, w0 = time.process_time(), time.perf_counter()
    if cfg is None:
        n = sum(1 for _ in iter_frames(video))
        return n, time.process_time() - c0, time.perf_counter() - w0, 0
    count = [0]

    def frames():
        for i, f in iter_frames(video):
            count[0] += 1
            yield i, f

    seen = {d.frame for d in detect_hands_mediapipe(frames(), fps, cfg, model_asset_path=str(MODEL))}
    return count[0], time.process_time() - c0, time.perf_counter() - w0, len(seen)


def _cameras(demo: Path) -> dict:
    import json

    import numpy as np

    from howtransfer.geometry.camera import CameraModel

    meta = json.loads((demo / "demo.json").read_text())
    return {v: CameraModel(v, np.array(c["K"]), np.array(c["dist"]), np.array(c["T_world_camera"]),
                           tuple(c["image_size"])) for v, c in meta["views"].items()}


def _run_gap(videos: list[tuple[Path, float]], cfg: Hands2DConfig) -> tuple[float, float, int, int]:
    """Both views of one demo as the stage runs them: the first pass per view, then the second
    pass on missed frames (hands_2d.gap_fill; it decodes a view again only when a frame misses).
    (cpu s, wall s, frames with a hand, region calls of the second pass)."""
    import json

    from howtransfer.hands.active_hand import choose_label
    from howtransfer.hands.gapfill import fill_views
    from howtransfer.hands.mediapipe_backend import RegionDetector
    from howtransfer.hands.roi import work_area

    c0, w0 = time.process_time(), time.perf_counter()
    cams = _cameras(videos[0][0].parent)
    table = json.loads((videos[0][0].parent / "demo.json").read_text()).get("table") or {}
    areas = work_area(cams, table.get("normal"), table.get("height"))  # as tasks/hands.py: tiles, region sizes
    paths = dict(zip(cams, videos, strict=True))
    dets = {v: list(detect_hands_mediapipe(iter_frames(p), fps, cfg, model_asset_path=str(MODEL),
                                           work_area=areas.get(v)))
            for v, (p, fps) in paths.items()}
    with RegionDetector(cfg, model_asset_path=str(MODEL)) as rd:
        out = fill_views(dets, {v: (lambda p=p: iter_frames(p)) for v, (p, _) in paths.items()}, cams,
                         choose_label(dets, cfg.hand), {v: rd.view((areas.get(v) or (None, None))[1]) for v in cams},
                         memory=cfg.gap_memory, patience=cfg.gap_patience,
                         skip_gaps=cfg.gap_skip_frames(videos[0][1]), factors=cfg.gap_depth_factors,
                         small_px={v: cfg.small_hand_px(c.image_size) for v, c in cams.items()},
                         n_variants=len(rd.variants))
        calls = rd.calls
    seen = sum(len({d.frame for d in ds}) for ds in out.values())
    return time.process_time() - c0, time.perf_counter() - w0, seen, calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", type=Path)
    ap.add_argument("--demos", type=int, default=3)
    ap.add_argument("--threads", action="store_true")
    a = ap.parse_args()
    if not MODEL.is_file():
        sys.exit(f"MediaPipe model missing at {MODEL}: run `make models`")
    if a.corpus is None:
        from flows.sample_corpus import default_corpus

        a.corpus = default_corpus(REPO / ".cache" / "corpora")
    vids = _videos(a.corpus, a.demos)
    dec = [_run(v, fps, None) for v, fps in vids]
    n_all = sum(r[0] for r in dec)
    dec_cpu = 1000 * sum(r[1] for r in dec) / n_all
    dec_wall = 1000 * sum(r[2] for r in dec) / n_all
    print(f"{len(vids)} videos, {n_all} view-frames from {a.corpus}")
    print(f"decode only: {dec_cpu:.1f} ms CPU, {dec_wall:.1f} ms wall per view-frame\n")
    print("| hands_2d setting | ms CPU / view-frame | ms wall / view-frame | frames with a hand |")
    print("|---|---|---|---|")
    for name, cfg in SETTINGS.items():
        if a.threads:
            res: list = [None] * len(vids)
            w0 = time.perf_counter()
            for k in range(0, len(vids), 2):
                ts = [threading.Thread(target=lambda j=j, r=res, c=cfg: r.__setitem__(j, _run(*vids[j], c)))
                      for j in range(k, min(k + 2, len(vids)))]
                for t in ts:
                    t.start()
                for t in ts:
                    t.join()
            wall = 1000 * (time.perf_counter() - w0) / n_all
        else:
            res = [_run(v, fps, cfg) for v, fps in vids]
            wall = 1000 * sum(r[2] for r in res) / n_all
        cpu = 1000 * sum(r[1] for r in res) / n_all
        hit = sum(r[3] for r in res) / n_all
        print(f"| {name} | {cpu:.1f} | {wall:.1f} | {hit:.2f} |")
    # the default stage: the settings above are its first pass; the second pass runs on the frames that miss
    cfg = Hands2DConfig()
    demos = [vids[k:k + 2] for k in range(0, len(vids), 2)]
    res = [_run_gap(d, cfg) for d in demos]
    cpu = 1000 * sum(r[0] for r in res) / n_all
    wall = 1000 * sum(r[1] for r in res) / n_all
    print(f"| num_hands=1, roi=auto, gap_fill=auto (default: + the second pass on missed frames) | {cpu:.1f} | "
          f"{wall:.1f} | {sum(r[2] for r in res) / n_all:.2f} |")
    print(f"(second pass: {sum(r[3] for r in res)} region calls in {n_all} view-frames)")
    print("\n(CPU and wall per view-frame include decoding once, the second pass decoding again where a frame "
          "misses; --threads: two views at a time, not for the second-pass row)")


if __name__ == "__main__":
    import tempfile

    from flows.output import native_stderr_to_log

    with native_stderr_to_log(Path(tempfile.gettempdir()) / "howtransfer-hands_speed_bench.log"):  # MediaPipe's C++ INFO lines
        main()
