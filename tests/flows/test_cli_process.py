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
from cli_runner import REPO, harness_env, howtransfer
from corpus_factory import make_demo, two_demo_corpus

PROGRESS = re.compile(r"^(demos|stages) +━")


def only_progress(stderr: str) -> list[str]:
    """The stderr lines that are not progress bars (should be none after a successful run)."""
    return [ln for ln in stderr.splitlines() if ln.strip() and not PROGRESS.match(ln)]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return two_demo_corpus(tmp_path_factory.mktemp("cli") / "corpus")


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


# -- exit codes: 0 ok, 1 failed demos, 2 usage/config, 3 internal --------------------------------

def one_line_error(r: subprocess.CompletedProcess, code: str) -> None:
    """A handled error: its reason code on one stderr line, no traceback, nothing on stdout."""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"[{code}]" in lines[0] and lines[0].startswith("howtransfer: "), r.stderr[-3000:]
    assert r.stdout == ""


def test_out_that_is_a_file_is_config_bad_out_before_anything_starts(tiny, tmp_path):
    f = tmp_path / "a-file"
    f.write_text("x")
    for cmd in (["convert", tiny, "--out", f], ["rerun", "ingest", "--out", f], ["demo", "--out", f],
                ["convert", tiny, "--out", f / "sub"]):
        r = howtransfer(*cmd, env={"PREFECT_API_URL": ""})
        assert r.returncode == 2, (cmd, r.stderr[-3000:])
        one_line_error(r, "config.bad_out")
    assert f.read_text() == "x"


def _unwritable_folder(tmp_path: Path) -> Path:
    """A folder this process cannot write in: mode 0555 for a normal user; as root (which
    ignores mode bits) a read-only mount such as /sys."""
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    for cand in (d, Path("/sys"), Path("/proc")):
        try:
            (cand / ".probe").write_bytes(b"")
            (cand / ".probe").unlink()
        except OSError:
            return cand
    pytest.skip("no folder here refuses writes")


def test_a_read_only_out_is_config_bad_out(tiny, tmp_path):
    ro = _unwritable_folder(tmp_path)
    r = howtransfer("convert", tiny, "--out", ro, env={"PREFECT_API_URL": ""})
    assert r.returncode == 2, r.stderr[-3000:]
    one_line_error(r, "config.bad_out")
    r = howtransfer("sample-corpus", ro / "corpus")
    assert r.returncode == 2
    one_line_error(r, "config.bad_out")


def _scored_run(tmp_path: Path, demos: list[str]) -> tuple[Path, Path]:
    """A corpus with annotations and an output folder whose latest run has a contacts artifact
    per demo (what `evaluate contacts` reads), made by hand."""
    import json

    import pyarrow as pa

    from schemas.contact import CONTACTS_SCHEMA
    from storage.runs import write_run
    from storage.store import ArtifactStore

    corpus, out = tmp_path / "corpus", tmp_path / "out"
    store = ArtifactStore(str(out))
    record = {"run_id": "20260101T000000.000000-1-aaaaaa", "command": "convert", "corpus": str(corpus),
              "until": None, "stages": ["contacts"], "config": {}, "finished": True, "seconds": 1.0, "demos": {}}
    for i, demo in enumerate(demos):
        (corpus / demo).mkdir(parents=True)
        (corpus / demo / "annotations.json").write_text(json.dumps(
            {"contacts": [[10, 40]], "task_family": "pick_place", "closure": [0.0] * 60}))
        key = f"{i:024x}"
        t = pa.table({"kind": ["contact"], "start": [12], "end": [40], "label": ["x"]}, schema=CONTACTS_SCHEMA)
        store.publish(demo, "contacts", key, t, CONTACTS_SCHEMA, {"version": "1"})
        record["demos"][demo] = {"contacts": {"status": "computed", "key": key, "seconds": 0.1, "error": None,
                                              "note": None}}
    write_run(store, record)
    return corpus, out


LONG_IDS = [f"s{i:04d}_pick_place_from_the_shelf" for i in range(3)]


def test_evaluate_contacts_table_fits_100_columns_with_whole_demo_ids(tmp_path):
    _, out = _scored_run(tmp_path, LONG_IDS)
    r = howtransfer("evaluate", "contacts", out)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stderr == ""
    assert all(f"│ {d} " in r.stdout for d in LONG_IDS), r.stdout
    assert max(map(len, r.stdout.splitlines())) <= 100 and "…" not in r.stdout


def test_a_malformed_annotations_file_fails_only_its_demo(tmp_path):
    import json

    corpus, out = _scored_run(tmp_path, LONG_IDS)
    bad = corpus / LONG_IDS[1] / "annotations.json"
    bad.write_text('{"contacts": [[10, 40]')
    r = howtransfer("evaluate", "contacts", out, "--json")
    assert r.returncode == 1, r.stderr[-3000:]
    rep = json.loads(r.stdout)
    assert rep["failed"] == {LONG_IDS[1]: "annotations.malformed"}
    assert str(bad) in rep["errors"][LONG_IDS[1]]
    assert set(rep["demos"]) == {LONG_IDS[0], LONG_IDS[2]} and rep["overall"]["demos"] == 2
    assert "Traceback" not in r.stderr
    r = howtransfer("evaluate", "contacts", out)  # the table says which demo and which file
    assert r.returncode == 1 and f"failed: {LONG_IDS[1]}: annotations.malformed — " in r.stdout


def test_status_stages_config_and_evaluate_exit_codes(tmp_path):
    _, out = _scored_run(tmp_path, ["d0"])
    assert howtransfer("status", out).returncode == 0
    assert howtransfer("stages").returncode == 0
    assert howtransfer("config").returncode == 0
    for cmd, code in ((["status", tmp_path / "empty"], "config.no_previous_run"),
                      (["evaluate", "contacts", tmp_path / "empty"], "config.no_previous_run"),
                      (["config", "--set", "ingest.bogus=1"], "config.invalid"),
                      (["export", "dp3", out], "config.missing_option"),
                      (["sample-corpus", tmp_path / "c", "--size", "big"], "config.bad_size")):
        r = howtransfer(*cmd)
        assert r.returncode == 2, (cmd, r.returncode, r.stderr[-2000:])
        assert f"[{code}]" in r.stderr and "Traceback" not in r.stderr, (cmd, r.stderr[-2000:])
    r = howtransfer("nosuchcommand")
    assert r.returncode == 2 and "Traceback" not in r.stderr  # argparse's usage error


@pytest.mark.usefixtures("prefect_harness")
def test_convert_and_rerun_exit_codes(tmp_path):
    from corpus_factory import make_bad_corpus

    make_bad_corpus(tmp_path / "corpus")
    out = tmp_path / "out"
    r = howtransfer("convert", tmp_path / "corpus", "--out", out, "--until", "calibration", "--quiet",
                    env=harness_env())
    assert r.returncode == 1, r.stderr[-3000:]  # some demos failed, the good one converted
    assert only_progress(r.stderr) == [] and "failed" in r.stdout
    r = howtransfer("rerun", "calibration", "--out", out, "--demos", "good", "--quiet", env=harness_env())
    assert r.returncode == 0, r.stderr[-3000:]
    for cmd in (["convert", tmp_path / "corpus", "--out", out, "--set", "ingest.bogus=1"],
                ["convert", tmp_path / "nope", "--out", out],
                ["rerun", "nosuchstage", "--out", out]):
        r = howtransfer(*cmd, env=harness_env())
        assert r.returncode == 2, (cmd, r.stderr[-3000:])
        assert "Traceback" not in r.stderr


def test_an_internal_error_exits_3_with_its_traceback(tmp_path):
    code = ("import sys\nfrom flows import cli\n"
            "def boom(args):\n    raise RuntimeError('no OpenGL')\n"
            "cli.COMMANDS['stages'] = boom\nsys.argv = ['howtransfer', 'stages']\nsys.exit(cli.main())\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert r.returncode == 3
    assert "RuntimeError: no OpenGL" in r.stderr and "internal error (exit 3)" in r.stderr


# -- latency by design: what a no-op convert and status do not load (no timed tests) -----------

HEAVY = ("prefect", "torch", "lerobot", "mediapipe", "sklearn", "scipy.signal", "pandas")


def _run_and_list_modules(*argv, env=None) -> tuple[subprocess.CompletedProcess, list[str]]:
    code = ("import sys\nfrom flows.cli import main\n"
            f"sys.argv = ['howtransfer', *{[str(a) for a in argv]!r}]\nrc = main()\n"
            f"print('LOADED', sorted(m for m in {HEAVY!r} + ('pyarrow',) if m in sys.modules))\nsys.exit(rc)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})})
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("LOADED ")), "LOADED None")
    return r, eval(line.removeprefix("LOADED "))  # noqa: S307 - our own repr of a list of names


@pytest.mark.usefixtures("prefect_harness")
def test_a_no_op_convert_needs_no_prefect_and_status_no_pyarrow(tiny, tmp_path):
    """Everything cached: the run is planned and recorded without Prefect (an unreachable
    PREFECT_API_URL does not matter) and without the method's heavy imports; status reads JSON."""
    import json

    out = tmp_path / "out"
    r = howtransfer("convert", tiny, "--out", out, "--until", "calibration", "--quiet", env=harness_env())
    assert r.returncode == 0, r.stderr[-3000:]
    r, loaded = _run_and_list_modules("convert", tiny, "--out", out, "--until", "calibration",
                                      env={"PREFECT_API_URL": "http://127.0.0.1:9/api"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert [m for m in loaded if m != "pyarrow"] == [], loaded
    runs = sorted((out / "runs").glob("*.json"))
    rec = json.loads(runs[-1].read_text())
    assert len(runs) == 2 and rec["finished"] and rec["command"] == "convert"
    assert {e["status"] for st in rec["demos"].values() for e in st.values()} == {"cached"}
    assert rec["demos"]["d0"]["ingest"]["key"] == json.loads(runs[0].read_text())["demos"]["d0"]["ingest"]["key"]
    r, loaded = _run_and_list_modules("status", out)
    assert r.returncode == 0 and "d0" in r.stdout and loaded == [], (loaded, r.stderr[-2000:])


# -- kill safety: a killed run leaves a record of what it had done -------------------------------

@pytest.mark.usefixtures("prefect_harness")
def test_a_killed_convert_is_recorded_interrupted_and_the_next_run_completes(tmp_path):
    import json
    import signal
    import time

    corpus, out = tmp_path / "corpus", tmp_path / "out"
    for i in range(3):
        make_demo(corpus, f"d{i}", seed=i + 1)
    env = {**os.environ, "PYTHONPATH": str(REPO), **harness_env()}
    p = subprocess.Popen([sys.executable, "-m", "flows.cli", "convert", str(corpus), "--out", str(out), "--until",
                          "calibration", "--quiet"], cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not list((out / "runs").glob("*.json")) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.wait()
    (rec_path,) = (out / "runs").glob("*.json")
    rec = json.loads(rec_path.read_text())
    assert rec["finished"] is False and rec["status"] == "running" and rec["pid"] == p.pid
    r = howtransfer("status", out, "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    (u,) = json.loads(r.stdout)["unfinished"]
    assert u["run_id"] == rec["run_id"] and u["status"] == "interrupted"
    assert "interrupted after" in howtransfer("status", out).stdout
    r = howtransfer("convert", corpus, "--out", out, "--until", "calibration", "--quiet", env=harness_env())
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(rec_path.read_text())["status"] == "interrupted"  # marked so on disk by the next run
    r = howtransfer("status", out, "--json")
    st = json.loads(r.stdout)
    assert st["unfinished"] == [] and set(st["demos"]) == {"d0", "d1", "d2"}
    assert all(e["status"] in ("computed", "cached") for d in st["demos"].values() for e in d.values())


def test_the_record_of_a_run_under_way_lists_what_has_finished(tmp_path):
    from flows.plan import RunProgress
    from storage.runs import run_state
    from tasks.base import COMPUTED, StageResult
    from tasks.registry import stages_until

    prog = RunProgress(str(tmp_path), run_id="r1", command="convert", corpus="c", until="calibration",
                       stages=stages_until("calibration"), config_json={}, every_s=0.0)
    prog.add(StageResult("d0", "ingest", COMPUTED, "k" * 24))
    import json

    rec = json.loads((tmp_path / "runs" / "r1.json").read_text())
    assert rec["demos"] == {"d0": {"ingest": {"status": "computed", "key": "k" * 24, "seconds": 0.0, "error": None,
                                              "note": None}}}
    assert run_state(rec) == "running" and run_state({**rec, "pid": 2**22 + 12345}) == "interrupted"


def _children_running(ppid: int, word: str) -> list[int]:
    """Pids of the processes whose parent is ``ppid`` and whose command line holds ``word``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid_of = int(next(ln for ln in (d / "status").read_text().splitlines() if ln.startswith("PPid:")).split()[1])
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, StopIteration, ValueError):
            continue
        if ppid_of == ppid and word in cmd:
            out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        st = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return st.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_kill_9_of_a_convert_leaves_no_prefect_server_behind(tmp_path):
    import signal
    import time

    corpus = tmp_path / "corpus"
    make_demo(corpus, "d0", seed=1)
    env = {**os.environ, "PYTHONPATH": str(REPO), "PREFECT_API_URL": ""}
    p = subprocess.Popen([sys.executable, "-m", "flows.cli", "convert", str(corpus), "--out", str(tmp_path / "out"),
                          "--until", "calibration", "--quiet"], cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    servers: list[int] = []
    deadline = time.monotonic() + 300
    while not servers and p.poll() is None and time.monotonic() < deadline:
        servers = _children_running(p.pid, "uvicorn")
        time.sleep(0.05)
    assert servers, "the convert started no temporary Prefect server"
    p.send_signal(signal.SIGKILL)
    p.wait()
    deadline = time.monotonic() + 30
    while any(map(_alive, servers)) and time.monotonic() < deadline:
        time.sleep(0.1)
    orphans = [s for s in servers if _alive(s)]
    for s in orphans:  # ours to clean up: this test started it
        os.kill(s, signal.SIGKILL)
    assert orphans == [], "Prefect's temporary server outlived the killed convert"
