"""The stage mechanism: one generic path from upstream keys to a published, validated artifact.

A :class:`Stage` declares its name, code version, inputs, output schema, config section and
backend. :func:`run_stage` resolves upstream keys, computes the key, skips when the artifact
exists, runs the stage's compute function, validates and publishes, and returns a
:class:`StageResult` (status, key, seconds, error, note) — never raising for bad input, so one
bad demo blocks only its own downstream stages. :func:`as_prefect_task` wraps a stage as a task.

A *note* is an outcome worth reporting that is not a failure (e.g. ``contact.no_object``: the
demo has no object to bind, so its artifacts are empty): the compute function returns
``with_note(table, code, message)``; run_stage moves the note into the artifact's provenance
(key "note") and into ``StageResult.note``, a cache hit reads it back from there, and a
downstream stage reads an upstream artifact's note with :meth:`StageContext.note`.

A damaged artifact (a bad page checksum, truncated or foreign bytes, a wrong schema or key) is
never trusted: the cache check reads all of it, and one found damaged there, or when a later
stage loads it, is moved to ``<out>/quarantine/`` and recomputed in the same run (with the same
key); the result lists it under ``repaired``.
"""

from __future__ import annotations

import json
import logging
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from pydantic import BaseModel

from howtransfer import __version__
from howtransfer.errors import ArtifactError, HowTransferError
from howtransfer.geometry.camera import CameraModel
from schemas.config import PipelineConfig, section_json
from storage.store import DAMAGED, ArtifactStore, artifact_key
from storage.video import iter_frames, read_depth

log = logging.getLogger("howtransfer.stage")

COMPUTED, CACHED, FAILED, BLOCKED = "computed", "cached", "failed", "blocked"
STALE = "stale"  # only from run_stage(cached_only=True): the artifact would have to be computed
NOTE_META_KEY = b"note"  # schema metadata of a computed table: JSON {"code", "message"}; moved into the provenance


def with_note(table: pa.Table, code: str, message: str) -> pa.Table:
    """``table`` carrying a note (a stable reason ``code`` and a message for people) for
    run_stage to record: the stage succeeded, and this is what its result means."""
    meta = dict(table.schema.metadata or {})
    meta[NOTE_META_KEY] = json.dumps({"code": str(code), "message": str(message)}).encode()
    return table.replace_schema_metadata(meta)


def _take_note(table: pa.Table) -> tuple[pa.Table, dict[str, str] | None]:
    """(``table`` without its note metadata, the note or None)."""
    meta = dict(table.schema.metadata or {})
    raw = meta.pop(NOTE_META_KEY, None)
    if raw is None:
        return table, None
    note = json.loads(raw)
    return table.replace_schema_metadata(meta), {"code": str(note["code"]), "message": str(note["message"])}


@dataclass(frozen=True)
class Stage:
    """A stage: what it reads and writes; storage and orchestration are someone else's job."""

    name: str
    version: str
    inputs: tuple[str, ...]
    schema: pa.Schema
    compute: Callable[[StageContext], pa.Table | StageOutput]
    config_section: str | None = None
    backend: Callable[[Any], tuple[str, str]] | None = None  # (config section) -> (name, model checksum)
    source: Callable[[StageContext], str] | None = None  # digest of raw inputs (ingest only)
    reads: Callable[[Any], tuple[str, ...]] | None = None  # (config section) -> the inputs read under it (default: all)
    extras: tuple[tuple[str, pa.Schema], ...] = ()  # (name, schema) of further tables published with the same key

    def extra_artifacts(self) -> tuple[tuple[str, pa.Schema], ...]:
        """(artifact name, schema) of each extra table: ``<stage>.<name>`` (see :func:`extra_name`)."""
        return tuple((extra_name(self.name, n), s) for n, s in self.extras)


def extra_name(stage: str, name: str) -> str:
    """The artifact name of a stage's extra table (``object_capsule.interactions``)."""
    return f"{stage}.{name}"


@dataclass(frozen=True)
class StageOutput:
    """What a stage with extra tables returns: its main table (which may carry a note) and one
    table per declared extra. The extras are published before the main table, so a main
    artifact on disk means its extras are there too."""

    table: pa.Table
    extras: Mapping[str, pa.Table]


@dataclass(frozen=True)
class StageResult:
    """What the run record keeps for one (demo, stage)."""

    demo: str
    stage: str
    status: str
    key: str | None = None
    seconds: float = 0.0
    error: dict[str, str] | None = None
    uri: str | None = None
    note: dict[str, str] | None = None  # {"code", "message"}: a reportable outcome of a successful stage
    repaired: list[dict[str, Any]] | None = None  # damaged artifacts quarantined and recomputed on the way

    def ok(self) -> bool:
        return self.status in (COMPUTED, CACHED)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class StageContext:
    """Everything a stage's compute function may read for one demo."""

    demo_id: str
    corpus: Path
    store: ArtifactStore
    config: BaseModel | None
    upstream: dict[str, tuple[str, pa.Schema]]  # stage -> (key, schema)
    repair: Callable[[str, str, ArtifactError, str], None] | None = None  # (stage, key, error, damaged artifact): quarantine, recompute
    _tables: dict[str, pa.Table] = field(default_factory=dict)
    _notes: dict[str, dict[str, str] | None] = field(default_factory=dict)

    @property
    def demo_dir(self) -> Path:
        return (self.corpus / self.demo_id).resolve()

    def table(self, stage: str) -> pa.Table:
        """An upstream artifact, validated against its schema (cached per context)."""
        if stage not in self.upstream:
            raise ArtifactError("artifact.undeclared_input", f"stage input {stage!r} is not declared",
                                demo=self.demo_id)
        if stage not in self._tables:
            key, schema = self.upstream[stage]
            self._tables[stage] = self._repaired(stage, lambda: self.store.load(self.demo_id, stage, key, schema))
        return self._tables[stage]

    def extra(self, stage: str, name: str, schema: pa.Schema) -> pa.Table:
        """An extra table of an upstream stage (``Stage.extras``), validated against ``schema``."""
        if stage not in self.upstream:
            raise ArtifactError("artifact.undeclared_input", f"stage input {stage!r} is not declared",
                                demo=self.demo_id)
        art = extra_name(stage, name)
        if art not in self._tables:
            key = self.upstream[stage][0]
            self._tables[art] = self._repaired(stage, lambda: self.store.load(self.demo_id, art, key, schema), art)
        return self._tables[art]

    def _repaired(self, stage: str, read: Callable[[], Any], artifact: str | None = None) -> Any:
        """``read()`` of an upstream artifact (``artifact``: one of the stage's extra tables); a
        damaged one is quarantined, its stage recomputed once, then read again."""
        try:
            return read()
        except ArtifactError as exc:
            if self.repair is None or exc.code not in DAMAGED:
                raise
            self.repair(stage, self.upstream[stage][0], exc, artifact or stage)
            return read()

    def note(self, stage: str) -> dict[str, str] | None:
        """The note ({"code", "message"}) an upstream artifact was published with, or None
        (read from its provenance; artifacts from before notes existed have none)."""
        if stage not in self.upstream:
            raise ArtifactError("artifact.undeclared_input", f"stage input {stage!r} is not declared",
                                demo=self.demo_id)
        if stage not in self._notes:
            key = self.upstream[stage][0]
            self._notes[stage] = self._repaired(stage, lambda: self.store.provenance(self.demo_id, stage, key)).get("note")
        return self._notes[stage]

    def upstream_note(self) -> dict[str, str] | None:
        """The first note among the upstream artifacts this stage reads, in input order."""
        return next((n for n in map(self.note, self.upstream) if n), None)

    def upstream_config(self, stage: str, model: type[BaseModel]) -> BaseModel:
        """The config section an upstream artifact was computed with (from its provenance), so a
        stage that re-applies an upstream stage's parameters uses exactly those; the upstream
        key already covers them, so this stage's key needs no copy of that section."""
        if stage not in self.upstream:
            raise ArtifactError("artifact.undeclared_input", f"stage input {stage!r} is not declared",
                                demo=self.demo_id)
        key = self.upstream[stage][0]
        prov = self._repaired(stage, lambda: self.store.provenance(self.demo_id, stage, key))
        return model.model_validate(prov.get("config") or {})

    def cameras(self) -> dict[str, CameraModel]:
        """Calibrated views, translations in metres (needs the calibration input)."""
        cal = self.table("calibration").to_pylist()
        return {r["view"]: CameraModel(r["view"], np.reshape(r["K"], (3, 3)), np.asarray(r["dist"]),
                                       np.reshape(r["T_world_camera"], (4, 4)), (r["width"], r["height"]))
                for r in cal}

    def demo_info(self) -> dict[str, Any]:
        """fps, n_frames, task, table plane, views, has_depth, has_precomputed_hands."""
        rows = self.table("calibration").to_pylist()
        r = rows[0]
        return {"fps": r["fps"], "n_frames": r["n_frames"], "task": r["task"], "views": [x["view"] for x in rows],
                "table_normal": r["table_normal"], "table_height": r["table_height"],
                "has_depth": any(x["has_depth"] for x in rows),
                "has_precomputed_hands": {x["view"]: x["has_precomputed_hands"] for x in rows}}

    def _sources(self, view: str, column: str) -> list[str | None]:
        t = self.table("ingest")
        views = t.column("view").to_pylist()
        src = t.column(column).to_pylist()
        frames = t.column("frame").to_pylist()
        rows = sorted((f, s) for v, f, s in zip(views, frames, src, strict=True) if v == view)
        if not rows:
            raise ArtifactError("artifact.no_view", f"view {view!r} is not in the frames index", demo=self.demo_id)
        return [s for _, s in rows]

    def frames(self, view: str, *, scale: float = 1.0, indices: Iterable[int] | None = None
               ) -> Iterator[tuple[int, np.ndarray]]:
        """(frame index, RGB uint8 (H, W, 3)) of one view, from the video or the frame folder."""
        sources = self._sources(view, "source")
        single = len(set(sources)) == 1 and not sources[0].endswith(".png")
        path = self.demo_dir / (sources[0] if single else Path(sources[0]).parent)
        return iter_frames(path, scale=scale, indices=indices)

    def depth(self, view: str, index: int) -> np.ndarray | None:
        """uint16 (H, W) depth [mm] aligned to the colour view, or None when not recorded."""
        rel = self._sources(view, "depth_source")[index]
        return None if rel is None else read_depth(self.demo_dir / rel)


def _error(exc: BaseException) -> dict[str, str]:
    if isinstance(exc, HowTransferError):
        return {"code": exc.code, "message": str(exc)}
    return {"code": "internal.error", "message": f"{type(exc).__name__}: {exc}"}


def _repairer(demo_id: str, corpus: Path, store: ArtifactStore, config: PipelineConfig,
              schemas: dict[str, pa.Schema], graph: Mapping[str, Stage], repairs: list[dict[str, Any]]
              ) -> Callable[[str, str, ArtifactError, str], None]:
    """For a StageContext: quarantine a damaged upstream artifact and recompute it (and whatever
    of its own inputs needs it) with run_stage, which must give it the same key."""
    memo: dict[str, StageResult] = {}

    def resolve(name: str) -> StageResult:
        if name not in memo:
            st = graph[name]
            memo[name] = run_stage(st, demo_id, corpus=corpus, store=store, config=config,
                                   upstream={u: resolve(u) for u in st.inputs}, schemas=schemas, graph=graph)
        return memo[name]

    def repair(name: str, key: str, exc: ArtifactError, artifact: str) -> None:
        repairs.append(_quarantined(store, demo_id, artifact, key, exc))
        memo.pop(name, None)
        r = resolve(name)
        repairs.extend(r.repaired or [])
        if not r.ok() or r.key != key:
            raise ArtifactError("artifact.unrepairable", f"{name} {key} was damaged and recomputing it gave "
                                f"{r.status} {r.key} ({(r.error or {}).get('code', '')})", demo=demo_id) from exc

    return repair


def _quarantined(store: ArtifactStore, demo_id: str, stage: str, key: str, exc: ArtifactError) -> dict[str, Any]:
    moved = store.quarantine(demo_id, stage, key, exc)
    log.warning("%s/%s: artifact %s is damaged (%s); moved to %s, recomputing", demo_id, stage, key, exc.code, moved)
    return {"stage": stage, "key": key, "code": exc.code, "message": str(exc), "quarantined": moved}


def run_stage(stage: Stage, demo_id: str, *, corpus: Path, store: ArtifactStore, config: PipelineConfig,
              upstream: dict[str, StageResult], schemas: dict[str, pa.Schema], force: bool = False,
              cached_only: bool = False, graph: Mapping[str, Stage] | None = None) -> StageResult:
    """Compute (or find cached) one stage of one demo; returns its result, never raises for bad input.

    ``cached_only``: compute nothing; a result that is not a cache hit comes back ``STALE``
    (planning a run: when every (demo, stage) is cached there is nothing to orchestrate).
    ``graph`` (stage name -> Stage): lets a damaged upstream artifact found at load time be
    recomputed here; without it that is a failure (``artifact.unreadable``)."""
    t0 = time.perf_counter()
    if stage.reads is not None:  # a config that reads fewer inputs is neither blocked by nor keyed on the others
        used = set(stage.reads(getattr(config, stage.config_section) if stage.config_section else None))
        upstream = {s: r for s, r in upstream.items() if s in used}
    bad = [r for r in upstream.values() if not r.ok()]
    if bad:
        return StageResult(demo_id, stage.name, BLOCKED,
                           error={"code": "upstream.failed", "message": f"blocked by {bad[0].stage} "
                                  f"({bad[0].error['code'] if bad[0].error else bad[0].status})"})
    key = None
    repairs: list[dict[str, Any]] = []
    try:
        section = getattr(config, stage.config_section) if stage.config_section else None
        repair = _repairer(demo_id, Path(corpus), store, config, schemas, graph, repairs) if graph else None
        ctx = StageContext(demo_id, Path(corpus), store, section,
                           {s: (r.key, schemas[s]) for s, r in upstream.items()}, repair=repair)
        upstream_keys = {s: r.key for s, r in sorted(upstream.items())}
        if stage.source is not None:
            upstream_keys["source"] = stage.source(ctx)
        backend = stage.backend(section) if stage.backend else None
        cfg_json = section_json(config, stage.config_section)
        key = artifact_key(stage.name, stage.version, cfg_json, backend, upstream_keys)
        uri = store.path(demo_id, stage.name, key)
        if not force and store.exists(demo_id, stage.name, key):
            art = stage.name
            try:  # every byte checked, extras too: a damaged artifact is never reported cached
                for art, schema in stage.extra_artifacts():
                    store.verify(demo_id, art, key, schema)
                art = stage.name
                note = store.verify(demo_id, stage.name, key, stage.schema).get("note")
                return StageResult(demo_id, stage.name, CACHED, key, time.perf_counter() - t0, uri=uri, note=note)
            except ArtifactError as exc:
                if cached_only:
                    return StageResult(demo_id, stage.name, STALE, key, time.perf_counter() - t0, uri=uri)
                if exc.code in DAMAGED:
                    repairs.append(_quarantined(store, demo_id, art, key, exc))
        if cached_only:
            return StageResult(demo_id, stage.name, STALE, key, time.perf_counter() - t0, uri=uri)
        out = stage.compute(ctx)
        main, extras = (out.table, dict(out.extras)) if isinstance(out, StageOutput) else (out, {})
        if set(extras) != {n for n, _ in stage.extras}:
            raise ArtifactError("artifact.extras_mismatch", f"{stage.name} returned extra tables {sorted(extras)}, "
                                f"declares {sorted(n for n, _ in stage.extras)}", demo=demo_id)
        table, note = _take_note(main)
        provenance = {"version": stage.version, "config": cfg_json, "backend": list(backend) if backend else None,
                      "upstream": upstream_keys, "howtransfer": __version__}
        if note is not None:  # only then: the provenance (and bytes) of artifacts without a note stay as they were
            provenance["note"] = note
        for (name, _), (art, schema) in zip(stage.extras, stage.extra_artifacts()):  # before the main table (see StageOutput)
            store.publish(demo_id, art, key, extras[name], schema, provenance)
        store.publish(demo_id, stage.name, key, table, stage.schema, provenance)
        return StageResult(demo_id, stage.name, COMPUTED, key, time.perf_counter() - t0, uri=uri, note=note,
                           repaired=repairs or None)
    except Exception as exc:  # one demo's failure must never stop the corpus
        if not isinstance(exc, HowTransferError):
            log.error("%s/%s failed unexpectedly:\n%s", demo_id, stage.name, traceback.format_exc())
        elif exc.demo is None:
            exc.located(demo=demo_id)
        return StageResult(demo_id, stage.name, FAILED, key, time.perf_counter() - t0, error=_error(exc),
                           repaired=repairs or None)
