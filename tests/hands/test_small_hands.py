"""Small hands in rendered 1280x720 frames (issue 14): a hand ~45 px wide is found through a
region of interest around where it should be, where the full frame misses it. Skips visibly
without the MediaPipe model."""

import os

import numpy as np
import pytest
from hands import real_corpus

from howtransfer.hands.config import Hands2DConfig

MODEL = real_corpus.REPO / ".cache" / "models" / "hand_landmarker.task"


def test_a_small_hand_gets_a_wide_region_and_a_large_one_the_tight_region():
    cfg = Hands2DConfig()
    small = np.array([600.0, 300.0, 660.0, 350.0])  # 60 px in a 1280 px frame: under roi_small_frac x 1280
    large = np.array([600.0, 300.0, 760.0, 420.0])  # 160 px
    assert cfg.region_scale(small, (1280, 720)) == cfg.roi_scale
    assert cfg.region_scale(large, (1280, 720)) == cfg.roi_scale_large
    assert cfg.region_scale(small, (640, 480)) == cfg.roi_scale_large  # 60 px is large at 640x480
    assert cfg.roi_scale > cfg.roi_scale_large
    tuned = Hands2DConfig(roi_scale=4.0, roi_scale_large=2.0)
    assert (tuned.region_scale(small, (1280, 720)), tuned.region_scale(large, (1280, 720))) == (4.0, 2.0)
    # small hands get the retry region too, large ones not
    assert cfg.region_scales(small, (1280, 720)) == (cfg.roi_scale, cfg.roi_retry_scale)
    assert cfg.region_scales(large, (1280, 720)) == (cfg.roi_scale_large,)
    assert Hands2DConfig(roi_retry_scale=None).region_scales(small, (1280, 720)) == (cfg.roi_scale,)


def test_wide_regions_only_in_views_that_expect_small_hands():
    """A view whose calibration expects large hands (a 640x480 close-up) keeps the tight region for
    a box that is small for a frame (a fist, a partial hand); a far view expecting ~100 px hands
    in 1280x720 gets the wide one; without a work area the box alone decides."""
    cfg = Hands2DConfig()
    box = np.array([300.0, 200.0, 340.0, 240.0])  # 40 px
    assert cfg.region_scales(box, (640, 480), expected_px=120.0) == (cfg.roi_scale_large,)
    assert cfg.region_scale(box, (1280, 720), expected_px=100.0) == cfg.roi_scale
    assert cfg.region_scale(box, (640, 480)) == cfg.roi_scale
    assert Hands2DConfig(roi_wide_expected=None).region_scale(box, (640, 480), expected_px=120.0) == cfg.roi_scale


def _rendered(seed: int, index: int, family: str, step: int):
    """Every ``step``-th frame of a synthetic demo at 1280x720 with the cameras 2.0-2.4 m away
    (palm ~45 px): [(frame, {view: rgb}, {view: (21, 2) true keypoints})] where the hand is visible."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    from howtransfer.synth import SynthConfig, generate_demo, render

    d = generate_demo(seed, index, family, SynthConfig(image_size=(1280, 720), camera_distance_m=(2.0, 2.4)))
    vis = {v: d.visible[v].mean(axis=1) >= 0.5 for v in d.cameras}
    want = {i for i in range(0, d.n_frames, step) if all(vis[v][i] for v in d.cameras)}
    with render.SceneRenderer(d.scene) as r:
        return [(i, rgb, {v: d.keypoints_2d_clean[v][i] for v in d.cameras})
                for i, rgb, _ in render.frames(r, (s for s in d._states() if s[0] in want), False)]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 2])
def test_a_small_rendered_hand_is_found_in_a_region_around_it_not_in_the_full_frame(seed):
    """The second pass's region detector, searched around a box a few px off the hand (a
    neighbouring frame's), finds the small hand of a pick-and-place (the fist around the object
    included) within 15 px in most frames; the full frame (the palm detector sees the hand ~9 px
    wide) in far fewer."""
    from howtransfer.hands.mediapipe_backend import RegionDetector, detect_hands_image

    if not MODEL.is_file():
        pytest.skip(f"MediaPipe hand model not installed at {MODEL}: run `make models`")
    frames = _rendered(seed, 0, "pick_place", 8)
    assert len(frames) >= 10

    def within(ds, k):
        return any(np.median(np.linalg.norm(d.keypoints_2d - k, axis=-1)) < 15.0 for d in ds)

    full, region, n = 0, 0, 0
    cfg = Hands2DConfig(hand="auto")
    with RegionDetector(cfg, model_asset_path=str(MODEL)) as detect:
        for i, rgb, kp in frames:
            for v, k in kp.items():
                assert np.ptp(k[[0, 5, 9, 13, 17], 0]) < 70  # a small hand: the palm well under 70 px wide
                box = np.array([k[:, 0].min(), k[:, 1].min(), k[:, 0].max(), k[:, 1].max()]) + [8.0, -6.0, 8.0, -6.0]
                found = detect(rgb[v], box, i, 0)
                assert all(d.frame == i and d.source == "gap" for d in found)
                region += within(found, k)
                full += within(detect_hands_image(rgb[v], cfg, model_asset_path=str(MODEL)), k)
                n += 1
    assert region / n >= 0.85, (region, full, n)
    assert full / n <= region / n - 0.2, (region, full, n)
