"""The ``howtransfer`` command line.

Exit codes: 0 every demo succeeded (a demo without contact segments succeeded: its note,
contact.no_object or contacts.none, is counted in the summary); 1 some demo failed (the others
still completed); 2 usage or configuration errors; 3 an unexpected internal error (a bug or a
broken environment, e.g. no OpenGL for rendering; traceback printed) — distinct from 1 so that
``make demo``, which accepts failed demos, still stops on a crash.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from howtransfer.errors import ConfigError, HowTransferError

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


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="howtransfer", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("convert", help="convert a corpus into artifacts (cached, idempotent)")
    p.add_argument("corpus", type=Path)
    p.add_argument("--out", required=True)
    p.add_argument("--until", help="last stage to run (default: all)")
    _add_run_options(p)

    p = sub.add_parser("rerun", help="recompute one stage even when cached, then what changes downstream")
    p.add_argument("stage")
    p.add_argument("--out", required=True)
    p.add_argument("--corpus", type=Path, help="default: the corpus of the latest run")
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
    p.add_argument("--corpus", type=Path, help="default: the corpus of the latest run")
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

    p = sub.add_parser("serve", help="serve a Prefect deployment that converts CORPUS on a cron schedule")
    p.add_argument("corpus", type=Path)
    p.add_argument("--out", required=True)
    p.add_argument("--cron", default="0 * * * *", help="schedule (default: hourly)")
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


def _console():
    from rich.console import Console

    return Console(stderr=True)


def _run(args, config, corpus: Path, *, until, force_stage, command) -> int:
    _quiet_prefect()
    from flows import convert as conv
    from flows.progress import progress_hook
    from tasks.registry import stages_until

    if not Path(corpus).is_dir():
        raise ConfigError("config.no_corpus", f"corpus folder {corpus} does not exist")
    demos = conv.select_demos(corpus, _csv(args.demos))
    n_stages = len(stages_until(until))
    with progress_hook(len(demos), n_stages, enabled=not args.quiet):
        record = conv.convert(corpus, args.out, config=config, demos=demos, until=until, runner=args.runner,
                              workers=args.workers, dask_address=args.dask_address, force_stage=force_stage,
                              command=command)
    _print_summary(record)
    return 1 if any(conv.demo_failed(s) for s in record["demos"].values()) else 0


def _print_summary(record: dict) -> None:
    from rich.table import Table

    from flows.convert import summarize
    from flows.summary import demo_note, without_segments_line

    table = Table(title=f"run {record['run_id']} ({record['seconds']:.1f} s)")
    for col in ("demo", "computed", "cached", "failed", "blocked", "error / note"):
        table.add_column(col)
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
        table.add_row(demo, *(str(counts[k]) for k in counts), err)
    _console().print(table)
    _console().print(summarize(record))
    _console().print(without_segments_line(record))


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
    corpus = args.corpus or Path(last["corpus"])
    return _run(args, config, corpus, until=last.get("until"), force_stage=args.stage, command="rerun")


def cmd_status(args) -> int:
    from storage.runs import latest_run

    record = latest_run(args.out)
    if args.json:
        from flows.summary import without_segments

        print(json.dumps({"run_id": record["run_id"], "demos": record["demos"],
                          "without_segments": without_segments(record)}, indent=1, sort_keys=True))
    else:
        _print_summary(record)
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
    from flows.sample_corpus import sample_corpus

    try:
        ids = sample_corpus(args.dir, demos=args.demos, seed=args.seed, tasks=_csv(args.tasks), size=_size(args.size),
                            detector_noise_px=args.detector_noise, dropout=args.dropout, depth=args.depth,
                            workers=args.workers, occluder_s=args.occluder_s,
                            camera_distance_m=_floats(args.camera_distance, "--camera-distance", 2),
                            progress=lambda done, total, demo: print(f"[{done}/{total}] {demo}", file=sys.stderr))
    except ValueError as exc:
        raise ConfigError("config.invalid", str(exc)) from exc
    print(f"wrote {len(ids)} demos to {args.dir}", file=sys.stderr)
    return 0


def cmd_evaluate(args) -> int:
    from storage.runs import latest_run

    corpus = args.corpus or Path(latest_run(args.out)["corpus"])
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
    return 0


def _print_report(what: str, report: dict) -> None:
    from rich.table import Table

    rows = {"overall": report.get("overall", {}), **report.get("demos", {})}
    for fam, m in sorted(report.get("families", {}).items()):
        rows[f"family:{fam}"] = m
    flat = {name: {k: v for k, v in _flatten(m).items() if isinstance(v, (int, float))} for name, m in rows.items()}
    cols = sorted({k for m in flat.values() for k in m})
    table = Table(title=f"evaluate {what} (run {report.get('run_id')})")
    table.add_column("")
    for c in cols:
        table.add_column(c)
    for name, m in flat.items():
        table.add_row(name, *(f"{m[c]:.3g}" if c in m else "" for c in cols))
    _console().print(table)
    if report.get("failed"):
        _console().print({"failed": report["failed"]})


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def cmd_serve(args) -> int:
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
    params = {"corpus": str(args.corpus.resolve()), "out": args.out, "config_json": config.model_dump(mode="json"),
              "until": args.until, "export": export}
    scheduled_convert.serve(name=args.name, cron=args.cron, parameters=params)  # blocks until interrupted
    return 0


def cmd_export(args) -> int:
    """Exit 0: written or unchanged; 1: no verified episode (nothing written); 2: usage."""
    from flows import export as X

    if args.format == "lerobot" and not args.dataset:
        raise ConfigError("config.missing_option", "export lerobot needs --dataset DIR")
    if args.format == "dp3" and not args.zarr:
        raise ConfigError("config.missing_option", "export dp3 needs --zarr PATH")
    if not (Path(args.out) / "runs").is_dir():
        raise ConfigError("config.no_previous_run", f"{args.out} holds no run: convert a corpus into it first")
    from storage.lerobot_writer import ExportError

    try:
        return X.export(args.format, args.out, dataset=args.dataset, zarr_path=args.zarr, repo_id=args.repo_id,
                        demos=_csv(args.demos), image_size=X.parse_size(args.image_size))
    except ExportError as exc:
        if exc.code == "export.not_our_dataset":  # a usage error: the user pointed at someone else's folder
            raise ConfigError(exc.code, exc.reason, file=exc.file) from exc
        raise


def cmd_demo(args) -> int:
    from flows.sample_corpus import default_corpus
    from schemas.config import load_config

    corpus = default_corpus(args.cache, progress=lambda d, t, demo: print(f"[{d}/{t}] rendered {demo}",
                                                                            file=sys.stderr))
    config = load_config(args.config, args.overrides)
    rc = _run(args, config, corpus, until=args.until, force_stage=None, command="convert")
    if args.until is None:  # the product: the verified episodes as a LeRobot dataset and a DP3 store
        from flows import export as X

        out = Path(args.out)
        X.export("lerobot", args.out, dataset=out / "dataset", repo_id="local/howtransfer_demo")
        X.export("dp3", args.out, zarr_path=out / "dp3.zarr")
    print(f"artifacts in {args.out}; try: howtransfer status {args.out}; howtransfer evaluate replay {args.out}; "
          f"howtransfer evaluate contacts {args.out}", file=sys.stderr)
    return rc


COMMANDS = {"convert": cmd_convert, "rerun": cmd_rerun, "status": cmd_status, "stages": cmd_stages, "config": cmd_config,
            "sample-corpus": cmd_sample_corpus, "evaluate": cmd_evaluate, "demo": cmd_demo,
            "serve": cmd_serve, "export": cmd_export}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except ConfigError as exc:
        print(f"howtransfer: {exc}", file=sys.stderr)
        return 2
    except HowTransferError as exc:
        print(f"howtransfer: {exc}", file=sys.stderr)
        return 1
    except Exception:  # noqa: BLE001 - report, then a distinct exit code (module docstring)
        import traceback

        traceback.print_exc()
        print("howtransfer: internal error (exit 3)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
