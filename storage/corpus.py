"""The corpus reader: every check of CORPUS_FORMAT.md, each with a stable reason code.

Reading is split so that a warm run stays cheap: :func:`scan_demo` does the checks that need
no decoding (id, demo.json, files, symlinks, calibration) and lists the input files whose
contents make the ingest key; :func:`check_media` decodes the videos (frame counts,
truncation, sizes, depth, precomputed detections) and runs only when ingest recomputes.

Reason codes::

    demo.bad_id  demo.missing_json  demo.malformed_json  demo.invalid_json  demo.too_few_views
    demo.symlink_escape  video.missing  video.unreadable  video.truncated  video.frame_sequence_gap
    video.frame_count_mismatch  video.size_mismatch  calibration.bad_intrinsics
    calibration.not_rigid  depth.unreadable  depth.frame_count_mismatch  hands.precomputed_invalid
    annotations.malformed (evaluate only: :func:`read_annotations`)
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from pydantic import ValidationError

from howtransfer.errors import CalibrationError, CorpusError, HowTransferError, VideoError
from schemas.corpus import DEMO_ID_RE, UNIT_TO_METRES, DemoSpec
from schemas.ingest import PRECOMPUTED_HANDS_OPTIONAL, PRECOMPUTED_HANDS_REQUIRED
from storage.video import list_frame_files, probe_video, read_depth

ANNOTATIONS = "annotations.json"
RIGID_TOL = 1e-4  # CORPUS_FORMAT.md: reject when ||R^T R - I|| > 1e-4 or det R < 0


@dataclass(frozen=True)
class ViewSource:
    """Where one view's frames live, relative to the demo folder."""

    name: str
    video: str  # "left.mp4" or "left/" (a frame folder)
    is_folder: bool
    frame_files: tuple[str, ...] = ()  # for folders: "left/000000.png", ...
    depth_files: tuple[str, ...] = ()  # "depth_left/000000.png", ... (may be empty)
    hands_file: str | None = None  # "hands_left.parquet" when present


@dataclass(frozen=True)
class DemoSource:
    """A demo that passed the cheap checks; calibration already in metres."""

    demo_id: str
    demo_dir: Path
    spec: DemoSpec
    views: dict[str, ViewSource]
    K: dict[str, np.ndarray] = field(repr=False)
    dist: dict[str, np.ndarray] = field(repr=False)
    T_world_camera: dict[str, np.ndarray] = field(repr=False)  # translations in metres

    def input_files(self) -> list[str]:
        """Every file conversion reads, relative to the demo folder, sorted (annotations excluded)."""
        files = {"demo.json"}
        for v in self.views.values():
            files.update(v.frame_files if v.is_folder else (v.video,))
            files.update(v.depth_files)
            if v.hands_file:
                files.add(v.hands_file)
        return sorted(files)


def list_demos(corpus: Path) -> list[str]:
    """Names of every folder in the corpus (bad ids included, so they can be reported).

    Hidden folders (``.git``, a writer's ``.tmp-*``) are not demos and are skipped.
    """
    if not corpus.is_dir():
        raise CorpusError("corpus.missing", f"corpus folder {corpus} does not exist")
    return sorted(p.name for p in corpus.iterdir() if p.is_dir() and not p.name.startswith("."))


def _inside(demo_dir: Path, rel: str, demo_id: str) -> Path:
    """The path of ``rel`` in the demo, refusing symlinks that resolve outside the demo folder."""
    p = demo_dir / rel
    real = p.resolve()
    if real != demo_dir and demo_dir not in real.parents:
        raise CorpusError("demo.symlink_escape", f"{rel} resolves outside the demo folder (to {real})",
                          demo=demo_id, file=rel)
    return p


def check_calibration(view: str, K: np.ndarray, T: np.ndarray, *, demo: str) -> None:
    """Raise ``calibration.bad_intrinsics`` / ``calibration.not_rigid`` for an unusable view."""
    if not (K[0, 0] > 0 and K[1, 1] > 0) or not np.allclose(K[2], [0, 0, 1]) or not np.isfinite(K).all():
        raise CalibrationError("calibration.bad_intrinsics",
                               f"view {view!r}: K needs positive focal lengths and last row [0, 0, 1], got {K.tolist()}",
                               demo=demo, file="demo.json")
    R = T[:3, :3]
    err = float(np.linalg.norm(R.T @ R - np.eye(3)))
    if not np.isfinite(T).all() or not np.allclose(T[3], [0, 0, 0, 1]) or err > RIGID_TOL or np.linalg.det(R) < 0:
        raise CalibrationError("calibration.not_rigid",
                               f"view {view!r}: T_world_camera is not a rigid transform "
                               f"(||R^T R - I|| = {err:.2e}, det R = {np.linalg.det(R):.4f})",
                               demo=demo, file="demo.json")


def scan_demo(corpus: Path, demo_id: str, *, min_views: int = 2) -> DemoSource:
    """The cheap checks of one demo; raises a :class:`HowTransferError` naming demo, file, reason."""
    if not DEMO_ID_RE.fullmatch(demo_id):
        raise CorpusError("demo.bad_id", f"demo id {demo_id!r} does not match {DEMO_ID_RE.pattern}", demo=demo_id)
    demo_dir = (corpus / demo_id).resolve()
    meta = _inside(demo_dir, "demo.json", demo_id)
    if not meta.is_file():
        raise CorpusError("demo.missing_json", "demo.json is missing", demo=demo_id, file="demo.json")
    try:
        raw = json.loads(meta.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CorpusError("demo.malformed_json", f"demo.json is not valid JSON: {exc}", demo=demo_id,
                          file="demo.json") from exc
    try:
        spec = DemoSpec.model_validate(raw)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise CorpusError("demo.invalid_json", f"demo.json: {problems}", demo=demo_id, file="demo.json") from exc
    if len(spec.views) < min_views:
        raise CorpusError("demo.too_few_views", f"{len(spec.views)} view(s), at least {min_views} needed",
                          demo=demo_id, file="demo.json")
    scale = UNIT_TO_METRES[spec.units]
    views, Ks, dists, Ts = {}, {}, {}, {}
    for name, v in spec.views.items():
        K = np.asarray(v.K, dtype=np.float64)
        T = np.asarray(v.T_world_camera, dtype=np.float64)
        check_calibration(name, K, T, demo=demo_id)
        T = T.copy()
        T[:3, 3] *= scale
        Ks[name], dists[name], Ts[name] = K, np.asarray(v.dist, dtype=np.float64), T
        views[name] = _scan_view(demo_dir, demo_id, name, v.video)
    return DemoSource(demo_id, demo_dir, spec, views, Ks, dists, Ts)


def _scan_view(demo_dir: Path, demo_id: str, name: str, video: str) -> ViewSource:
    rel = video.rstrip("/")
    path = _inside(demo_dir, rel, demo_id)
    if not path.exists():
        raise VideoError("video.missing", f"view {name!r}: {video} does not exist", demo=demo_id, file=video)
    frame_files: tuple[str, ...] = ()
    if path.is_dir():
        try:
            files = list_frame_files(path)
        except HowTransferError as exc:
            raise exc.located(demo=demo_id) from None
        if not files:
            raise VideoError("video.missing", f"view {name!r}: frame folder {video} has no 000000.png ...",
                             demo=demo_id, file=video)
        frame_files = tuple(f"{rel}/{f.name}" for f in files)
        for f in frame_files:
            _inside(demo_dir, f, demo_id)
    depth_files: tuple[str, ...] = ()
    depth_dir = demo_dir / f"depth_{name}"
    if depth_dir.exists():
        _inside(demo_dir, f"depth_{name}", demo_id)
        try:
            depth_files = tuple(f"depth_{name}/{f.name}" for f in list_frame_files(depth_dir))
        except HowTransferError as exc:
            raise exc.located(demo=demo_id) from None
        for f in depth_files:
            _inside(demo_dir, f, demo_id)
    hands = f"hands_{name}.parquet"
    hands_file = hands if (demo_dir / hands).exists() and _inside(demo_dir, hands, demo_id) else None
    return ViewSource(name, rel + ("/" if path.is_dir() else ""), path.is_dir(), frame_files, depth_files, hands_file)


def content_digest(demo: DemoSource) -> str:
    """blake2b over the names and bytes of every input file (the ingest key's source part)."""
    h = hashlib.blake2b(digest_size=20)
    for rel in demo.input_files():
        h.update(rel.encode() + b"\0")
        with open(demo.demo_dir / rel, "rb") as f:
            while chunk := f.read(1 << 20):
                h.update(chunk)
        h.update(b"\1")
    return h.hexdigest()


def check_media(demo: DemoSource) -> int:
    """Decode every view; returns the common frame count or raises a ``video.*`` / ``depth.*`` error."""
    counts = {}
    for name, v in demo.views.items():
        want = tuple(demo.spec.views[name].image_size)
        try:
            if v.is_folder:
                import cv2  # local: only folders need it here

                first = cv2.imread(str(demo.demo_dir / v.frame_files[0]), cv2.IMREAD_UNCHANGED)
                if first is None:
                    raise VideoError("video.unreadable", f"cannot read {v.frame_files[0]}", file=v.frame_files[0])
                n, size = len(v.frame_files), (first.shape[1], first.shape[0])
            else:
                n, size = probe_video(demo.demo_dir / v.video)
        except HowTransferError as exc:
            raise exc.located(demo=demo.demo_id, file=v.video) from None
        if size != want:
            raise VideoError("video.size_mismatch", f"view {name!r}: frames are {size[0]}x{size[1]}, demo.json "
                             f"says {want[0]}x{want[1]}", demo=demo.demo_id, file=v.video)
        counts[name] = n
        if v.depth_files:
            if len(v.depth_files) != n:
                raise VideoError("depth.frame_count_mismatch", f"view {name!r}: {len(v.depth_files)} depth frames "
                                 f"for {n} colour frames", demo=demo.demo_id, file=f"depth_{name}/")
            try:
                read_depth(demo.demo_dir / v.depth_files[0])
            except HowTransferError as exc:
                raise exc.located(demo=demo.demo_id, file=v.depth_files[0]) from None
    if len(set(counts.values())) != 1:
        raise VideoError("video.frame_count_mismatch", f"views have different frame counts {counts}",
                         demo=demo.demo_id, file=", ".join(v.video for v in demo.views.values()))
    n_frames = next(iter(counts.values()))
    for v in demo.views.values():
        if v.hands_file:
            check_precomputed_hands(demo, v.hands_file, n_frames)
    return n_frames


def check_precomputed_hands(demo: DemoSource, rel: str, n_frames: int) -> None:
    """hands_<view>.parquet must follow CORPUS_FORMAT.md: column types, frames in range, unique."""
    try:
        table = pq.read_table(demo.demo_dir / rel)
    except Exception as exc:
        raise CorpusError("hands.precomputed_invalid", f"not a readable Parquet file: {exc}", demo=demo.demo_id,
                          file=rel) from exc
    problems = []
    for name, typ in {**PRECOMPUTED_HANDS_REQUIRED, **PRECOMPUTED_HANDS_OPTIONAL}.items():
        if name not in table.column_names:
            if name in PRECOMPUTED_HANDS_REQUIRED:
                problems.append(f"missing column {name!r}")
        elif not table.schema.field(name).type.equals(typ):
            problems.append(f"column {name!r} is {table.schema.field(name).type}, expected {typ}")
    if not problems:
        frames = table.column("frame").to_numpy(zero_copy_only=False)
        if len(frames) and (frames.min() < 0 or frames.max() >= n_frames):
            problems.append(f"frame indices outside [0, {n_frames - 1}]")
        if len(np.unique(frames)) != len(frames):
            problems.append("a frame appears more than once")
    if problems:
        raise CorpusError("hands.precomputed_invalid", "; ".join(problems), demo=demo.demo_id, file=rel)


def read_annotations(corpus: Path | str, demo_id: str) -> dict | None:
    """A demo's ``annotations.json`` as a dict, None when the demo has none; raises
    ``annotations.malformed`` naming the file when it is not a JSON object (only evaluate reads it)."""
    path = Path(corpus) / demo_id / ANNOTATIONS
    if not path.is_file():
        return None
    try:
        ann = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CorpusError("annotations.malformed", f"{ANNOTATIONS} is not valid JSON: {exc}", demo=demo_id,
                          file=str(path)) from exc
    if not isinstance(ann, dict):
        raise CorpusError("annotations.malformed", f"{ANNOTATIONS} must hold a JSON object, not "
                          f"{type(ann).__name__}", demo=demo_id, file=str(path))
    return ann
