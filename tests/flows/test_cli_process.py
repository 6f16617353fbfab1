"""The ``howtransfer`` command as a user runs it: a subprocess, its exit code, what it prints where.

Results (tables, JSON) on stdout; progress bars and one-line errors on stderr; what third-party
code prints during a run (Prefect, MediaPipe/LiteRT) in ``<out>/logs/<run_id>.log``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from corpus_factory import make_demo

REPO = Path(__file__).resolve().parents[2]
PROGRESS = re.compile(r"^(demos|stages) +━")


def howtransfer(*args, env=None, timeout=600) -> subprocess.CompletedProcess:
    """Run ``python -m flows.cli ARGS`` from the repository, as the console script does."""
    full = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run([sys.executable, "-m", "flows.cli", *map(str, args)], cwd=REPO, env=full,
                          capture_output=True, text=True, timeout=timeout)


def harness_env() -> dict[str, str]:
    """The session's Prefect server, so a subprocess need not start its own."""
    from prefect.settings import get_current_settings

    return {"PREFECT_API_URL": str(get_current_settings().api.url)}


def only_progress(stderr: str) -> list[str]:
    """The stderr lines that are not progress bars (should be none after a successful run)."""
    return [ln for ln in stderr.splitlines() if ln.strip() and not PROGRESS.match(ln)]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli") / "corpus"
    make_demo(root, "d0", kind="mp4", seed=1)
    make_demo(root, "d1", kind="png", seed=2)
    return root


def test_a_successful_convert_prints_progress_and_summary_and_logs_the_rest(tiny, tmp_path):
    """Prefect's own temporary server (no PREFECT_API_URL, as a new user runs it) and the
    MediaPipe hand stage, whose LiteRT INFO lines C++ writes straight to fd 2."""
    out = tmp_path / "out"
    env = {"PREFECT_API_URL": ""}
    r = howtransfer("convert", tiny, "--out", out, "--until", "hands_2d", env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert only_progress(r.stderr) == [], r.stderr[-3000:]
    assert re.search(r"^│ d0 +│ 3 ", r.stdout, re.M) and re.search(r"^│ d1 +│ 3 ", r.stdout, re.M), r.stdout
    assert "stages: 6 computed, 0 cached, 0 failed, 0 blocked" in r.stdout
    logs = list((out / "logs").glob("*.log"))
    assert len(logs) == 1 and f"log: {logs[0]}" in r.stdout
    assert "LiteRT" in logs[0].read_text() or "XNNPACK" in logs[0].read_text()


@pytest.mark.usefixtures("prefect_harness")
def test_verbose_shows_third_party_output_on_stderr(tiny, tmp_path):
    r = howtransfer("convert", tiny, "--out", tmp_path / "out", "--until", "hands_2d", "--verbose", "--quiet",
                    env=harness_env())
    assert r.returncode == 0, r.stderr[-3000:]
    assert "LiteRT" in r.stderr or "XNNPACK" in r.stderr
    assert "stages: 6 computed" in r.stdout and not (tmp_path / "out" / "logs").exists()


def test_tables_fit_100_columns_and_never_cut_row_names():
    from rich.console import Console
    from rich.table import Table

    from flows.cli import column_chunks

    names = [f"s{i:04d}_pick_place_with_a_long_name" for i in range(3)]
    cols = [f"metric_{i}.raw" for i in range(12)]
    cells = {n: {c: "0.123" for c in cols} for n in names}
    chunks = column_chunks(cols, cells, max(map(len, names)), 100)
    assert len(chunks) > 1 and sum(chunks, []) == cols
    for chunk in chunks:
        con = Console(width=100, record=True, file=open(os.devnull, "w"))  # noqa: SIM115
        t = Table()
        t.add_column("", no_wrap=True, min_width=max(map(len, names)))
        for c in chunk:
            t.add_column(c, no_wrap=True)
        for n in names:
            t.add_row(n, *(cells[n][c] for c in chunk))
        con.print(t)
        text = con.export_text()
        assert all(n in text for n in names) and all(c in text for c in chunk) and "…" not in text

