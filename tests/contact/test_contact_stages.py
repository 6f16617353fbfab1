"""The six contact stages through the real stage mechanism (tasks.base.run_stage) on small
synthetic demos: what users rely on is that a grasp demo yields a contact segment that
overlaps the ground truth, and a negative demo yields none — never a failure: with nothing to
bind, object_capsule publishes an empty capsule noted contact.no_object and every later
contact stage an empty artifact with that note (issue 11).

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
from tasks.base import CACHED, COMPUTED, FAILED, run_stage  # noqa: E402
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


NOTED_STAGES = ("scene_geometry", "evidence", "contacts")  # downstream of the capsule


def _assert_no_segment_outcome(store, demo, res):
    """Every contact stage succeeds, contacts has no segment and says why: the capsule's
    contact.no_object (then the capsule and everything after it are empty, with that note)
    or, with an object bound, contacts.none."""
    assert not demo.contacts
    for st in CONTACT_STAGES:
        assert res[st.name].status in (COMPUTED, CACHED), (st.name, res[st.name].error)
    assert _segments(store, demo.demo_id, res) == []
    cap = res["object_capsule"].note
    if cap is not None:
        assert cap["code"] == "contact.no_object" and cap["message"], cap
        for name in ("object_capsule", *NOTED_STAGES):
            assert res[name].note == cap, (name, res[name].note)
            assert store.load(demo.demo_id, name, res[name].key, SCHEMAS[name]).num_rows == 0, name
    else:
        assert res["contacts"].note == {"code": "contacts.none", "message": "no contact segment found"}
    return cap


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_negative_demo_yields_no_segment(tmp_path, seed):
    """neg_close_air: seed 4212 had nothing to bind and failed object_capsule (contact.no_object)
    before issue 11; now every seed computes with zero segments."""
    demo = generate_demo(seed, 2, "neg_close_air", SYNTH)
    write_demo(demo, tmp_path / "corpus")
    store = ArtifactStore(str(tmp_path / "out"))
    res = _run(tmp_path / "corpus", store, demo.demo_id)
    assert not [r for r in res.values() if r.status == FAILED], [r.error for r in res.values()]
    assert all(res[st.name].status == COMPUTED for st in CONTACT_STAGES), {k: r.error for k, r in res.items()}
    _assert_no_segment_outcome(store, demo, res)


@pytest.mark.slow
@pytest.mark.parametrize(("family", "seed"), [("neg_hover", 4212), ("neg_hover", 4213), ("neg_wave", 4214)])
def test_negatives_never_fail_and_say_why_they_have_no_segment(tmp_path, family, seed):
    demo = generate_demo(seed, 2, family, SYNTH)
    write_demo(demo, tmp_path / "corpus")
    store = ArtifactStore(str(tmp_path / "out"))
    _assert_no_segment_outcome(store, demo, _run(tmp_path / "corpus", store, demo.demo_id))


@pytest.mark.slow
def test_nothing_to_bind_is_a_noted_empty_result_cached_with_its_note(tmp_path):
    """neg_hover seed 4211 binds no object: before issue 11 object_capsule FAILED with
    contact.no_object and blocked every later stage. Now it publishes an empty capsule noted
    contact.no_object, with its grasp candidates (why each bound nothing) in the schema'd
    ``object_capsule.interactions`` table of the same key; the later stages carry that root
    note, a second run is all cached with the same notes, and the threshold baseline (which
    reads only the hand) is not affected by the empty capsule."""
    from schemas.contact import OBJECT_INTERACTIONS_SCHEMA

    demo = generate_demo(4211, 2, "neg_hover", SYNTH)
    write_demo(demo, tmp_path / "corpus")
    store = ArtifactStore(str(tmp_path / "out"))
    res = _run(tmp_path / "corpus", store, demo.demo_id)
    note = _assert_no_segment_outcome(store, demo, res)
    assert note is not None and note["code"] == "contact.no_object", res["object_capsule"]
    cap = store.load(demo.demo_id, "object_capsule", res["object_capsule"].key, SCHEMAS["object_capsule"])
    assert cap.num_rows == 0 and b"contact" not in (cap.schema.metadata or {})
    cand = store.load(demo.demo_id, "object_capsule.interactions", res["object_capsule"].key, OBJECT_INTERACTIONS_SCHEMA)
    assert all(r for r in cand.column("reason").to_pylist()), "a candidate that bound nothing says why"
    assert store.provenance(demo.demo_id, "contacts", res["contacts"].key)["note"] == note
    again = _run(tmp_path / "corpus", store, demo.demo_id)
    assert all(r.status == CACHED for r in again.values()), {k: r.status for k, r in again.items()}
    assert {k: r.note for k, r in again.items()} == {k: r.note for k, r in res.items()}
    thr = _run(tmp_path / "corpus", store, demo.demo_id, build_config({}, ["hands_2d.backend=precomputed", "contacts.method=threshold"]))
    assert thr["contacts"].status == COMPUTED and (thr["contacts"].note or {}).get("code") != "contact.no_object"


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
