"""The hand stages on the shared real recordings (issue 14): detection, reprojection, coverage, T_board_wrist.

    .venv/bin/python bench/hands_real_bench.py [--out /tmp/hands_real] [--only handpose3d|caliscope] [--set KEY=VALUE]

Runs the real stages ``ingest -> calibration -> hands_2d -> wrist_track`` (MediaPipe, the default
config; ``hands_2d.hand=auto`` on caliscope, where the board is held in the left hand) on

- ``handpose3d_two_view`` (720x720, 30 fps, 378 frames; written as a CORPUS_FORMAT demo into --out
  by tests/hands/real_corpus.write_demo),
- ``caliscope_board_two_view`` (1280x720, 6 fps, 48 frames, wide-angle, dim, a hand holding a board),

and prints per recording: frames with the active hand per view, the median keypoint reprojection
error per view of the frames that view measured, the wrist track's coverage of the frames in which
at least one view sees the hand, what measured the frames (``source``), and the CPU time of
``hands_2d`` per view-frame (decode included; this process, ``time.process_time``). For caliscope
also the real-video wrist consistency figure: the wrist position in the board's frame
(T_board_wrist, board pose from annotations.json ``objects.charuco_board``) over the clip, as the
median distance from its median and the sd per board axis, over all frames and within the first
steady grip (frames 11-23; afterwards the grip slides along the board's edge). Each run starts from
an empty artifact store (--out is wiped per recording). Needs `make models` and ../shared.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]

import numpy as np  # noqa: E402
from hands import real_corpus  # noqa: E402

from schemas.config import build_config  # noqa: E402
from storage.store import ArtifactStore  # noqa: E402
from tasks.base import run_stage  # noqa: E402
from tasks.hands import HANDS_2D, WRIST_TRACK, view_hands_from_table  # noqa: E402
from tasks.ingest import CALIBRATION, INGEST  # noqa: E402
from tasks.inputs import rows  # noqa: E402

STAGES = (INGEST, CALIBRATION, HANDS_2D, WRIST_TRACK)
SCHEMAS = {s.name: s.schema for s in STAGES}
MODEL = REPO / ".cache" / "models" / "hand_landmarker.task"


def _run(corpus: Path, demo: str, store_dir: Path, overrides: list[str]):
    shutil.rmtree(store_dir, ignore_errors=True)
    store = ArtifactStore(str(store_dir))
    config = build_config({}, overrides)
    done, cpu = {}, {}
    for s in STAGES:
        c0 = time.process_time()
        done[s.name] = run_stage(s, demo, corpus=corpus, store=store, config=config,
                                 upstream={i: done[i] for i in s.inputs}, schemas=SCHEMAS)
        cpu[s.name] = time.process_time() - c0
    return store, done, cpu


def report(name: str, corpus: Path, demo: str, store_dir: Path, overrides: list[str]) -> dict:
    store, res, cpu = _run(corpus, demo, store_dir, overrides)
    print(f"\n## {name} ({demo}; --set {' '.join(overrides) or '(defaults)'})")
    for s, r in res.items():
        if not r.ok():
            print(f"{s}: {r.status} {r.error}")
            return {}
    hands = store.load(demo, "hands_2d", res["hands_2d"].key, HANDS_2D.schema)
    meta = hands.schema.metadata or {}
    views = view_hands_from_table(hands)
    track = store.load(demo, "wrist_track", res["wrist_track"].key, WRIST_TRACK.schema).sort_by("frame")
    tmeta = track.schema.metadata or {}
    names = json.loads(tmeta.get(b"views", b"[]"))
    n = track.num_rows
    valid = np.asarray(track.column("valid").to_pylist())
    src = [s or "-" for s in track.column("source").to_pylist()]
    rep = np.array([[np.nan if x is None else x for x in row] for row in track.column("reproj_err_px").to_pylist()])
    used = np.array(track.column("view_used").to_pylist(), bool)
    seen = np.zeros(n, bool)
    out = {"n": n}
    print(f"active hand {meta.get(b'active_hand', b'?').decode()}, {n} frames; hands_2d CPU "
          f"{1000 * cpu['hands_2d'] / (n * len(views)):.1f} ms per view-frame (decode included), "
          f"roi_frames {meta.get(b'roi_frames', b'-').decode()}, gap_frames {meta.get(b'gap_frames', b'-').decode()}")

    print("| view | frames with the hand | median reprojection [px] (frames it measured) |")
    print("|---|---|---|")
    for i, v in enumerate(names):
        det = views[v].detected[:n]
        seen |= det
        e = rep[used[:, i], i]
        e = e[np.isfinite(e)]
        out[v] = (int(det.sum()), float(np.median(e)) if len(e) else float("nan"))
        print(f"| {v} | {det.sum()} / {n} ({det.mean():.1%}) | {out[v][1]:.2f} (n {len(e)}) |")
    if n <= 120:  # per frame, for short clips
        for v in names:
            print(f"{v:>6} detected {''.join('X' if x else '.' for x in views[v].detected[:n])}")
        print(f"{'track':>6} valid    {''.join('X' if x else '.' for x in valid)}")
    counts = {s: src.count(s) for s in ("stereo", *(f"mono:{v}" for v in names), "interpolated")}
    cov = valid[seen].mean() if seen.any() else float("nan")
    out.update(coverage=float(cov), seen=int(seen.sum()), valid=int(valid.sum()), source=counts)
    print(f"wrist track: {valid.sum()} / {n} frames valid; covers {valid[seen].sum()} / {seen.sum()} = {cov:.1%} of the "
          f"frames in which a view sees the hand; source {counts}; mono_metric {tmeta.get(b'mono_metric', b'').decode()!r}")
    return {**out, "track": track}


def caliscope_spread(track) -> None:
    p = real_corpus.wrist_in_board(rows(track, "wrist_pos", 3), real_corpus.board_poses())
    ok = np.isfinite(p).all(axis=1)
    print("T_board_wrist (smoothed wrist position in the board's frame) over the clip:")
    print("| frames | n | median distance from the median [mm] | p90 [mm] | sd per board axis x, y, z [mm] |")
    print("|---|---|---|---|---|")
    for label, sel in (("all valid", ok), ("first grip 11-23", ok & (np.arange(len(p)) >= 11) & (np.arange(len(p)) <= 23))):
        q = p[sel]
        d = 1000 * np.linalg.norm(q - np.median(q, axis=0), axis=1)
        sd = ", ".join(f"{x:.0f}" for x in 1000 * q.std(axis=0))
        print(f"| {label} | {sel.sum()} | {np.median(d):.1f} | {np.percentile(d, 90):.1f} | {sd} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/hands_real"))
    ap.add_argument("--only", choices=("handpose3d", "caliscope"))
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for both recordings (repeatable), e.g. hands_2d.roi_scale=3")
    a = ap.parse_args()
    if not MODEL.is_file():
        sys.exit(f"MediaPipe model missing at {MODEL}: run `make models`")
    if a.only in (None, "handpose3d"):
        if not real_corpus.HANDPOSE3D.is_dir():
            print(f"handpose3d: skipped ({real_corpus.HANDPOSE3D} is absent)")
        else:
            corpus = a.out / "handpose3d_corpus"
            if not (corpus / "handpose3d" / "demo.json").is_file():
                real_corpus.write_demo(corpus)
            report("handpose3d_two_view", corpus, "handpose3d", a.out / "handpose3d_artifacts", a.sets)
    if a.only in (None, "caliscope"):
        if not (real_corpus.CALISCOPE / real_corpus.CALISCOPE_DEMO).is_dir():
            print(f"caliscope: skipped ({real_corpus.CALISCOPE} is absent)")
        else:
            r = report("caliscope_board_two_view", real_corpus.CALISCOPE, real_corpus.CALISCOPE_DEMO,
                       a.out / "caliscope_artifacts", ["hands_2d.hand=auto", *a.sets])
            if r:
                caliscope_spread(r["track"])


if __name__ == "__main__":
    import tempfile

    from flows.output import native_stderr_to_log

    with native_stderr_to_log(Path(tempfile.gettempdir()) / "howtransfer-hands_real_bench.log"):  # MediaPipe's C++ INFO lines
        main()
