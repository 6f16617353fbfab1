"""A second pass on the frames a view misses (issue 14): where to look again, and whether a hand
found there is the hand.

The first pass (the backend over the whole video) misses a hand that is small, dim, blurred or
moving fast: on the real caliscope recording (6 fps) both views lose the hand in the frame after
they first see it, although it is plainly there. The second pass searches only those frames,
in regions (boxes (x0, y0, x1, y1) in raw pixels) where the hand should be:

- around the view's own last detection, at most ``memory`` frames back (forwards), and around
  its next detection (backwards: the frames before a hand is first found), each found frame
  carrying the search on to the next (chained);
- around the boxes the other view's hand of that frame predicts: its metric hand (PnP of the
  detector's 3D keypoints, mono.py) placed along that view's rays at ``factors`` of its
  estimated depth (depth from a hand's size is ~10 % off on real video) and projected into
  this view.

A hand found in a region is kept when it triangulates as one hand with the other view's hand
of that frame (:func:`howtransfer.hands.active_hand.stereo_consistency`, with its palm-size
check: a hand misplaced along the epipolar line triangulates with a small reprojection error
but at a wrong depth, so at a wrong size; on the make-demo lay_down one such hand, 4.9 px
reprojection error, 1.43x the palm size, put the wrist 44 mm off and moved the smoothed track by
up to 50 mm over 100 frames), or, where no other view has the hand in
that frame, when it was found with the backend's normal settings (``strict``); variants that
find more and also find false hands (a contrast-stretched region, a lower palm confidence: on
caliscope they find "hands" on the face) are kept only when the other view confirms them.

The detector is a callable ``detect(rgb, region, frame, variant) -> [HandDetection]``
(variant 0 = normal, higher = the relaxed variants in order), so this module does not depend
on a backend.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

from howtransfer.geometry.camera import CameraModel
from howtransfer.hands.active_hand import stereo_consistency
from howtransfer.hands.mono import solve_hand_pose
from howtransfer.hands.types import HandDetection

NEAR = 1.0  # a detection within this x the box's size of a searched box is the hand seen already
SIZE_RATIO = 2.0
SAME = 0.5  # boxes closer than this x their size are searched once (distinct)  # a hand found in a region is within this factor of the size of the box it was searched from

Detect = Callable[[np.ndarray, np.ndarray, int, int], list[HandDetection]]


def _side(box: np.ndarray) -> float:
    return float(max(box[2] - box[0], box[3] - box[1]))


def predicted_boxes(det: HandDetection, cam_from: CameraModel, cam_to: CameraModel,
                    factors: Sequence[float]) -> list[np.ndarray]:
    """Boxes in ``cam_to`` of the hand ``det`` of ``cam_from`` at each factor of its PnP depth
    (the hand scaled about ``cam_from``'s centre); none without metric keypoints, when the solve
    fails, or where the hand projects behind ``cam_to`` or outside its image. Never raises."""
    if det.keypoints_3d_hand is None:
        return []
    T, _ = solve_hand_pose(cam_from, det.keypoints_2d, det.keypoints_3d_hand)
    if T is None:
        return []
    X = np.asarray(det.keypoints_3d_hand, dtype=np.float64).reshape(-1, 3)
    Jc = X @ T[:3, :3].T + T[:3, 3]
    W, H = cam_to.image_size
    out = []
    for s in factors:
        Pc = np.concatenate([s * Jc, np.ones((len(Jc), 1))], axis=1)
        Pw = (cam_from.T_world_camera @ Pc.T).T[:, :3]
        if not (cam_to.to_camera(Pw)[:, 2] > 1e-3).all():
            continue
        with np.errstate(invalid="ignore", over="ignore"):
            p = cam_to.project(Pw)
        if not np.isfinite(p).all():
            continue
        box = np.array([p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()])
        if box[2] < 0 or box[3] < 0 or box[0] > W - 1 or box[1] > H - 1 or _side(box) < 2.0:
            continue
        out.append(np.clip(box, 0, [W - 1, H - 1, W - 1, H - 1]))
    return out


def stereo_check(cam: CameraModel, det: HandDetection, others: Sequence[tuple[CameraModel, HandDetection]]
                 ) -> bool | None:
    """True when ``det`` triangulates as one hand with every other view's hand of its frame,
    False when with any not, None when there is none to check against."""
    if not others:
        return None
    for cam_o, d_o in others:
        err = stereo_consistency([cam, cam_o], [det], [d_o])
        if not np.isfinite(err[0]):
            return False
    return True


def distinct(boxes: Sequence[np.ndarray]) -> list[np.ndarray]:
    """``boxes`` without those whose centre lies within SAME x the side of one kept before and
    whose size is within 1.5x of it: the region searched around that one holds it (a region is
    3-6 box sides, config.region_scale), so it would cost a detector call for nothing."""
    kept: list[np.ndarray] = []
    for b in boxes:
        c, s = (b[:2] + b[2:]) / 2, _side(b)
        if not any(np.abs(c - (k[:2] + k[2:]) / 2).max() <= SAME * _side(k) and 1 / 1.5 <= s / max(_side(k), 1e-9) <= 1.5
                   for k in kept):
            kept.append(b)
    return kept


def fill_gaps(frames: Iterable[tuple[int, np.ndarray]], detections: Sequence[HandDetection], label: str,
              detect: Detect, *, memory: int, patience: int | None = None, skip_gaps: int = 0,
              small_px: float | None = None, n_variants: int = 1,
              hints: Mapping[int, Sequence[np.ndarray]] | None = None,
              check: Callable[[HandDetection], bool | None] | None = None,
              n_frames: int | None = None) -> list[HandDetection]:
    """The hands found in one view's missed frames (module docstring), in frame order.

    frames: (index, RGB) in increasing order (decoded again; frames needing no search are
    skipped without a detector call, and nothing is decoded when no frame needs one, if
    ``frames`` is lazy); detections: the view's first-pass detections; label: the active
    hand's ("right" / "left"; a frame with a detection of it is not missed, and its box is
    what the search starts from); hints: {frame: boxes predicted from other views};
    check(det) -> bool | None: :func:`stereo_check` against the other views of that frame;
    patience: searches give up after this many frames searched in vain in a row (forwards
    since the last hand, backwards from the next; default ``memory``): a hand that has left the
    view or is hidden costs that many searches, not ``memory`` (pass 1 finds it again when it
    comes back); not for a small hand (below), searched in every frame within ``memory``;
    skip_gaps: runs of at most this many missed frames between two first-pass hands are not
    searched (the wrist track interpolates them), unless the hand before the gap
    is smaller than ``small_px`` (its box's larger side): a large hand missed for a few frames
    is mostly a pose or an occlusion that a region does not fix (on the 640x480 corpus 1 search
    in 5 found it), a small one mostly the palm detector's resolution, which a region fixes
    (bench/hands_small_bench.py, docs/RESULTS.md issue 14 session 9); n_frames: the video's
    length, when known (else frames up to ``memory`` after the last detection may be decoded
    only to find that they do not exist).
    """
    hints = hints or {}
    patience = memory if patience is None else patience
    check = check or (lambda d: None)
    have: dict[int, np.ndarray] = {}
    anyd: dict[int, list[np.ndarray]] = {}
    for d in sorted(detections, key=lambda d: -float(d.score)):
        f = int(d.frame)
        anyd.setdefault(f, []).append(np.asarray(d.keypoints_2d, dtype=np.float64)[0])
        if d.handedness == label and f not in have:
            have[f] = np.asarray(d.bbox, dtype=np.float64)
    if not have and not hints:
        return []
    det_frames = np.array(sorted(have))

    def near(f: int) -> bool:
        i = np.searchsorted(det_frames, f)
        if (0 < i < len(det_frames) and det_frames[i] - det_frames[i - 1] - 1 <= skip_gaps
                and (small_px is None or _side(have[int(det_frames[i - 1])]) >= small_px)):
            return False  # a short gap between two large hands: the wrist track interpolates it
        if f in hints:
            return True
        if not len(det_frames):
            return False
        gaps = [abs(int(det_frames[j]) - f) for j in (i - 1, i) if 0 <= j < len(det_frames)]
        return min(gaps) <= memory

    def small(box: np.ndarray | None) -> bool:
        return small_px is not None and box is not None and _side(box) < small_px

    def other_label_there(f: int, box: np.ndarray) -> bool:
        """A detection of the other label near where the hand was (its wrist in the box grown
        by its size on each side, about the region searched): most likely the same hand,
        mislabelled (the label vote along the tracks relabels it; the caliscope left view
        calls the left hand "right" in 12 frames); searching again would find it twice."""
        m = NEAR * _side(box)
        return any(box[0] - m <= w[0] <= box[2] + m and box[1] - m <= w[1] <= box[3] + m for w in anyd.get(f, []))

    def search(rgb: np.ndarray, f: int, boxes: Sequence[np.ndarray]) -> HandDetection | None:
        boxes = distinct([b for b in boxes if not other_label_there(f, b)])
        for variant in range(n_variants):
            for box in boxes:
                for d in detect(rgb, box, f, variant):
                    r = _side(np.asarray(d.bbox)) / max(_side(box), 1.0)
                    if not 1.0 / SIZE_RATIO <= r <= SIZE_RATIO:
                        continue
                    ok = check(d)
                    if ok or (ok is None and variant == 0):
                        return d
        return None

    end = max([*have, *hints]) + memory + 1
    needed = [f for f in range(end if n_frames is None else min(end, n_frames)) if f not in have and near(f)]
    if not needed:
        return []

    out: list[HandDetection] = []
    fails = 0  # frames searched in vain since the last hand
    last: tuple[int, np.ndarray] | None = None
    waiting: list[tuple[int, np.ndarray]] = []  # missed, not found, after `last`: searched backwards later
    for index, rgb in frames:
        f = int(index)
        if f > needed[-1] and not waiting:
            break
        box = have.get(f)
        if box is None:
            if not near(f):
                continue
            d = None
            boxes = ([last[1]] if last is not None and f - last[0] <= memory else []) + list(hints.get(f, []))
            if boxes and (fails < patience or small(last[1] if last is not None else None)):
                d = search(rgb, f, boxes)
                fails += d is None
            if d is None:
                waiting = [(j, im) for j, im in waiting if f - j < memory] + [(f, rgb)]
                continue
            out.append(d)
            box = np.asarray(d.bbox, dtype=np.float64)
        g, b, misses = f, box, 0  # backwards from here, chained through what is found
        for j, im in reversed(waiting):
            if g - j > memory or (misses >= patience and not small(b)):
                break
            d = search(im, j, [b])
            if d is not None:
                out.append(d)
                g, b, misses = j, np.asarray(d.bbox, dtype=np.float64), 0
            else:
                misses += 1
        waiting, fails = [], 0
        last = (f, box)
    return sorted(out, key=lambda d: int(d.frame))


def fill_views(detections_per_view: Mapping[str, Sequence[HandDetection]],
               frames: Mapping[str, Callable[[], Iterable[tuple[int, np.ndarray]]]],
               cameras: Mapping[str, CameraModel] | None, label: str, detect: Detect | Mapping[str, Detect], *,
               memory: int,
               patience: int | None = None, skip_gaps: int = 0, small_px: Mapping[str, float] | None = None,
               factors: Sequence[float] = (1.0,), n_variants: int = 1, n_frames: int | None = None
               ) -> dict[str, list[HandDetection]]:
    """{view: first-pass detections + those :func:`fill_gaps` finds}, view by view in order;
    each view's hints and checks come from the other views' hands of ``label`` found so far
    (without a camera for a view: its own detections only, unchecked).

    frames: {view: () -> (index, RGB) iterator} (called once per view, only when a search is due);
    small_px: {view: hand size [px] below which short gaps are searched too} (see :func:`fill_gaps`);
    detect: one detector for every view, or {view: detector}.
    """
    out = {v: list(ds) for v, ds in detections_per_view.items()}
    cams = cameras or {}
    for v in out:
        others: dict[int, list[tuple[CameraModel, HandDetection]]] = {}
        hints: dict[int, list[np.ndarray]] = {}
        mine = {int(d.frame) for d in out[v] if d.handedness == label}
        if v in cams:
            for u, ds in out.items():
                if u == v or u not in cams:
                    continue
                best: dict[int, HandDetection] = {}
                for d in ds:
                    if d.handedness == label and (int(d.frame) not in best or d.score > best[int(d.frame)].score):
                        best[int(d.frame)] = d
                for f, d in best.items():
                    others.setdefault(f, []).append((cams[u], d))
                    if f not in mine:  # only a missed frame is searched: no PnP solve for the others
                        hints.setdefault(f, []).extend(predicted_boxes(d, cams[u], cams[v], factors))
        hints = {f: b for f, b in hints.items() if b}

        def lazy(v=v):
            yield from frames[v]()

        def check(d: HandDetection, v=v, others=others) -> bool | None:
            return stereo_check(cams[v], d, others.get(int(d.frame), [])) if v in cams else None

        out[v] += fill_gaps(lazy(), out[v], label, detect[v] if isinstance(detect, Mapping) else detect, memory=memory, patience=patience, skip_gaps=skip_gaps,
                            small_px=(small_px or {}).get(v), n_variants=n_variants,
                            hints=hints,
                            check=check, n_frames=n_frames)
    return out
