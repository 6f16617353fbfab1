"""The replay stage through the real stage mechanism (tasks.base.run_stage) on a synthetic
pick-and-place demo: the artifact exists, has a verdict per episode, one row per episode step,
and its metadata says what re-rendering needs; a negative demo publishes an empty artifact
with the episodes' note; a cache hit reads the same. Whether the synthetic episodes verify is
not asserted (the object models are coarse, they may honestly fail): the verdicts are printed.
320x240 renders with the precomputed detections; needs the robot models of `make env`."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from howtransfer.replay import checks as C  # noqa: E402
from howtransfer.replay import gripper as G  # noqa: E402
from howtransfer.synth import SynthConfig, generate_demo  # noqa: E402
from schemas.config import build_config  # noqa: E402
from schemas.replay import OBJECT_POSE_WIDTH, REPLAY_META_KEY  # noqa: E402
from storage.corpus_writer import write_demo  # noqa: E402
from storage.store import ArtifactStore  # noqa: E402
from tasks.base import CACHED, COMPUTED, run_stage  # noqa: E402
from tasks.registry import SCHEMAS, STAGES, stages_until  # noqa: E402
from tasks.replay import robot_models_dir  # noqa: E402

CONFIG = build_config({}, ["hands_2d.backend=precomputed"])
SYNTH = SynthConfig(image_size=(320, 240), duration_s=(4.0, 5.0))

pytestmark = pytest.mark.skipif(not (robot_models_dir() / G.GRIPPER_XML).is_file(),
                                reason=f"robot models not installed: {robot_models_dir()} (run `make env`)")


def _run(corpus, store, demo_id):
    done = {}
    for s in stages_until("replay"):
        done[s.name] = run_stage(s, demo_id, corpus=corpus, store=store, config=CONFIG,
                                 upstream={i: done[i] for i in s.inputs}, schemas=SCHEMAS)
    return done


def test_replay_is_the_last_stage_and_reads_the_episodes():
    assert STAGES[-1].name == "replay" and [s.name for s in STAGES].index("episodes") < len(STAGES) - 1
    assert set(STAGES[-1].inputs) == {"calibration", "wrist_track", "contacts", "scene_geometry", "trajectories", "episodes"}
    assert CONFIG.replay.off_path_m == 0.03 and build_config({}, ["replay.slip_m=0.02"]).replay.slip_m == 0.02


@pytest.mark.slow
def test_pick_place_demo_gets_a_verdict_per_episode(tmp_path):
    demo = generate_demo(4211, 0, "pick_place", SYNTH)
    write_demo(demo, tmp_path / "corpus")
    store = ArtifactStore(str(tmp_path / "out"))
    done = _run(tmp_path / "corpus", store, demo.demo_id)
    assert done["replay"].status == COMPUTED, done["replay"].error
    eps = store.load(demo.demo_id, "episodes", done["episodes"].key, SCHEMAS["episodes"])
    tab = store.load(demo.demo_id, "replay", done["replay"].key, SCHEMAS["replay"])
    meta = json.loads(tab.schema.metadata[REPLAY_META_KEY])
    n_eps = len(json.loads(eps.schema.metadata[b"episodes"])["episodes"])
    assert tab.num_rows == eps.num_rows and len(meta["episodes"]) == n_eps
    assert tab.column("episode").to_pylist() == eps.column("episode").to_pylist()
    assert tab.column("step").to_pylist() == eps.column("step").to_pylist()
    assert tab.column("phase").to_pylist() == eps.column("phase").to_pylist()
    print(f"\n{demo.demo_id}: {n_eps} episodes")
    for e in meta["episodes"]:
        assert e["verdict"] in (C.VERIFIED, C.FAILED) and (e["reason"] == "") == (e["verdict"] == C.VERIFIED)
        assert e["reason"] in ("", *C.CHECKS)
        assert {"slip_max_m", "path_error_max_m", "place_error_max_m", "table_clearance_min_m"} <= set(e["metrics"])
        rows = tab.filter(np.asarray(tab.column("episode").to_numpy()) == e["episode"])
        J = len(e["objects"])
        assert all(len(x) == J * OBJECT_POSE_WIDTH for x in rows.column("objects").to_pylist())
        for o in e["objects"]:
            assert o["type"] == "cylinder" and len(o["size_m"]) == 2 and o["mass_kg"] > 0
        print(f"  episode {e['episode']}: {e['verdict']} {e['reason']} {e['message']} "
              f"(slip {e['metrics']['slip_max_m']}, path {e['metrics']['path_error_max_m']}, "
              f"place {e['metrics']['place_error_max_m']}, table {e['metrics']['table_clearance_min_m']})")
    assert meta["gripper"]["tcp_offset_m"] > 0.09 and meta["table"]["normal"] == [0.0, 0.0, 1.0]
    again = _run(tmp_path / "corpus", store, demo.demo_id)["replay"]
    assert again.status == CACHED and again.key == done["replay"].key


@pytest.mark.slow
def test_a_negative_demo_publishes_an_empty_replay_with_the_episodes_note(tmp_path):
    demo = generate_demo(4212, 0, "neg_wave", SYNTH)
    write_demo(demo, tmp_path / "corpus")
    store = ArtifactStore(str(tmp_path / "out"))
    done = _run(tmp_path / "corpus", store, demo.demo_id)
    assert done["replay"].status == COMPUTED, done["replay"].error
    assert store.load(demo.demo_id, "replay", done["replay"].key, SCHEMAS["replay"]).num_rows == 0
    assert done["replay"].note["code"] == done["episodes"].note["code"] == "episodes.no_segments"
