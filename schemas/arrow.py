"""Helpers shared by all artifact schemas: versioning and the publish/load check."""

from __future__ import annotations

import pyarrow as pa

from howtransfer.errors import ArtifactError

SCHEMA_VERSION_KEY = b"howtransfer.schema_version"


def artifact_schema(name: str, version: int, fields: list[pa.Field]) -> pa.Schema:
    """An artifact schema whose metadata names the artifact and its schema version."""
    return pa.schema(fields, metadata={b"howtransfer.artifact": name.encode(), SCHEMA_VERSION_KEY: str(version).encode()})


def check_table(table: pa.Table, schema: pa.Schema, *, what: str) -> pa.Table:
    """Return ``table`` cast to ``schema`` (same field names/types) or raise listing every problem."""
    problems: list[str] = []
    have = {f.name: f for f in table.schema}
    for field in schema:
        got = have.get(field.name)
        if got is None:
            problems.append(f"missing column {field.name!r} ({field.type})")
        elif not got.type.equals(field.type):
            problems.append(f"column {field.name!r} has type {got.type}, expected {field.type}")
        elif not field.nullable and table.column(field.name).null_count:
            problems.append(f"column {field.name!r} has {table.column(field.name).null_count} nulls")
    extra = sorted(set(have) - set(schema.names))
    if extra:
        problems.append(f"unexpected columns {extra}")
    if problems:
        raise ArtifactError("artifact.schema_mismatch", f"{what}: " + "; ".join(problems))
    meta = dict(schema.metadata or {})
    meta.update(table.schema.metadata or {})
    return table.select(schema.names).cast(schema).replace_schema_metadata(meta)
