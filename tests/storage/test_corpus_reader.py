"""The corpus reader accepts CORPUS_FORMAT.md and rejects each bad input with its reason code."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from corpus_factory import make_bad_corpus, make_demo

from howtransfer.errors import HowTransferError
from storage.corpus import check_media, content_digest, scan_demo


@pytest.fixture(scope="module")
def bad_corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    return root / "corpus", make_bad_corpus(root / "corpus")


def _read(corpus, demo):
    src = scan_demo(corpus, demo)
    return src, check_media(src)


def test_good_demo_reads(bad_corpus):
    corpus, _ = bad_corpus
    src, n = _read(corpus, "good")
    assert n == 6 and set(src.views) == {"left", "right"}
    assert src.input_files() == ["demo.json", "left.mp4", "right.mp4"]


@pytest.mark.parametrize("demo", [
    "bad id!", "missing_json", "malformed_json", "invalid_json", "missing_view", "unreadable_video",
    "truncated_video", "frame_count_mismatch", "bad_focal", "not_rigid", "symlink_escape"])
def test_bad_input_has_reason_code_and_names_demo(bad_corpus, demo):
    corpus, expected = bad_corpus
    with pytest.raises(HowTransferError) as info:
        _read(corpus, demo)
    assert re.fullmatch(expected[demo], info.value.code), info.value.code
    assert info.value.demo == demo and demo in str(info.value)
    if demo != "bad id!":
        assert info.value.file, "the error names the offending file"


def test_units_are_converted_to_metres(tmp_path):
    d = make_demo(tmp_path, "cm_demo")
    meta = json.loads((d / "demo.json").read_text())
    meta["units"] = "cm"
    for v in meta["views"].values():
        for r in range(3):
            v["T_world_camera"][r][3] *= 100.0
    (d / "demo.json").write_text(json.dumps(meta))
    metres = scan_demo(tmp_path, "cm_demo")
    reference = json.loads((d / "demo.json").read_text())["views"]["left"]["T_world_camera"]
    np.testing.assert_allclose(metres.T_world_camera["left"][:3, 3], np.asarray(reference)[:3, 3] / 100.0)


def test_content_digest_follows_file_contents(tmp_path):
    d = make_demo(tmp_path, "x")
    a = content_digest(scan_demo(tmp_path, "x"))
    (d / "annotations.json").write_text("{}")  # evaluation-only files do not change the key
    (d / "notes.txt").write_text("ignored")
    assert content_digest(scan_demo(tmp_path, "x")) == a
    f = d / "left" / "000000.png"
    f.write_bytes(f.read_bytes() + b"\0")
    assert content_digest(scan_demo(tmp_path, "x")) != a
