"""The artifact store: content-keyed Parquet files, published atomically.

pyarrow is imported where artifacts are read or written, not with this module: ``status``
reads only run records (JSON) and stays fast.

Layout under the output URL (a local path, or an fsspec URL such as ``s3://bucket/prefix``
through s3fs, credentials and endpoint from the standard ``AWS_*`` variables)::

    <out>/
      artifacts/<demo>/<stage>/<key>.parquet   one artifact; its Parquet metadata explains it
      runs/<run_id>.json                       one run record per convert/rerun
      logs/<run_id>.log                        what third-party code printed during the run
      diagnostics/<demo>/<name>.png            human-facing plots (not inputs of any stage)
      quarantine/<demo>/<stage>/<key>.<stamp>.parquet (+ .json: why)  damaged artifacts moved aside

A key is the hash of (stage, code version, canonical config JSON, backend + model checksum,
upstream keys) — nothing else (DESIGN §3). Publishing writes ``<key>.parquet.tmp-<uuid>``
beside the target, fsyncs, then renames: a killed run leaves at most a temp file, which no
reader ever trusts, and two writers of one key both leave a complete file.
"""

from __future__ import annotations

import hashlib
import json
import os
import uuid
from typing import TYPE_CHECKING, Any

import fsspec
from fsspec.implementations.local import LocalFileSystem

from howtransfer.errors import ArtifactError

if TYPE_CHECKING:
    import pyarrow as pa

ARTIFACT_PATH = "artifacts/{demo}/{stage}/{key}.parquet"
RUN_PATH = "runs/{run_id}.json"
DIAGNOSTIC_PATH = "diagnostics/{demo}/{name}"
QUARANTINE_PATH = "quarantine/{demo}/{stage}/{key}.{stamp}.parquet"
DAMAGED = ("artifact.unreadable", "artifact.key_mismatch", "artifact.schema_mismatch")  # quarantine these
META_KEY = b"howtransfer"  # Parquet key-value metadata: JSON provenance of the artifact


def canonical_json(obj: Any) -> str:
    """Deterministic JSON: sorted keys, no whitespace, floats as repr."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def artifact_key(stage: str, version: str, config: Any, backend: tuple[str, str] | None,
                 upstream: dict[str, str]) -> str:
    """The content key of an artifact (24 hex chars)."""
    payload = canonical_json({"stage": stage, "version": version, "config": config,
                              "backend": list(backend) if backend else None, "upstream": upstream})
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


class ArtifactStore:
    """Artifacts and run records under one fsspec URL."""

    def __init__(self, url: str | os.PathLike):
        self.url = str(url)
        self.fs, root = fsspec.core.url_to_fs(self.url)
        self.local = isinstance(self.fs, LocalFileSystem)
        if not self.local:  # listings go stale when other processes (dask workers) write: never cache them
            self.fs, root = fsspec.core.url_to_fs(self.url, use_listings_cache=False)
        self.root = root.rstrip("/")

    def _p(self, rel: str) -> str:
        return f"{self.root}/{rel}"

    def path(self, demo: str, stage: str, key: str) -> str:
        return self._p(ARTIFACT_PATH.format(demo=demo, stage=stage, key=key))

    def exists(self, demo: str, stage: str, key: str) -> bool:
        return self.fs.exists(self.path(demo, stage, key))

    # -- publishing -------------------------------------------------------------------------
    def _write_bytes_atomic(self, target: str, data: bytes) -> None:
        parent = target.rsplit("/", 1)[0]
        self.fs.makedirs(parent, exist_ok=True)
        if not self.local:  # object stores publish a whole object or nothing
            self.fs.pipe_file(target, data)
            return
        tmp = f"{target}.tmp-{uuid.uuid4().hex}"
        try:
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
            dir_fd = os.open(parent, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    def publish(self, demo: str, stage: str, key: str, table: pa.Table, schema: pa.Schema,
                provenance: dict[str, Any]) -> str:
        """Validate ``table`` against ``schema``, attach provenance, publish; returns the path."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        from schemas.arrow import check_table

        table = check_table(table, schema, what=f"{demo}/{stage}")
        meta = dict(table.schema.metadata or {})
        meta[META_KEY] = canonical_json({**provenance, "key": key, "stage": stage, "demo": demo}).encode()
        table = table.replace_schema_metadata(meta)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink, compression="zstd", write_page_checksum=True)  # verified on load
        target = self.path(demo, stage, key)
        self._write_bytes_atomic(target, sink.getvalue().to_pybytes())
        return target

    # -- reading ----------------------------------------------------------------------------
    def _source(self, path: str):
        """A local path as is, a remote file as an in-memory buffer. Never a Python file object:
        pyarrow's threaded reads of one abort the interpreter at exit ("terminate called without an
        active exception", exit 134, about two runs in three; issue 15)."""
        if self.local:
            return path
        import pyarrow as pa

        with self.fs.open(path, "rb") as f:
            return pa.BufferReader(f.read())

    def provenance(self, demo: str, stage: str, key: str) -> dict[str, Any]:
        """The provenance JSON of a published artifact (reads only the footer)."""
        import pyarrow.parquet as pq

        path = self.path(demo, stage, key)
        try:
            meta = pq.read_schema(self._source(path)).metadata or {}
            prov = json.loads(meta[META_KEY])
        except Exception as exc:
            raise ArtifactError("artifact.unreadable", f"{path}: {exc}", demo=demo) from exc
        if prov.get("key") != key:
            raise ArtifactError("artifact.key_mismatch", f"{path} says key {prov.get('key')}", demo=demo)
        return prov

    def load(self, demo: str, stage: str, key: str, schema: pa.Schema | None = None) -> pa.Table:
        """Read an artifact, checking it against ``schema`` when given."""
        import pyarrow.parquet as pq

        from schemas.arrow import check_table

        path = self.path(demo, stage, key)
        try:
            with pq.ParquetFile(self._source(path), page_checksum_verification=True) as f:  # not read_table:
                table = f.read()  # that imports pyarrow.dataset and pandas, ~1 s of a cached convert's 2
        except FileNotFoundError as exc:
            raise ArtifactError("artifact.missing", f"{path} does not exist", demo=demo) from exc
        except Exception as exc:
            raise ArtifactError("artifact.unreadable", f"{path}: {exc}", demo=demo) from exc
        return check_table(table, schema, what=path) if schema is not None else table

    def verify(self, demo: str, stage: str, key: str, schema: pa.Schema | None = None) -> dict[str, Any]:
        """The provenance of an artifact after reading all of it: every page checksum, ``schema``
        and the key it says it has. Raises ArtifactError with a code in ``DAMAGED`` (or
        artifact.missing)."""
        table = self.load(demo, stage, key, schema)
        path = self.path(demo, stage, key)
        try:
            prov = json.loads((table.schema.metadata or {})[META_KEY])
        except Exception as exc:
            raise ArtifactError("artifact.unreadable", f"{path}: no howtransfer provenance ({exc!r})", demo=demo) from exc
        if prov.get("key") != key:
            raise ArtifactError("artifact.key_mismatch", f"{path} says key {prov.get('key')}", demo=demo)
        return prov

    def quarantine(self, demo: str, stage: str, key: str, error: ArtifactError) -> str | None:
        """Move a damaged artifact aside (never delete it) with a JSON note of why; returns where
        it went, None when it was gone already (e.g. another run moved it first)."""
        import time

        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime()) + f"-{uuid.uuid4().hex[:6]}"
        src = self.path(demo, stage, key)
        dst = self._p(QUARANTINE_PATH.format(demo=demo, stage=stage, key=key, stamp=stamp))
        self.fs.makedirs(dst.rsplit("/", 1)[0], exist_ok=True)
        try:
            if self.local:
                os.replace(src, dst)  # atomic: the published name is gone before anyone reads the copy
            else:
                self.fs.mv(src, dst)
        except FileNotFoundError:
            return None
        note = {"demo": demo, "stage": stage, "key": key, "code": error.code, "message": str(error), "from": src}
        self._write_bytes_atomic(dst[: -len(".parquet")] + ".json", json.dumps(note, indent=1).encode())
        return dst

    def remove(self, demo: str, stage: str, key: str) -> None:
        try:
            self.fs.rm_file(self.path(demo, stage, key))
        except FileNotFoundError:
            pass

    def list_artifacts(self) -> list[tuple[str, str, str]]:
        """Every published (demo, stage, key); temp files are skipped."""
        out = []
        for p in self.fs.glob(self._p("artifacts/*/*/*.parquet")):
            parts = p.rstrip("/").split("/")
            out.append((parts[-3], parts[-2], parts[-1][: -len(".parquet")]))
        return sorted(out)

    # -- run records and other JSON/bytes ----------------------------------------------------
    def write_json(self, rel: str, obj: Any) -> str:
        target = self._p(rel)
        self._write_bytes_atomic(target, json.dumps(obj, indent=1, sort_keys=True).encode())
        return target

    def read_json(self, rel: str) -> Any:
        with self.fs.open(self._p(rel), "rb") as f:
            return json.loads(f.read())

    def write_bytes(self, rel: str, data: bytes) -> str:
        target = self._p(rel)
        self._write_bytes_atomic(target, data)
        return target

    def read_bytes(self, rel: str) -> bytes:
        return self.fs.cat_file(self._p(rel))

    def glob(self, pattern: str) -> list[str]:
        return sorted(self.fs.glob(self._p(pattern)))
