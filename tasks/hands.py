"""Stages ``hands_2d`` (per view, backend by ``hands_2d.backend``) and ``wrist_track``."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from howtransfer.errors import HandsError
from howtransfer.evaluation.hands import HandsEvalInput
from howtransfer.hands.active_hand import choose_label, select_active_hand
from howtransfer.hands.config import Hands2DConfig
from howtransfer.hands.gapfill import fill_views
from howtransfer.hands.mediapipe_backend import RegionDetector, detect_hands_mediapipe
from howtransfer.hands.models import HAND_LANDMARKER_DIR, HAND_LANDMARKER_FILE
from howtransfer.hands.precomputed import detections_from_table
from howtransfer.hands.reconstruct import reconstruct_wrist_track
from howtransfer.hands.roi import work_area
from howtransfer.hands.types import ViewHands
from howtransfer.hands.wilor_backend import detect_hands_wilor, load_wilor_predictor
from schemas.hands import HANDS_2D_SCHEMA, WRIST_TRACK_SCHEMA
from tasks.base import Stage, StageContext

REPO = Path(__file__).resolve().parents[1]
F32 = pa.float32()


def mediapipe_model_path(config: Hands2DConfig) -> Path:
    """``hands_2d.model_path``, else ``<repo>/.cache/models/hand_landmarker.task`` (`make models`)."""
    return Path(config.model_path) if config.model_path else REPO.joinpath(*HAND_LANDMARKER_DIR, HAND_LANDMARKER_FILE)


def _file_digest(path: Path, full: bool) -> str:
    if not path.is_file():
        return "missing"
    if not full:  # multi-GB checkpoints: name and size identify them well enough for the key
        return f"{path.name}:{path.stat().st_size}"
    return hashlib.sha256(path.read_bytes()).hexdigest()


def hands_2d_backend(config: Hands2DConfig) -> tuple[str, str]:
    """(backend name, model checksum) for the artifact key."""
    if config.backend == "mediapipe":
        return "mediapipe", _file_digest(mediapipe_model_path(config), full=True)
    if config.backend == "wilor":
        return "wilor", _file_digest(Path(config.wilor_checkpoint or "-"), full=False)
    return "precomputed", ""  # the parquet files are raw inputs: the ingest key covers them


def _fsl(values: np.ndarray, present: np.ndarray, width: int, type_: pa.DataType = F32) -> pa.Array:
    """(N, width) -> fixed_size_list<width>, null where ``present`` is False."""
    flat = pa.array(np.asarray(values, dtype=np.float64).reshape(-1), type_)
    return pa.FixedSizeListArray.from_arrays(flat, width, mask=pa.array(~np.asarray(present, dtype=bool)))


def _detect(ctx: StageContext, view: str, fps: float, n: int, cfg: Hands2DConfig, predictor=None, areas=None):
    if cfg.backend == "precomputed":
        path = ctx.demo_dir / f"hands_{view}.parquet"
        if not path.is_file():
            raise HandsError("hands.precomputed_missing", f"hands_2d.backend=precomputed but {path.name} is absent",
                             file=path.name)
        return detections_from_table(pq.read_table(path), n, view)
    if cfg.backend == "wilor":
        return list(detect_hands_wilor(ctx.frames(view), cfg, predictor))
    return list(detect_hands_mediapipe(ctx.frames(view), fps, cfg, model_asset_path=str(mediapipe_model_path(cfg)),
                                       work_area=(areas or {}).get(view)))


def compute_hands_2d(ctx: StageContext) -> pa.Table:
    cfg: Hands2DConfig = ctx.config
    info = ctx.demo_info()
    n, fps = int(info["n_frames"]), float(info["fps"])
    predictor = load_wilor_predictor(cfg) if cfg.backend == "wilor" else None
    areas = (work_area(ctx.cameras(), info["table_normal"], info["table_height"])
             if cfg.backend == "mediapipe" and "auto" in (cfg.roi, cfg.gap_fill) else {})
    dets = {view: _detect(ctx, view, fps, n, cfg, predictor, areas) for view in info["views"]}
    if cfg.backend == "mediapipe" and cfg.gap_fill == "auto":
        with RegionDetector(cfg, model_asset_path=str(mediapipe_model_path(cfg))) as detect:
            dets = fill_views(dets, {v: (lambda v=v: ctx.frames(v)) for v in dets}, ctx.cameras(),
                              choose_label(dets, cfg.hand), {v: detect.view((areas.get(v) or (None, None))[1]) for v in dets},
                              memory=cfg.gap_memory, patience=cfg.gap_patience,
                              skip_gaps=cfg.gap_skip_frames(fps),
                              small_px={v: cfg.small_hand_px(c.image_size) for v, c in ctx.cameras().items()},
                              factors=cfg.gap_depth_factors, n_variants=len(detect.variants), n_frames=n)
    label, views = select_active_hand(dets, n, cfg.hand, cfg.track_gate_px, cfg.relabel_tracks,
                                      cameras=ctx.cameras() if cfg.relabel_views else None)
    parts = []
    for view, vh in views.items():
        d = vh.detected
        parts.append(pa.table({
            "view": pa.array([view] * n), "frame": pa.array(np.arange(n, dtype=np.int32)),
            "detected": pa.array(d), "score": pa.array(vh.score, pa.float32(), mask=~d),
            "handedness": pa.array(list(vh.handedness), pa.string()),
            "keypoints_2d": _fsl(vh.keypoints_2d, d, 42), "bbox": _fsl(vh.bbox, d, 4),
            "mano_pose": _fsl(vh.mano_pose, np.isfinite(vh.mano_pose).all(1), 48),
            "mano_betas": _fsl(vh.mano_betas, np.isfinite(vh.mano_betas).all(1), 10),
            "wrist_quat_xyzw_camera": _fsl(vh.wrist_quat_xyzw_camera,
                                           np.isfinite(vh.wrist_quat_xyzw_camera).all(1), 4),
            "keypoints_3d_hand": _fsl(vh.hand_3d().reshape(n, 63), d & np.isfinite(vh.hand_3d()).all(axis=(1, 2)), 63),
        }, schema=HANDS_2D_SCHEMA))
    roi_frames = {v: len({d.frame for d in ds if d.source == "roi"}) for v, ds in dets.items()}
    gap_frames = {v: len({d.frame for d in ds if d.source == "gap"}) for v, ds in dets.items()}
    return pa.concat_tables(parts).replace_schema_metadata({
        "active_hand": label, "backend": cfg.backend, "roi_frames": json.dumps(roi_frames),
        "gap_frames": json.dumps(gap_frames)})


def _matrix(col: pa.ChunkedArray, width: int) -> np.ndarray:
    """fixed_size_list column -> (N, width) float64 with NaN rows for nulls."""
    arr = col.combine_chunks()
    out = np.full((len(arr), width), np.nan)
    valid = ~np.asarray(arr.is_null())
    if valid.any():
        out[valid] = np.asarray(arr.filter(pa.array(valid)).flatten(), dtype=np.float64).reshape(-1, width)
    return out


def view_hands_from_table(table: pa.Table) -> dict[str, ViewHands]:
    """hands_2d artifact -> {view: ViewHands}, frames in order."""
    out = {}
    for view in dict.fromkeys(table.column("view").to_pylist()):
        t = table.filter(pc.equal(table.column("view"), view)).sort_by("frame")
        n = t.num_rows
        out[view] = ViewHands(
            view=view, detected=np.asarray(t.column("detected")),
            score=np.asarray(t.column("score").to_numpy(zero_copy_only=False), dtype=np.float64),
            handedness=np.array(t.column("handedness").to_pylist(), dtype=object),
            keypoints_2d=_matrix(t.column("keypoints_2d"), 42).reshape(n, 21, 2),
            bbox=_matrix(t.column("bbox"), 4), mano_pose=_matrix(t.column("mano_pose"), 48),
            mano_betas=_matrix(t.column("mano_betas"), 10),
            wrist_quat_xyzw_camera=_matrix(t.column("wrist_quat_xyzw_camera"), 4),
            keypoints_3d_hand=_matrix(t.column("keypoints_3d_hand"), 63).reshape(n, 21, 3),
        )
    return out


def compute_wrist_track(ctx: StageContext) -> pa.Table:
    hands = ctx.table("hands_2d")
    label = (hands.schema.metadata or {}).get(b"active_hand", b"").decode() or None
    views = view_hands_from_table(hands)
    wt = reconstruct_wrist_track(views, ctx.cameras(), float(ctx.demo_info()["fps"]), ctx.config, handedness=label)
    v = wt.valid
    names = list(wt.reproj_err_px)
    joints_ok = np.isfinite(wt.joints_3d).any(axis=(1, 2))
    art_ok = np.isfinite(wt.articulation).all(axis=1)
    table = pa.table({
        "frame": pa.array(wt.frame), "valid": pa.array(v), "interpolated": pa.array(wt.interpolated),
        "wrist_pos_raw": _fsl(wt.pos_raw, v, 3, pa.float64()),
        "wrist_quat_xyzw_raw": _fsl(wt.quat_xyzw_raw, v, 4, pa.float64()),
        "wrist_pos": _fsl(wt.pos, v, 3, pa.float64()), "wrist_quat_xyzw": _fsl(wt.quat_xyzw, v, 4, pa.float64()),
        "joints_3d": _fsl(wt.joints_3d.reshape(-1, 63), joints_ok, 63),
        "articulation": pa.array([row.tolist() if ok else None for row, ok in zip(wt.articulation, art_ok, strict=True)],
                                 pa.list_(pa.float32())),
        "reproj_err_px": pa.array(np.stack([wt.reproj_err_px[n] for n in names], 1).tolist(), pa.list_(pa.float32())),
        "view_used": pa.array(np.stack([wt.view_used[n] for n in names], 1).tolist(), pa.list_(pa.bool_())),
        "source": pa.array(list(wt.source), pa.string()),
        "mono_reproj_err_px": pa.array(wt.mono_reproj_err_px, F32, mask=~np.isfinite(wt.mono_reproj_err_px)),
    }, schema=WRIST_TRACK_SCHEMA)
    return table.replace_schema_metadata({
        "views": json.dumps(names), "handedness": wt.handedness, "articulation_kind": wt.articulation_kind,
        "orientation_source": wt.orientation_source, "motion_model": wt.motion_model,
        "mono_scale": json.dumps({v: round(float(x), 6) for v, x in (wt.mono_scale or {}).items()}),
        "mono_metric": wt.mono_metric or "",
    })


def hands_eval_input(hands: pa.Table, track: pa.Table, annotations: dict | None) -> HandsEvalInput:
    """The artifacts of one demo (+ its annotations.json, if any) as input of ``evaluate_hands``."""
    views = view_hands_from_table(hands)
    names = json.loads((track.schema.metadata or {}).get(b"views", b"[]"))
    t = track.sort_by("frame")
    n = t.num_rows
    rep = np.array([[np.nan if x is None else x for x in row] for row in t.column("reproj_err_px").to_pylist()])
    gt = None
    wrist = (annotations or {}).get("wrist")
    if wrist is not None:
        gt = np.full((n, 7), np.nan)
        for i, row in enumerate(wrist[:n]):
            if row is not None:
                gt[i] = row
    return HandsEvalInput(
        detected={v: vh.detected for v, vh in views.items()},
        reproj_err_px={v: rep[:, i] for i, v in enumerate(names)},
        pos_raw=_matrix(t.column("wrist_pos_raw"), 3), pos=_matrix(t.column("wrist_pos"), 3),
        quat_xyzw_raw=_matrix(t.column("wrist_quat_xyzw_raw"), 4), quat_xyzw=_matrix(t.column("wrist_quat_xyzw"), 4),
        gt_wrist=gt,
    )


HANDS_2D = Stage("hands_2d", "8", ("ingest", "calibration"), HANDS_2D_SCHEMA, compute_hands_2d,
                 config_section="hands_2d", backend=hands_2d_backend)
# wrist_track 8: a view's 2D keypoints smoothed in time before its single-view solve (7 was the
# unmerged branch `mono`)
WRIST_TRACK = Stage("wrist_track", "8", ("calibration", "hands_2d"), WRIST_TRACK_SCHEMA, compute_wrist_track,
                    config_section="wrist_track")
