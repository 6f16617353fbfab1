"""The six contact stages through the real stage mechanism (tasks.base.run_stage) on small
synthetic demos: what users rely on is that a grasp demo yields a contact segment that
overlaps the ground truth, and a negative demo yields none (or fails with contact.no_object).

Several seeds, never one tuned seed; 320x240 renders with the precomputed detections.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from howtransfer.synth import SynthConfig, generate_demo  # noqa: E402
from schemas.config import build_config  # noqa: E402
from storage.corpus_writer import write_demo  # noqa: E402
from storage.store import ArtifactStore  # noqa: E402
from tasks.base import COMPUTED, FAILED, run_stage  # noqa: E402
from tasks.contact import CONTACT_STAGES  # noqa: E402
from tasks.registry import SCHEMAS, stages_until  # noqa: E402

SEEDS = (4211, 4212, 4213)
CONFIG = build_config({}, ["hands_2d.backend=precomputed"])
SYNTH = SynthConfig(image_size=(320, 240), duration_s=(4.0, 5.0))


def _run(corpus, store, demo_id, config=CONFIG):
    done = {}
    for s in stages_until("contacts"):
        done[s.name] = run_stage(s, demo_id, corpus=corpus, store=store, config=config,
                                 upstream={i: done[i] for i in s.inputs}, schemas=SCHEMAS)
    return done


def _segments(store, demo_id, res):
    t = store.load(demo_id, "contacts", res["contacts"].key, SCHEMAS["contacts"]).to_pylist()
    return [(r["start"], r["end"]) for r in t if r["kind"] == "contact"]


def _overlaps(a, b):
    return any(s <= ge and gs <= e for s, e in a for gs, ge in b)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_grasp_demo_yields_a_segment_overlapping_ground_truth(tmp_path, seed):
    demo = generate_demo(seed, 0, "pick_place", SYNTH)
    write_demo(demo, tmp_path / "corpus")
    store = ArtifactStore(str(tmp_path / "out"))
    res = _run(tmp_path / "corpus", store, demo.demo_id)
    for st in CONTACT_STAGES:
        assert res[st.name].status == COMPUTED, (st.name, res[st.name].error)
    pred = _segments(store, demo.demo_id, res)
    assert demo.contacts and pred and _overlaps(pred, demo.contacts), (pred, demo.contacts)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_negative_demo_yields_no_segment(tmp_path, seed):
    demo = generate_demo(seed, 2, "neg_close_air", SYNTH)
    write_demo(demo, tmp_path / "corpus")
    store = ArtifactStore(str(tmp_path / "out"))
    res = _run(tmp_path / "corpus", store, demo.demo_id)
    assert not demo.contacts
    if res["contacts"].status == COMPUTED:
        assert _segments(store, demo.demo_id, res) == []
    else:  # a negative may also have nothing to bind; then that must be the reason
        failed = [r for r in res.values() if r.status == FAILED]
        assert failed and failed[0].error["code"] == "contact.no_object", [r.error for r in failed]


@pytest.mark.slow
def test_contacts_decode_the_chi_of_the_users_evidence_config(tmp_path):
    """The contacts stage fuses χ with the evidence section the evidence artifact was made with
    (it once used EvidenceConfig() defaults, so evidence.chi_window_s was ignored there): a χ
    window as long as the demo smears χ below τ_on, and the segments change."""
    demo = generate_demo(SEEDS[0], 0, "pick_place", SYNTH)
    write_demo(demo, tmp_path / "corpus")
    store = ArtifactStore(str(tmp_path / "out"))
    base = _segments(store, demo.demo_id, _run(tmp_path / "corpus", store, demo.demo_id))
    smeared = build_config({}, ["hands_2d.backend=precomputed", "evidence.chi_window_s=20.0"])
    res = _run(tmp_path / "corpus", store, demo.demo_id, smeared)
    assert res["contacts"].status == COMPUTED, res["contacts"].error
    assert base and _segments(store, demo.demo_id, res) != base
