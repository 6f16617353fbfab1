"""Pydantic models of demo.json (CORPUS_FORMAT.md). Shape checks only; rigidity etc. in storage.corpus."""

from __future__ import annotations

import re
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

DEMO_ID_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")
UNIT_TO_METRES = {"m": 1.0, "cm": 0.01, "mm": 0.001}


def _matrix(value: list, rows: int, cols: int, name: str) -> list[list[float]]:
    if not isinstance(value, list) or len(value) != rows or any(
        not isinstance(r, list) or len(r) != cols for r in value
    ):
        raise ValueError(f"{name} must be a {rows}x{cols} list of lists")
    return [[float(x) for x in r] for r in value]


class ViewSpec(BaseModel):
    """One view of demo.json: where its frames are and its calibration."""

    model_config = ConfigDict(extra="allow")  # extensions are fine (CORPUS_FORMAT.md)

    video: str
    image_size: tuple[int, int]  # (width, height) [px]
    K: list[list[float]]
    dist: list[float] = Field(default_factory=lambda: [0.0] * 5)
    T_world_camera: list[list[float]]

    @field_validator("K", mode="before")
    @classmethod
    def _k(cls, v):
        return _matrix(v, 3, 3, "K")

    @field_validator("T_world_camera", mode="before")
    @classmethod
    def _t(cls, v):
        return _matrix(v, 4, 4, "T_world_camera")

    @field_validator("dist")
    @classmethod
    def _dist(cls, v):
        if len(v) not in (4, 5, 8):
            raise ValueError(f"dist must have 4, 5 or 8 coefficients, got {len(v)}")
        return v

    @field_validator("image_size")
    @classmethod
    def _size(cls, v):
        if v[0] <= 0 or v[1] <= 0:
            raise ValueError(f"image_size must be positive, got {list(v)}")
        return v


class TableSpec(BaseModel):
    model_config = ConfigDict(extra="allow")

    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    height: float = 0.0


class DemoSpec(BaseModel):
    """demo.json."""

    model_config = ConfigDict(extra="allow")

    fps: float = Field(gt=0)
    task: str = ""
    views: dict[str, ViewSpec]
    units: Literal["m", "cm", "mm"] = "m"
    table: TableSpec | None = None

    @field_validator("views")
    @classmethod
    def _views(cls, v):
        if not v:
            raise ValueError("views must name at least one view")
        for name in v:
            if not DEMO_ID_RE.fullmatch(name):
                raise ValueError(f"view name {name!r} is not a plain name")
        return v
