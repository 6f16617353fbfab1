"""The real caliscope board recording (../shared, issue 14): a small, dim hand at 1280x720 in
wide-angle views, holding and turning a board. Skips visibly without the data or the model."""

from dataclasses import replace

import numpy as np
import pytest
from hands import real_corpus

from howtransfer.hands.config import Hands2DConfig, WristTrackConfig
from howtransfer.hands.reconstruct import reconstruct_wrist_track
from schemas.config import PipelineConfig
from storage.store import ArtifactStore
from tasks.base import COMPUTED, FAILED, StageContext, run_stage
from tasks.hands import HANDS_2D, WRIST_TRACK, view_hands_from_table
from tasks.ingest import CALIBRATION, INGEST
from tasks.inputs import rows

STAGES = (INGEST, CALIBRATION, HANDS_2D, WRIST_TRACK)
SCHEMAS = {s.name: s.schema for s in STAGES}
DEMO = real_corpus.CALISCOPE_DEMO


def _need():
    if not (real_corpus.CALISCOPE / DEMO).is_dir():
        pytest.skip(f"real data not available: {real_corpus.CALISCOPE} is absent")
    if not (real_corpus.REPO / ".cache" / "models" / "hand_landmarker.task").is_file():
        pytest.skip("MediaPipe hand model not installed: run `make models`")


def _run(tmp_path, hand):
    class Config(PipelineConfig):
        hands_2d: Hands2DConfig = Hands2DConfig(hand=hand)
        wrist_track: WristTrackConfig = WristTrackConfig()

    store = ArtifactStore(tmp_path / f"out_{hand}")
    done = {}
    for s in STAGES:
        done[s.name] = run_stage(s, DEMO, corpus=real_corpus.CALISCOPE, store=store, config=Config(),
                                 upstream={i: done[i] for i in s.inputs}, schemas=SCHEMAS)
    return store, done


@pytest.mark.real
@pytest.mark.slow
def test_caliscope_board_hand_is_tracked_in_both_views(tmp_path):
    _need()
    store, res = _run(tmp_path, "auto")  # the person holds the board in the left hand
    assert {r.status for r in res.values()} == {COMPUTED}, res
    hands = store.load(DEMO, "hands_2d", res["hands_2d"].key, HANDS_2D.schema)
    assert hands.schema.metadata[b"active_hand"] == b"left"
    views = view_hands_from_table(hands)
    seen = np.zeros(48, bool)
    for view, vh in views.items():
        print(f"{view}: hand detected in {vh.detected.sum()} / {vh.n_frames} frames")
        assert vh.detected.mean() >= 0.85, view  # frames 0-5 show no hand in either view
        # frame 7: the hand, plain in both views, moved too far since frame 6 for the first pass;
        # the second pass (hands_2d.gap_fill) finds it around frame 6's and frame 8's boxes
        assert vh.detected[6:9].all(), view
        seen |= vh.detected
    track = store.load(DEMO, "wrist_track", res["wrist_track"].key, WRIST_TRACK.schema).sort_by("frame")
    valid = np.asarray(track.column("valid").to_pylist())
    src = track.column("source").to_pylist()
    counts = {s: src.count(s) for s in ("stereo", "mono:left", "mono:right", "interpolated")}
    print(f"wrist track covers {valid.sum()} / 48 frames ({valid[seen].mean():.0%} of those a view sees); {counts}")
    assert valid[seen].mean() >= 0.95 and valid.mean() >= 0.8  # frames 0-5 show no hand in either view
    err = [e for row in track.column("reproj_err_px").to_pylist() for e in row if e == e]
    assert np.median(err) <= 5.0
    # the real-video wrist consistency figure: the wrist in the board's frame over the clip
    p = real_corpus.wrist_in_board(rows(track, "wrist_pos", 3), real_corpus.board_poses())
    ok = np.isfinite(p).all(axis=1)
    dev = np.linalg.norm(p[ok] - np.median(p[ok], axis=0), axis=1)
    print(f"T_board_wrist spread over {ok.sum()} frames: median {1000 * np.median(dev):.0f} mm, "
          f"sd per axis {np.round(1000 * p[ok].std(axis=0)).tolist()} mm")
    hold = slice(11, 24)  # the first steady grip (the grip then slides along the board's edge)
    hold_dev = np.linalg.norm(p[hold] - np.median(p[hold], axis=0), axis=1)
    print(f"  within the first grip (frames 11-23): median {1000 * np.median(hold_dev):.1f} mm")
    assert np.median(hold_dev) < 0.01

    # single-view frames: the right view blinded for 10 frames (1.7 s) of the grip, then for the whole clip
    cams = StageContext(DEMO, real_corpus.CALISCOPE, store, None,
                        {"calibration": (res["calibration"].key, CALIBRATION.schema)}).cameras()
    stereo = rows(track, "wrist_pos", 3)
    gap = np.zeros(48, bool)
    gap[25:35] = True
    for name, blind_frames, goal in (("frames 25-34", gap, 0.05), ("the whole clip", np.ones(48, bool), None)):
        blind = {**views, "right": replace(views["right"], detected=views["right"].detected & ~blind_frames)}
        wt = reconstruct_wrist_track(blind, cams, 6.0, WristTrackConfig(), handedness="left")
        mono = np.array([s == "mono:left" for s in wt.source]) & blind_frames
        d = np.linalg.norm(wt.pos[mono] - stereo[mono], axis=1)
        print(f"right view blinded in {name}: {mono.sum()} mono:left frames ({wt.mono_metric}), wrist vs the "
              f"stereo track median {1000 * np.median(d):.0f} mm, max {1000 * d.max():.0f} mm")
        assert wt.valid[views["left"].detected].mean() >= 0.9 and mono.sum() >= 0.8 * (blind_frames & seen).sum()
        if goal:
            assert np.median(d) < goal


@pytest.mark.real
@pytest.mark.slow
def test_caliscope_board_with_the_default_right_hand_is_a_result_or_a_reason(tmp_path):
    _need()
    store, res = _run(tmp_path, "right")
    # the board is held in the left hand; the person's right hand shows only in the last frames
    # of the left view: either that short track (single-view) or a hands.* reason, never a crash
    r = res["wrist_track"]
    assert r.status == COMPUTED or r.error["code"] in ("hands.none_detected", "upstream.failed"), r
    if r.status == FAILED or r.status != COMPUTED:
        assert res["hands_2d"].error is None or res["hands_2d"].error["code"] == "hands.none_detected"
        return
    track = store.load(DEMO, "wrist_track", r.key, WRIST_TRACK.schema)
    assert sum(track.column("valid").to_pylist()) <= 10
