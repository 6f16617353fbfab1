"""The ``howtransfer`` command line.

Exit codes: 0 every demo succeeded (a demo without contact segments succeeded: its note,
contact.no_object or contacts.none, is counted in the summary); 1 some demo failed (the others
still completed); 2 usage or configuration errors; 3 an unexpected internal error (a bug or a
broken environment, e.g. no OpenGL for rendering; traceback printed) — distinct from 1 so that
``make demo``, which accepts failed demos, still stops on a crash.

Output: results (summary tables, ``--json``) on stdout; progress bars and one-line errors on
stderr; during a run, what third-party code prints goes to ``<out>/logs/<run_id>.log``
(``--verbose``: to stderr instead). See flows/output.py.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

from flows.output import console, third_party_to_log, user_err
from howtransfer.errors import ConfigError, HowTransferError
from storage.outdir import check_corpus, check_out, is_local, local_path

PREFECT_DEFAULTS = {
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    "PREFECT_LOGGING_LEVEL": "WARNING",
    "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "90",
    "PREFECT_RESULTS_PERSIST_BY_DEFAULT": "false",
}


def _quiet_prefect() -> None:
    for k, v in PREFECT_DEFAULTS.items():
        os.environ.setdefault(k, v)


def _csv(value: str | None) -> list[str] | None:
    return [x for x in value.split(",") if x] if value else None


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--demos", help="comma-separated demo ids (default: all)")
    p.add_argument("--config", type=Path, help="YAML or TOML config file, one section per stage")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="STAGE.PARAM=VALUE",
                   help="override one config value (repeatable)")
    p.add_argument("--runner", choices=["thread", "process", "dask"], default="thread")
    p.add_argument("--workers", type=int, default=2, help="parallel tasks (default 2)")
    p.add_argument("--dask-address", help="an existing dask scheduler (with --runner dask)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--verbose", action="store_true",
                   help="show third-party logs (Prefect, MediaPipe) on stderr instead of <out>/logs/<run_id>.log")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="howtransfer", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("convert", help="convert a corpus into artifacts (cached, idempotent)")
    p.add_argument("corpus", help="a local corpus folder")
    p.add_argument("--out", required=True)
    p.add_argument("--until", help="last stage to run (default: all)")
    _add_run_options(p)

    p = sub.add_parser("rerun", help="recompute one stage even when cached, then what changes downstream")
    p.add_argument("stage")
    p.add_argument("--out", required=True)
    p.add_argument("--corpus", help="default: the corpus of the latest run")
    _add_run_options(p)

    p = sub.add_parser("status", help="the latest run's status per demo and stage")
    p.add_argument("out")
    p.add_argument("--json", action="store_true")

    p = sub.add_parser("stages", help="list the stages in execution order")

    p = sub.add_parser("config", help="print the effective configuration (paper defaults + overrides) as YAML")
    p.add_argument("--config", type=Path)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="STAGE.PARAM=VALUE")

    p = sub.add_parser("sample-corpus", help="render a synthetic two-view corpus with ground truth")
    p.add_argument("dir", type=Path)
    p.add_argument("--demos", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tasks", help="comma-separated task families (default: all)")
    p.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (default 640x480)")
    p.add_argument("--detector-noise", type=float, default=2.5, help="keypoint noise sigma [px]")
    p.add_argument("--dropout", type=float, default=0.05, help="per-frame detection dropout probability")
    p.add_argument("--depth", action="store_true", help="also write depth_<view>/ (uint16 mm)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--camera-distance", help="MIN,MAX camera to workspace distance [m] (default 0.65,1.05)")
    p.add_argument("--occluder-s", type=float, default=0.0,
                   help="a panel hides the hand from one view for this long [s] while it holds an object")

    p = sub.add_parser("evaluate", help="score the latest run against the corpus annotations")
    p.add_argument("what", choices=["hands", "contacts", "replay"])
    p.add_argument("out")
    p.add_argument("--corpus", help="default: the corpus of the latest run")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plots", type=Path, help="contacts: write a diagnostic PNG per demo here")
    p.add_argument("--no-clips", action="store_true", help="replay: do not render diagnostics/<demo>/replay_<episode>.mp4")

    p = sub.add_parser("export", help="export the replay-verified episodes as a LeRobot dataset or a DP3 zarr")
    p.add_argument("format", choices=["lerobot", "dp3"])
    p.add_argument("out", help="the output folder of a convert (its latest run)")
    p.add_argument("--dataset", type=Path, help="lerobot: the dataset folder to write")
    p.add_argument("--zarr", type=Path, help="dp3: the zarr store to write")
    p.add_argument("--repo-id", default="local/howtransfer", help="lerobot: the dataset's repo id")
    p.add_argument("--demos", help="comma-separated demo ids (default: all)")
    p.add_argument("--image-size", default="256x192", help="lerobot: WIDTHxHEIGHT of the rendered camera images")
    p.add_argument("--verbose", action="store_true",
                   help="show third-party output (FFmpeg's encoder lines) on stderr instead of the export's log")

    p = sub.add_parser("serve", help="serve a Prefect deployment that converts CORPUS on a cron schedule")
    p.add_argument("corpus", help="a local corpus folder")
    p.add_argument("--out", required=True)
    p.add_argument("--cron", default="0 * * * *", help="schedule (default: hourly)")
    p.add_argument("--interval", type=float, metavar="SECONDS", help="run every SECONDS instead of on --cron")
    p.add_argument("--name", default="howtransfer-corpus")
    p.add_argument("--config", type=Path)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="STAGE.PARAM=VALUE")
    p.add_argument("--until")
    p.add_argument("--export", type=Path, metavar="DIR",
                   help="after each scheduled run, export the verified episodes as a LeRobot dataset at DIR")
    p.add_argument("--repo-id", default="local/howtransfer", help="with --export: the dataset's repo id")
    p.add_argument("--image-size", default="256x192", help="with --export: WIDTHxHEIGHT of the rendered images")

    p = sub.add_parser("demo", help="generate the default synthetic corpus (cached) and convert it")
    p.add_argument("--out", default="out/demo")
    p.add_argument("--cache", type=Path, default=Path(".cache/corpora"), help="where the default corpus is kept")
    _add_run_options(p)
    p.add_argument("--until", help="last stage to run (default: all)")
    return ap


RUN_COMMANDS = ("convert", "rerun", "demo")


def log_path(out: str, run_id: str) -> Path:
    """``<out>/logs/<run_id>.log``; a remote ``--out`` logs to the local temp folder first, and the
    log is copied to ``<out>/logs/<run_id>.log`` when the command ends (:func:`remote_log`)."""
    base = local_path(out) if is_local(out) else Path(tempfile.gettempdir()) / "howtransfer"
    return base / "logs" / f"{run_id}.log"


def remote_log(out: str, run_id: str) -> str | None:
    """Where a remote ``--out`` keeps the run's log (None for a local one: it is written there)."""
    return None if is_local(out) else f"{out.rstrip('/')}/logs/{run_id}.log"


def _upload_log(out: str, run_id: str, path: Path) -> None:
    from storage.store import ArtifactStore

    try:
        sys.stderr.flush()
        ArtifactStore(out).write_bytes(f"logs/{run_id}.log", path.read_bytes())
        path.unlink()  # what is printed after this (Prefect's exit-time noise) is not kept
    except Exception as exc:  # noqa: BLE001 - the run's result stands; say where the log stayed
        print(f"howtransfer: could not copy the log to {remote_log(out, run_id)} ({type(exc).__name__}: {exc}); "
              f"it is at {path}", file=user_err())


def export_log_path(out: str, log_id: str) -> Path:
    """An export's log: ``<out>/logs/export-<id>.log`` for a local ``out`` we can write in, else
    the local temp folder (an export reads ``out``, which may be a read-only store or a bucket;
    what it writes, the dataset, is local, and so is its log)."""
    name = f"export-{log_id}.log"
    if is_local(out):
        logs = local_path(out) / "logs"
        if os.access(logs if logs.is_dir() else local_path(out), os.W_OK):
            return logs / name
    return Path(tempfile.gettempdir()) / "howtransfer" / "logs" / name


@contextmanager
def _export_output(args, *, keep: bool):
    """For an export: FFmpeg's encoder lines (lerobot restores FFmpeg's own logger, which prints
    every encoder's settings and statistics) and other third-party output go to the export's log
    unless ``--verbose``; the ``log:`` line at the end says where."""
    if args.verbose:
        yield
        return
    from storage.runs import new_run_id

    path = export_log_path(args.out, new_run_id())
    with third_party_to_log(path, keep=keep):
        print(f"howtransfer export {args.format}: third-party output follows", file=sys.stderr)
        try:
            yield
        except ConfigError:  # a usage error, said in one line: nothing in the log to look at
            raise
        except BaseException:
            print(f"log: {path}", file=user_err())
            raise
        print(f"log: {path}", file=user_err())


@contextmanager
def _run_output(args, *, keep: bool):
    """For a run: check ``--out`` first (config.bad_out, exit 2), pick the run id, and send
    third-party output to the run's log unless ``--verbose``."""
    if args.command == "export":
        with _export_output(args, keep=keep):
            yield
        return
    if args.command not in RUN_COMMANDS:
        yield
        return
    if getattr(args, "corpus", None):
        check_corpus(args.corpus)  # a URL: config.bad_corpus before --out is probed (s3fs/botocore imports)
    check_out(args.out)
    from storage.runs import new_run_id

    args.run_id = new_run_id()
    if args.verbose:
        yield
        return
    local_log = log_path(args.out, args.run_id)
    args.log = remote_log(args.out, args.run_id) or local_log
    with third_party_to_log(local_log, keep=keep):
        print(f"howtransfer {args.command} run {args.run_id}: third-party output follows", file=sys.stderr)
        try:
            yield
        finally:
            if not is_local(args.out):
                _upload_log(args.out, args.run_id, local_log)


def _run(args, config, corpus: Path, *, until, force_stage, command) -> int:
    from flows.plan import record_if_cached, select_demos
    from flows.progress import progress_hook
    from flows.summary import demo_failed
    from tasks.registry import stages_until

    corpus = check_corpus(corpus)
    if not corpus.is_dir():
        raise ConfigError("config.no_corpus", f"corpus folder {corpus} does not exist")
    demos = select_demos(corpus, _csv(args.demos))
    stages = stages_until(until)
    run_id = getattr(args, "run_id", None)
    with progress_hook(len(demos), len(stages), enabled=not args.quiet) as hook:
        record = None
        if force_stage is None:  # nothing stale: recorded without starting Prefect (flows/plan.py)
            record = record_if_cached(corpus, args.out, config=config, demos=demos, stages=stages, until=until,
                                      command=command, run_id=run_id, on_result=hook)
        if record is None:
            _quiet_prefect()
            from flows import convert as conv

            record = conv.convert(corpus, args.out, config=config, demos=demos, until=until, runner=args.runner,
                                  workers=args.workers, dask_address=args.dask_address, force_stage=force_stage,
                                  command=command, run_id=run_id, plan=False)
    _print_summary({**record, "log": str(args.log) if getattr(args, "log", None) else None})
    return 1 if any(demo_failed(s) for s in record["demos"].values()) else 0


def _print_summary(record: dict) -> None:
    from rich.table import Table

    from flows.summary import demo_note, repaired, summarize, without_segments_line

    table = Table(title=f"run {record['run_id']} ({record['seconds']:.1f} s)")
    table.add_column("demo", no_wrap=True, min_width=max(map(len, record["demos"]), default=4))
    for col in ("computed", "cached", "failed", "blocked"):
        table.add_column(col, no_wrap=True)
    table.add_column("error / note")
    for demo, stages in record["demos"].items():
        counts = {k: 0 for k in ("computed", "cached", "failed", "blocked")}
        err = ""
        for name, e in stages.items():
            counts[e["status"]] += 1
            if e["status"] == "failed" and not err:
                err = f"{name}: {e['error']['code']} — {e['error']['message']}"
        note = demo_note(stages)
        if not err and note:  # not a failure: why the demo has no contact segment
            err = f"note: {note['code']} — {note['message']}"
        fixed = sorted({r["stage"] for e in stages.values() for r in e.get("repaired") or []})
        if fixed:
            err = (err + "; " if err else "") + f"repaired: {', '.join(fixed)} (damaged, quarantined, recomputed)"
        table.add_row(demo, *(str(counts[k]) for k in counts), err)
    con = console()
    con.print(table)
    con.print("stages: " + ", ".join(f"{n} {k}" for k, n in summarize(record).items()), highlight=False)
    con.print(without_segments_line(record), highlight=False)
    for r in repaired(record):
        con.print(f"repaired: {r['demo']}/{r['stage']} was damaged ({r['code']}), moved to {r['quarantined']} "
                  "and recomputed", highlight=False, soft_wrap=True)
    if record.get("log"):
        con.print(f"log: {record['log']}", highlight=False, soft_wrap=True)


def cmd_convert(args) -> int:
    from schemas.config import load_config
    from tasks.registry import get_stage

    if args.until:
        get_stage(args.until)
    config = load_config(args.config, args.overrides)
    return _run(args, config, args.corpus, until=args.until, force_stage=None, command="convert")


def cmd_rerun(args) -> int:
    from schemas.config import build_config, read_config_file
    from storage.runs import latest_run
    from tasks.registry import get_stage

    get_stage(args.stage)
    try:
        last = latest_run(args.out)
    except HowTransferError as exc:
        raise ConfigError("config.no_previous_run", f"rerun needs an earlier convert into {args.out}: {exc}") from exc
    data = last.get("config", {})
    if args.config:
        from schemas.config import merge_config

        data = merge_config(data, read_config_file(args.config))
    config = build_config(data, args.overrides)
    corpus = check_corpus(args.corpus or last["corpus"])
    return _run(args, config, corpus, until=last.get("until"), force_stage=args.stage, command="rerun")


def _latest_run(out: str) -> dict:
    """The latest run record; none there is a usage error (``config.no_previous_run``, exit 2)."""
    from storage.runs import latest_run

    try:
        return latest_run(out)
    except HowTransferError as exc:
        raise ConfigError("config.no_previous_run", f"{out} holds no run: convert a corpus into it first "
                          f"({exc.code})") from exc


def cmd_status(args) -> int:
    """The latest finished run, and any later run that is still running or was interrupted."""
    from storage.runs import unfinished_runs
    from storage.store import ArtifactStore

    record = _latest_run(args.out)
    later = [{"run_id": r["run_id"], "status": r["status"], "command": r.get("command"),
              "stages_done": sum(len(st) for st in r.get("demos", {}).values())}
             for r in unfinished_runs(ArtifactStore(args.out))]
    if args.json:
        from flows.summary import repaired, without_segments

        print(json.dumps({"run_id": record["run_id"], "demos": record["demos"],
                          "without_segments": without_segments(record), "repaired": repaired(record),
                          "unfinished": later}, indent=1, sort_keys=True))
    else:
        _print_summary(record)
        for r in later:
            print(f"run {r['run_id']} ({r['command']}): {r['status']} after {r['stages_done']} finished stages"
                  + ("; convert again to complete the rest (cached stages are not recomputed)"
                     if r["status"] == "interrupted" else ""))
    return 0


def cmd_config(args) -> int:
    import yaml

    from schemas.config import load_config

    print(yaml.safe_dump(load_config(args.config, args.overrides).model_dump(mode="json"), sort_keys=False), end="")
    return 0


def cmd_stages(args) -> int:
    from tasks.registry import STAGES

    for s in STAGES:
        print(f"{s.name:18s} v{s.version:4s} inputs: {', '.join(s.inputs) or '(corpus files)'}")
    return 0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError as exc:
        raise ConfigError("config.bad_size", f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 640x480") from exc
    return w, h


def _floats(text: str | None, what: str, n: int) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError as exc:
        raise ConfigError("config.invalid", f"{what} {text!r}: expected {n} comma-separated numbers") from exc
    if len(vals) != n:
        raise ConfigError("config.invalid", f"{what} {text!r}: expected {n} comma-separated numbers")
    return vals


def cmd_sample_corpus(args) -> int:
    check_out(args.dir)
    from flows.sample_corpus import sample_corpus

    try:
        ids = sample_corpus(args.dir, demos=args.demos, seed=args.seed, tasks=_csv(args.tasks), size=_size(args.size),
                            detector_noise_px=args.detector_noise, dropout=args.dropout, depth=args.depth,
                            workers=args.workers, occluder_s=args.occluder_s,
                            camera_distance_m=_floats(args.camera_distance, "--camera-distance", 2),
                            progress=lambda done, total, demo: print(f"[{done}/{total}] {demo}", file=user_err()))
    except ValueError as exc:
        raise ConfigError("config.invalid", str(exc)) from exc
    print(f"wrote {len(ids)} demos to {args.dir}", file=user_err())
    return 0


def cmd_evaluate(args) -> int:
    """Exit 0: every demo scored; 1: some demo could not be (listed under "failed")."""
    corpus = check_corpus(args.corpus or _latest_run(args.out)["corpus"])
    if args.plots:
        check_out(args.plots)
    if args.what == "hands":
        from flows.evaluate_hands import evaluate_hands

        report = evaluate_hands(args.out, corpus)
    elif args.what == "replay":
        from flows.evaluate_replay import evaluate_replay

        report = evaluate_replay(args.out, corpus, clips=not args.no_clips)
    else:
        from flows.evaluate_contacts import evaluate_contacts

        report = evaluate_contacts(args.out, corpus, plots_dir=args.plots)
    if args.json:
        print(json.dumps(report, indent=1, sort_keys=True, default=float))
    else:
        _print_report(args.what, report)
    return 1 if report.get("failed") else 0


def _print_report(what: str, report: dict) -> None:
    from rich.table import Table

    if what == "replay":
        flat = _replay_rows(report)
    else:
        rows = {"overall": report.get("overall", {}), **report.get("demos", {})}
        for fam, m in sorted(report.get("families", {}).items()):
            rows[f"family:{fam}"] = m
        flat = {name: {k: v for k, v in _flatten(m).items() if isinstance(v, (int, float))} for name, m in rows.items()}
    cols = sorted({k for m in flat.values() for k in m})
    if what == "replay":  # counts first, then the failure reasons
        cols = [c for c in ("episodes", "verified", "rate") if c in cols] + [c for c in cols if c not in ("episodes", "verified", "rate")]
    cells = {name: {c: f"{m[c]:.3g}" for c in m} for name, m in flat.items()}
    con = console()
    name_w = max(map(len, flat), default=1)
    for part, chunk in enumerate(column_chunks(cols, cells, name_w, con.width)):
        suffix = f", columns {part + 1}" if len(chunk) < len(cols) else ""
        table = Table(title=f"evaluate {what} (run {report.get('run_id')}){suffix}")
        table.add_column("", no_wrap=True, min_width=name_w)
        for c in chunk:
            table.add_column(c, no_wrap=True)
        for name in flat:
            table.add_row(name, *(cells[name].get(c, "") for c in chunk))
        con.print(table)
    for demo, code in sorted(report.get("failed", {}).items()):
        con.print(f"failed: {demo}: {code}" + (f" — {report['errors'][demo]}" if demo in report.get("errors", {})
                                              else ""), highlight=False, soft_wrap=True)


def _replay_rows(report: dict) -> dict[str, dict[str, float]]:
    """Rows of the replay table: overall, per family, per demo — episodes, verified, their
    rate (``rate``), and each failure reason's count (``replay.`` left off the column name)."""
    def row(eps: list[dict]) -> dict[str, float]:
        r: dict[str, float] = {"episodes": len(eps), "verified": sum(bool(e["verified"]) for e in eps)}
        r["rate"] = r["verified"] / len(eps) if eps else float("nan")
        for e in eps:
            if not e["verified"]:
                k = str(e.get("reason") or "unknown").removeprefix("replay.")
                r[k] = r.get(k, 0) + 1
        return r

    demos = {d: m.get("episodes", []) for d, m in report.get("demos", {}).items()}
    fams: dict[str, list[dict]] = {}
    for d, m in report.get("demos", {}).items():
        fams.setdefault(str(m.get("family") or "unknown"), []).extend(demos[d])
    rows = {"overall": row([e for eps in demos.values() for e in eps])}
    rows.update({f"family:{f}": row(eps) for f, eps in sorted(fams.items())} if len(fams) > 1 else {})
    rows.update({d: row(eps) for d, eps in demos.items()})
    return rows


def column_chunks(cols: list[str], cells: dict[str, dict[str, str]], name_w: int, width: int) -> list[list[str]]:
    """``cols`` split into runs whose table (row names ``name_w`` wide, never cut) fits ``width``."""
    chunks: list[list[str]] = [[]]
    used = 1 + name_w + 3  # left border, the name column with its padding and border
    for c in cols:
        w = max([len(c)] + [len(row.get(c, "")) for row in cells.values()]) + 3
        if chunks[-1] and used + w > width:
            chunks.append([])
            used = 1 + name_w + 3
        chunks[-1].append(c)
        used += w
    return chunks


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def cmd_serve(args) -> int:
    check_out(args.out)
    from schemas.config import load_config

    config = load_config(args.config, args.overrides)
    _quiet_prefect()
    from flows.convert import scheduled_convert

    export = None
    if args.export is not None:
        from flows.export import parse_size

        if args.until is not None:
            raise ConfigError("config.bad_option", "serve --export needs the whole pipeline: drop --until")
        export = {"dataset": str(args.export.resolve()), "repo_id": args.repo_id,
                  "image_size": list(parse_size(args.image_size))}
    params = {"corpus": str(check_corpus(args.corpus).resolve()), "out": args.out, "config_json": config.model_dump(mode="json"),
              "until": args.until, "export": export}
    if args.interval is not None and args.interval <= 0:
        raise ConfigError("config.bad_option", f"--interval {args.interval:g}: expected a positive number of seconds")
    when = {"interval": args.interval} if args.interval is not None else {"cron": args.cron}
    scheduled_convert.serve(name=args.name, parameters=params, **when)  # blocks until interrupted
    return 0


def cmd_export(args) -> int:
    """Exit 0: written or unchanged; 1: no verified episode (nothing written); 2: usage."""
    if args.format == "lerobot" and not args.dataset:
        raise ConfigError("config.missing_option", "export lerobot needs --dataset DIR")
    if args.format == "dp3" and not args.zarr:
        raise ConfigError("config.missing_option", "export dp3 needs --zarr PATH")
    from storage.runs import list_runs
    from storage.store import ArtifactStore

    if not list_runs(ArtifactStore(args.out)):
        raise ConfigError("config.no_previous_run", f"{args.out} holds no run: convert a corpus into it first")
    target = args.dataset if args.format == "lerobot" else args.zarr
    check_out(Path(target).resolve().parent)
    from flows import export as X
    from storage.lerobot_writer import ExportError

    try:
        return X.export(args.format, args.out, dataset=args.dataset, zarr_path=args.zarr, repo_id=args.repo_id,
                        demos=_csv(args.demos), image_size=X.parse_size(args.image_size))
    except ExportError as exc:
        if exc.code == "export.not_our_dataset":  # a usage error: the user pointed at someone else's folder
            raise ConfigError(exc.code, exc.reason, file=exc.file) from exc
        raise


def cmd_demo(args) -> int:
    if not is_local(args.out):
        raise ConfigError("config.bad_out", f"demo --out {args.out}: demo writes its datasets into --out, "
                          "use a local folder (convert takes a URL)")
    from flows.sample_corpus import default_corpus
    from schemas.config import load_config

    corpus = default_corpus(args.cache, progress=lambda d, t, demo: print(f"[{d}/{t}] rendered {demo}",
                                                                            file=user_err()))
    config = load_config(args.config, args.overrides)
    rc = _run(args, config, corpus, until=args.until, force_stage=None, command="convert")
    if args.until is None:  # the product: the verified episodes as a LeRobot dataset and a DP3 store
        from flows import export as X

        out = Path(args.out)
        X.export("lerobot", args.out, dataset=out / "dataset", repo_id="local/howtransfer_demo")
        X.export("dp3", args.out, zarr_path=out / "dp3.zarr")
    print(f"artifacts in {args.out}; try: howtransfer status {args.out}; howtransfer evaluate replay {args.out}; "
          f"howtransfer evaluate contacts {args.out}", file=user_err())
    return rc


COMMANDS = {"convert": cmd_convert, "rerun": cmd_rerun, "status": cmd_status, "stages": cmd_stages, "config": cmd_config,
            "sample-corpus": cmd_sample_corpus, "evaluate": cmd_evaluate, "demo": cmd_demo,
            "serve": cmd_serve, "export": cmd_export}


def main(argv: list[str] | None = None) -> int:
    """Run one command; ``argv`` None means this is the process's own command line."""
    args = build_parser().parse_args(argv)
    try:
        with _run_output(args, keep=argv is None):
            return COMMANDS[args.command](args)
    except ConfigError as exc:
        print(f"howtransfer: {exc}", file=user_err())
        return 2
    except HowTransferError as exc:
        print(f"howtransfer: {exc}", file=user_err())
        return 1
    except Exception:  # noqa: BLE001 - report, then a distinct exit code (module docstring)
        import traceback

        traceback.print_exc(file=user_err())
        print("howtransfer: internal error (exit 3)", file=user_err())
        return 3


if __name__ == "__main__":
    sys.exit(main())
