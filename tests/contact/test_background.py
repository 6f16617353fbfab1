"""The background model is the per-pixel median of the samples the actor does not cover (the
plain median where it covers every sample), whatever the values (0 and 255 included); the view
models object_proposals builds are reused by object_capsule only for the same inputs."""

import warnings
from types import SimpleNamespace

import numpy as np

from howtransfer.contact.config import ObjectProposalsConfig
from howtransfer.contact.proposals import background_model
from tasks import inputs as I


def _reference(frames, actors) -> np.ndarray:
    stack = np.stack(frames).astype(np.float64)
    act = np.stack(actors)[..., None].repeat(3, axis=-1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: the plain median below
        med = np.nanmedian(np.where(act, np.nan, stack), axis=0)
    med = np.where(act.all(axis=0), np.median(stack, axis=0), med)
    return np.clip(med, 0, 255).astype(np.uint8)


def test_masked_median_of_extreme_values_and_fully_covered_pixels():
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 24):
        h, w = 20, 30
        frames = [rng.choice(np.array([0, 1, 254, 255, 128], np.uint8), (h, w, 3)) for _ in range(n)]
        actors = [rng.random((h, w)) < 0.5 for _ in range(n)]
        actors[0][:4, :4] = True
        for a in actors:
            a[:2, :2] = True  # always covered: the plain median
        np.testing.assert_array_equal(background_model(frames, actors), _reference(frames, actors))


def test_view_models_are_reused_only_for_the_same_inputs():
    def ctx(demo, wrist_key):
        return SimpleNamespace(demo_id=demo, demo_dir=f"/c/{demo}",
                               upstream={"ingest": ("i", None), "calibration": ("c", None), "wrist_track": (wrist_key, None)})

    cfg = ObjectProposalsConfig()
    vm = SimpleNamespace(background=np.zeros((2, 2, 3), np.uint8), background_lab=np.zeros((2, 2, 3), np.float32),
                         table_bins=np.zeros((2, 2, 2), bool), off_plane=np.zeros((2, 2), bool))
    I.keep_view_models(ctx("d0", "w0"), cfg, {"left": vm})
    assert I.known_view_models(ctx("d0", "w0"), cfg)["left"] is vm
    assert not vm.background.flags.writeable  # shared between stages: never written
    assert I.known_view_models(ctx("d0", "w1"), cfg) is None  # another hand track
    assert I.known_view_models(ctx("d1", "w0"), cfg) is None  # another demo
    assert I.known_view_models(ctx("d0", "w0"), cfg.model_copy(update={"scale": 0.25})) is None
