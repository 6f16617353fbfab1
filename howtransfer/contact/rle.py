"""COCO-style uncompressed run-length encoding of binary masks (numpy only).

Runs are counted in column-major (Fortran) order starting with a run of zeros, exactly
as ``pycocotools`` does, so masks round-trip with other tools.
"""

from __future__ import annotations

import numpy as np


def encode(mask: np.ndarray) -> list[int]:
    """(H, W) bool mask -> run lengths (first run counts zeros, may be 0)."""
    flat = np.asarray(mask, dtype=bool).ravel(order="F")
    if flat.size == 0:
        return []
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate(([0], change, [flat.size]))
    runs = np.diff(bounds).tolist()
    if flat[0]:
        runs.insert(0, 0)
    return [int(r) for r in runs]


def decode(counts: list[int] | np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Run lengths + (H, W) -> (H, W) bool mask. Raises ValueError if the runs do not fill it."""
    counts = np.asarray(counts, dtype=np.int64)
    h, w = int(shape[0]), int(shape[1])
    if counts.sum() != h * w:
        raise ValueError(f"RLE covers {int(counts.sum())} pixels, expected {h * w} for shape {(h, w)}")
    values = np.zeros(len(counts), dtype=bool)
    values[1::2] = True
    flat = np.repeat(values, counts)
    return flat.reshape((w, h)).T.copy()


def area(counts: list[int] | np.ndarray) -> int:
    """Number of foreground pixels of an RLE."""
    return int(np.asarray(counts, dtype=np.int64)[1::2].sum())
