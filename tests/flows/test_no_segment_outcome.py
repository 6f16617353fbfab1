"""No grasp is an outcome, not a failure (issue 11): a corpus whose negative demos have nothing
to bind, or bind something and decode no segment, converts with exit code 0, and the summary
and ``status --json`` count those demos by reason.

The CLI runs as a subprocess against the session's Prefect test server (as a user runs it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from howtransfer.synth import SynthConfig, generate_demo
from storage.corpus_writer import write_demo

CONTACT_STAGE_NAMES = {"hand_cues", "object_proposals", "object_capsule", "scene_geometry", "evidence", "contacts"}
pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("prefect_harness")]
SYNTH = SynthConfig(image_size=(320, 240), duration_s=(4.0, 5.0))
# (seed, index, family) -> the reason its contacts carry (tests/contact/test_contact_stages.py):
# neg_hover 4211 binds nothing (object_capsule FAILED with contact.no_object before issue 11)
NEGATIVES = {(4211, 2, "neg_hover"): "contact.no_object", (4211, 2, "neg_close_air"): "contacts.none"}


def _env() -> dict[str, str]:
    from prefect.settings import get_current_settings

    env = dict(os.environ)
    env["PREFECT_API_URL"] = str(get_current_settings().api.url)  # share the session's test server
    env["COLUMNS"] = "200"  # the summary table's rows unwrapped
    return env


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flows.cli", *args], env=_env(), capture_output=True, text=True,
                          timeout=900)


def test_a_corpus_of_negatives_converts_with_exit_0_and_counts_them_by_reason(tmp_path):
    corpus, out = tmp_path / "corpus", tmp_path / "out"
    expected = {}
    for (seed, idx, family), code in NEGATIVES.items():
        demo = generate_demo(seed, idx, family, SYNTH)
        write_demo(demo, corpus)
        expected[demo.demo_id] = code
    conv = _cli("convert", str(corpus), "--out", str(out), "--quiet", "--set", "hands_2d.backend=precomputed")
    assert conv.returncode == 0, conv.stdout + conv.stderr
    # the summary is on stdout (issue 15 item 2)
    assert "demos without contact segments: 2 (contact.no_object 1, contacts.none 1)" in conv.stdout, conv.stdout
    assert "note: contact.no_object — " in conv.stdout and "note: contacts.none — " in conv.stdout  # the demos' rows
    status = _cli("status", str(out), "--json")
    assert status.returncode == 0, status.stderr
    rec = json.loads(status.stdout)
    assert rec["without_segments"] == {"count": 2, "by_reason": {"contact.no_object": 1, "contacts.none": 1},
                                       "demos": expected}
    for demo, code in expected.items():
        stages = rec["demos"][demo]
        assert all(e["status"] == "computed" for e in stages.values()), {s: e["error"] for s, e in stages.items()}
        assert stages["contacts"]["note"]["code"] == code
        noted = {s for s, e in stages.items() if e["note"] and s in CONTACT_STAGE_NAMES}
        if code == "contact.no_object":  # the capsule's note, carried down to contacts; grasps is simply empty
            assert noted == {"object_capsule", "scene_geometry", "evidence", "contacts"}, noted
        else:
            assert noted == {"contacts"}, noted
    again = _cli("convert", str(corpus), "--out", str(out), "--quiet", "--set", "hands_2d.backend=precomputed")
    assert again.returncode == 0, again.stderr
    assert "demos without contact segments: 2 (contact.no_object 1, contacts.none 1)" in again.stdout  # cached: same notes
    plain = _cli("status", str(out))
    assert plain.returncode == 0 and "demos without contact segments: 2" in plain.stdout, plain.stdout
