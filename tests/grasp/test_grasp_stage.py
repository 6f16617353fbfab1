"""The grasps stage through the real stage mechanism on synthetic pick-and-place demos: every
contact segment gets a grasp at the object, and the propagated gripper moves with the
carried object (what the trajectory stages rely on). Three seeds, 320x240 renders,
precomputed detections."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from howtransfer.synth import SynthConfig, generate_demo  # noqa: E402
from schemas.config import build_config  # noqa: E402
from storage.corpus_writer import write_demo  # noqa: E402
from storage.store import ArtifactStore  # noqa: E402
from tasks.base import COMPUTED, run_stage  # noqa: E402
from tasks.registry import SCHEMAS, stages_until  # noqa: E402

CONFIG = build_config({}, ["hands_2d.backend=precomputed"])
SYNTH = SynthConfig(image_size=(320, 240), duration_s=(4.0, 5.0))


@pytest.mark.slow
@pytest.mark.parametrize("seed", (4211, 4212, 4213))
def test_each_segment_gets_a_grasp_that_moves_with_the_object(tmp_path, seed):
    demo = generate_demo(seed, 0, "pick_place", SYNTH)
    write_demo(demo, tmp_path / "corpus")
    store = ArtifactStore(str(tmp_path / "out"))
    done = {}
    for s in stages_until("grasps"):
        done[s.name] = run_stage(s, demo.demo_id, corpus=tmp_path / "corpus", store=store, config=CONFIG,
                                 upstream={i: done[i] for i in s.inputs}, schemas=SCHEMAS)
    assert done["grasps"].status == COMPUTED, done["grasps"].error
    segs = [(r["start"], r["end"]) for r in store.load(demo.demo_id, "contacts", done["contacts"].key, SCHEMAS["contacts"]).to_pylist()
            if r["kind"] == "contact"]
    rows = store.load(demo.demo_id, "grasps", done["grasps"].key, SCHEMAS["grasps"]).to_pylist()
    assert segs
    obj = demo.T_world_objects[demo.manipulated[0]][:, :3, 3]
    for k, (s, e) in enumerate(sorted(segs)):
        mode0 = [r for r in rows if r["segment"] == k and r["mode"] == 0]
        assert [r["frame"] for r in mode0] == list(range(s, e + 1))
        p = np.array([r["position"] for r in mode0])
        q = np.array([r["quat_xyzw"] for r in mode0])
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
        d = np.linalg.norm(p - obj[s : e + 1], axis=1)
        assert d[0] < 0.05, d[0]  # the jaws close at the object (its centre is ≤ 5 cm from the grasp point)
        lifted = np.linalg.norm(obj[s : e + 1] - obj[s], axis=1) > 0.02
        assert lifted.any()  # the object is carried in this segment ...
        assert np.ptp(d[lifted]) < 0.03, np.ptp(d[lifted])  # ... and the gripper keeps its distance to it
