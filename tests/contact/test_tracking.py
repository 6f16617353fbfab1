"""The mask tracker: its optical flow is a function of its inputs only (cache semantics: the
same stage key must give the same artifact, whatever the thread ran before); it follows slow
motion and keeps an object at rest."""

import numpy as np
import pytest

from howtransfer.contact.config import ObjectCapsuleConfig, ObjectProposalsConfig
from howtransfer.contact.proposals import build_view_model
from howtransfer.contact.tracking import LOST, flow_step, track_view


def test_flow_does_not_depend_on_what_was_computed_before():
    rng = np.random.default_rng(0)
    a = (rng.random((60, 80)) * 255).astype(np.uint8)
    b = np.roll(a, 2, axis=1)
    roi = (0, 0, 80, 60)
    first = flow_step(a, b, roi, 96).copy()
    for shape in [(37, 91), (120, 96), (50, 64)]:  # other ROI sizes in between, as other demos would
        x = (rng.random(shape) * 255).astype(np.uint8)
        flow_step(x, np.roll(x, 1, axis=0), (0, 0, shape[1], shape[0]), 96)
    np.testing.assert_array_equal(flow_step(a, b, roi, 96), first)


TABLE = np.array((200, 170, 150), float)
OBJECT = np.array((30, 90, 200), float)


def _frame(rng, x0: float, size: int = 12, y0: int = 24) -> np.ndarray:
    """(60, 80, 3) uint8 noisy table with an object square whose left edge is at x0 [px]
    (sub-pixel: edge columns are blended by coverage)."""
    xs = np.arange(80)
    cover = np.clip(np.minimum(xs + 1, x0 + size) - np.maximum(xs, x0), 0, 1)
    col = np.zeros((60, 80))
    col[y0 : y0 + size] = cover
    img = TABLE * (1 - col[..., None]) + OBJECT * col[..., None] + rng.normal(0, 2, (60, 80, 3))
    return np.clip(img, 0, 255).astype(np.uint8)


def _track(frames, seed_mask):
    rng = np.random.default_rng(0)
    pcfg = ObjectProposalsConfig(scale=1.0)
    vm = build_view_model(np.clip(TABLE + rng.normal(0, 2, (60, 80, 3)), 0, 255).astype(np.uint8), None, None, pcfg, 1.0)
    T = len(frames)
    no_hand = [np.zeros((60, 80), bool)] * T
    return track_view("v", frames, no_hand, 0, seed_mask, vm, np.ones(T, bool), pcfg, ObjectCapsuleConfig())


def _square(x0: int, size: int = 12, y0: int = 24) -> np.ndarray:
    m = np.zeros((60, 80), bool)
    m[y0 : y0 + size, x0 : x0 + size] = True
    return m


def _cx(mask: np.ndarray) -> float:
    return float(np.nonzero(mask)[1].mean())


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_slow_motion_is_followed_though_no_two_frames_differ_much(seed):
    # 0.05 px per frame changes the edge pixels by ~8 gray levels per frame, under the still
    # test's level: the track must compare with the last tracked frame, not the previous one
    rng = np.random.default_rng(seed)
    v = 0.05
    frames = [_frame(rng, 20 + v * t) for t in range(121)]
    tr = _track(frames, _square(20))
    assert abs(_cx(tr.masks[-1]) - (20 + v * 120 + 5.5)) <= 1.0
    assert all(s != LOST for s in tr.state)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_object_at_rest_keeps_its_mask_and_zero_motion(seed):
    rng = np.random.default_rng(seed)
    frames = [_frame(rng, 20) for _ in range(30)]
    tr = _track(frames, _square(20))
    for m in tr.masks:
        np.testing.assert_array_equal(m, _square(20))
    np.testing.assert_allclose(tr.obj_flow[1:], 0.0, atol=0.05)
