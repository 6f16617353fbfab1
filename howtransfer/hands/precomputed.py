"""The ``precomputed`` backend: a view's ``hands_<view>.parquet`` (CORPUS_FORMAT.md), already read.

Pure: takes the ``pa.Table`` (the task reads the file) and returns HandDetections. Every problem
of the table is collected and reported at once as HandsError ``hands.precomputed_invalid``.
The optional ``keypoints_3d_hand`` (63 = 21 x (x, y, z) metric hand-centred keypoints [m], as
MediaPipe's world landmarks) feeds the single-view estimate; a null or non-finite row means "no
metric hand in this frame", never an error.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from howtransfer.errors import HandsError
from howtransfer.hands.types import MANO_BETAS_DIM, MANO_POSE_DIM, HandDetection

REQUIRED = {"frame": 1, "score": 1, "handedness": 1, "keypoints_2d": 42}
OPTIONAL = {"bbox": 4, "mano_pose": MANO_POSE_DIM, "mano_betas": MANO_BETAS_DIM, "keypoints_3d_hand": 63}


def _matrix(table: pa.Table, name: str, width: int, problems: list[str]) -> np.ndarray | None:
    """A fixed-size-list (or list) column as an (N, width) float array, NaN for null rows."""
    col = table.column(name).combine_chunks()
    n = len(col)
    out = np.full((n, width), np.nan)
    if n == 0:
        return out
    values = col.to_pylist()
    for i, v in enumerate(values):
        if v is None:
            continue
        if len(v) != width:
            problems.append(f"column {name!r} row {i} has {len(v)} values, expected {width}")
            return None
        out[i] = np.asarray([np.nan if x is None else x for x in v], dtype=np.float64)
    return out


def detections_from_table(table: pa.Table, n_frames: int, view: str = "") -> list[HandDetection]:
    """Rows of a hands_<view>.parquet table -> HandDetections (frames without a row: no hand)."""
    problems: list[str] = []
    missing = [c for c in REQUIRED if c not in table.column_names]
    if missing:
        problems.append(f"missing column(s) {missing}; has {table.column_names}")
        raise HandsError("hands.precomputed_invalid", f"hands_{view}.parquet: " + "; ".join(problems))
    frame = np.asarray(table.column("frame").to_pylist(), dtype=object)
    if any(f is None for f in frame):
        problems.append("column 'frame' has nulls")
    frame = np.array([-1 if f is None else f for f in frame], dtype=np.int64)
    bad = (frame < 0) | (frame >= n_frames)
    if bad.any():
        problems.append(f"frame index {int(frame[bad][0])} outside [0, {n_frames})")
    score = np.asarray([np.nan if s is None else s for s in table.column("score").to_pylist()], dtype=np.float64)
    if np.any((score < 0) | (score > 1)):
        problems.append("column 'score' outside [0, 1]")
    hand = table.column("handedness").to_pylist()
    wrong = sorted({str(h) for h in hand if h not in ("right", "left")})
    if wrong:
        problems.append(f"handedness must be 'right' or 'left', got {wrong}")
    kp = _matrix(table, "keypoints_2d", 42, problems)
    if kp is not None and not np.isfinite(kp).all():
        problems.append("keypoints_2d has null or non-finite values")
    extra = {name: _matrix(table, name, w, problems) if name in table.column_names else None
             for name, w in OPTIONAL.items()}
    if problems:
        raise HandsError("hands.precomputed_invalid", f"hands_{view}.parquet: " + "; ".join(problems))

    def row(name: str, i: int) -> np.ndarray | None:
        m = extra[name]
        return None if m is None or not np.isfinite(m[i]).all() else m[i]

    return [
        HandDetection(frame=int(frame[i]), score=float(score[i]), handedness=hand[i],
                      keypoints_2d=kp[i].reshape(21, 2), bbox=row("bbox", i), mano_pose=row("mano_pose", i),
                      mano_betas=row("mano_betas", i),
                      keypoints_3d_hand=None if (k3 := row("keypoints_3d_hand", i)) is None else k3.reshape(21, 3))
        for i in range(table.num_rows)
    ]
