"""Choose one active hand per view, consistently over time (paper App. B: one active hand).

Labels are first made consistent along tracks (``relabel_tracks``, design, issue 14): within one
view, a detection continues the track whose last wrist keypoint (at most ``MAX_GAP`` frames back)
is nearest, within ``gate_px`` or the previous hand box's diagonal; every detection of a track
takes the track's score-weighted majority label (an ambiguous track, under DECISIVE of the
score, takes the configured hand). MediaPipe flips the label of a hand seen edge-on
or from the back for a few frames (the caliscope recording: 7 frames of the left hand called
"right" in one view), which would otherwise drop those frames or mix the hands. With the
cameras, tracks of two views that triangulate as one hand also pool their votes
(:func:`relabel_across_views`): a small hand mislabelled in one view takes the pooled label.

Rule: the active hand's label is the configured ``hand`` ("right"/"left"); with ``auto`` it is the
label with the larger total detector score over all views and frames (ties: "right"). In each
frame only detections with that label are candidates; among several (a detector may label both
hands alike), the one whose wrist keypoint is nearest to the previous choice of that view within
``gate_px`` wins, else the highest score. Detections of the other label are never used.
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from howtransfer.errors import HandsError
from howtransfer.geometry.camera import CameraModel
from howtransfer.geometry.triangulation import triangulate
from howtransfer.hands.types import N_KEYPOINTS, HandDetection, ViewHands


def choose_label(detections_per_view: Mapping[str, Sequence[HandDetection]], hand: str) -> str:
    """'right' / 'left' as configured, or for 'auto' the label with the most total score."""
    if hand in ("right", "left"):
        return hand
    total = {"right": 0.0, "left": 0.0}
    for dets in detections_per_view.values():
        for d in dets:
            if d.handedness in total:
                total[d.handedness] += float(d.score)
    return "left" if total["left"] > total["right"] else "right"


def select_view(detections: Sequence[HandDetection], label: str, gate_px: float) -> list[HandDetection]:
    """At most one detection per frame of one view (see module docstring)."""
    by_frame: dict[int, list[HandDetection]] = defaultdict(list)
    for d in detections:
        if d.handedness == label:
            by_frame[int(d.frame)].append(d)
    chosen: list[HandDetection] = []
    last: np.ndarray | None = None
    for f in sorted(by_frame):
        cands = by_frame[f]
        pick = max(cands, key=lambda d: d.score)
        if last is not None and len(cands) > 1:
            dist = [float(np.linalg.norm(np.asarray(d.keypoints_2d)[0] - last)) for d in cands]
            i = int(np.argmin(dist))
            if dist[i] <= gate_px:
                pick = cands[i]
        chosen.append(pick)
        last = np.asarray(pick.keypoints_2d, dtype=np.float64)[0]
    return chosen


MAX_GAP = 3  # frames a track may miss and still be continued


DECISIVE = 2.0 / 3.0  # a track's label needs this share of its score; below it the track is ambiguous


def _tracks(detections: Sequence[HandDetection], gate_px: float) -> tuple[list[int], int]:
    """(track index of each detection, number of tracks) of one view (module docstring)."""
    order = sorted(range(len(detections)), key=lambda i: (int(detections[i].frame), -float(detections[i].score)))
    tracks: list[dict] = []  # {"uv": last wrist, "frame": last frame, "diag": last box diagonal}
    member = [0] * len(detections)
    for i in order:
        d = detections[i]
        f = int(d.frame)
        kp = np.asarray(d.keypoints_2d, dtype=np.float64)
        best, best_dist = None, np.inf
        for k, tr in enumerate(tracks):
            if tr["frame"] >= f or f - tr["frame"] > MAX_GAP:  # one detection per track and frame
                continue
            dist = float(np.linalg.norm(kp[0] - tr["uv"]))
            if dist <= max(gate_px, tr["diag"]) and dist < best_dist:
                best, best_dist = k, dist
        if best is None:
            tracks.append({})
            best = len(tracks) - 1
        tr = tracks[best]
        tr.update(uv=kp[0], frame=f, diag=float(np.hypot(*(kp.max(axis=0) - kp.min(axis=0)))))
        member[i] = best
    return member, len(tracks)


def _vote(votes: Mapping[str, float], prefer: str | None) -> str:
    """The score-weighted majority label; ``prefer`` when the majority is under DECISIVE."""
    best = max(sorted(votes), key=lambda lab: votes[lab])
    total = sum(votes.values())
    ambiguous = total > 0 and votes[best] < DECISIVE * total
    return prefer if ambiguous and prefer in ("right", "left") else best


def _votes(detections: Sequence[HandDetection], member: Sequence[int], n_tracks: int) -> list[dict[str, float]]:
    out: list[dict[str, float]] = [defaultdict(float) for _ in range(n_tracks)]
    for d, k in zip(detections, member, strict=True):
        out[k][d.handedness] += float(d.score)
    return out


def relabel_by_track(detections: Sequence[HandDetection], gate_px: float, prefer: str | None = None
                     ) -> list[HandDetection]:
    """One view's detections with each track's majority label (module docstring), same order.

    A track whose majority has less than DECISIVE of its score is ambiguous: it takes ``prefer``
    (the configured active hand) when given, else its majority. MediaPipe calls the rendered
    right hand of one view "left" in 78 and "right" in 73 of 151 frames (make-demo wipe): a
    majority vote would lose the view."""
    member, n = _tracks(detections, gate_px)
    labels = [_vote(v, prefer) for v in _votes(detections, member, n)]
    return [d if d.handedness == labels[member[i]] else replace(d, handedness=labels[member[i]])
            for i, d in enumerate(detections)]


STEREO_FRAC = 0.15  # same hand in two views: median keypoint reprojection error under this x its size [px]
STEREO_MIN_FRAMES = 3  # ... in at least this many frames and half of the frames both tracks have
# ... and a triangulated palm of a hand's size: within this factor of the detectors' metric palm
# (keypoints_3d_hand), else in this range [m] (mean distance of the wrist and four knuckles from
# their centroid; 36 mm for tests/hands/hand_sim.py's hand). Two hands side by side along the
# baseline lie in one epipolar plane and triangulate without error, but at a wrong depth, so
# at a wrong size (the other hand 25 cm away: 62 mm)
STEREO_SIZE_FACTOR = 1.4
PALM_SIZE_RANGE_M = (0.022, 0.055)
_PALM = [0, 5, 9, 13, 17]


def _palm_sizes(P: np.ndarray) -> np.ndarray:
    """(K,) mean distance [m] of the palm joints from their centroid for (K, 21, 3) points."""
    p = P[:, _PALM]
    return np.linalg.norm(p - p.mean(axis=1, keepdims=True), axis=-1).mean(axis=1)


def stereo_consistency(cams: Sequence[CameraModel], a: Sequence[HandDetection], b: Sequence[HandDetection],
                       check_size: bool = True) -> np.ndarray:
    """(K,) median keypoint reprojection error [px] of detection pairs a[k] (view 0), b[k]
    (view 1) triangulated together, +inf where they are not one hand: the error above
    STEREO_FRAC of the hands' mean box side, most keypoints behind a camera, or (``check_size``)
    a triangulated palm of implausible size (STEREO_SIZE_FACTOR, PALM_SIZE_RANGE_M)."""
    if not a:
        return np.zeros(0)
    uv = np.stack([np.concatenate([np.asarray(d.keypoints_2d, dtype=np.float64) for d in ds]) for ds in (a, b)])
    tri = triangulate(list(cams), uv)
    K = len(a)
    err = tri.reproj_err_px.reshape(K, N_KEYPOINTS, 2)
    front = tri.positive_depth.reshape(K, N_KEYPOINTS).mean(axis=1) > 0.5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(err.reshape(K, -1), axis=1)
    side = np.array([np.mean([np.ptp(np.asarray(d.keypoints_2d), axis=0).max() for d in (x, y)])
                     for x, y in zip(a, b, strict=True)])
    size = _palm_sizes(tri.points_world.reshape(K, N_KEYPOINTS, 3))
    ok = np.full(K, not check_size)
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        if not check_size:
            break
        ref = [d.keypoints_3d_hand for d in (x, y) if d.keypoints_3d_hand is not None]
        if ref and np.isfinite(np.asarray(ref, dtype=np.float64)).all():
            r = size[k] / float(np.mean(_palm_sizes(np.asarray(ref, dtype=np.float64).reshape(-1, N_KEYPOINTS, 3))))
            ok[k] = 1.0 / STEREO_SIZE_FACTOR <= r <= STEREO_SIZE_FACTOR
        else:
            ok[k] = PALM_SIZE_RANGE_M[0] <= size[k] <= PALM_SIZE_RANGE_M[1]
    with np.errstate(invalid="ignore"):
        ok &= front & (med <= STEREO_FRAC * side)
    return np.where(ok, med, np.inf)


def relabel_across_views(detections_per_view: Mapping[str, Sequence[HandDetection]],
                         cameras: Mapping[str, CameraModel], gate_px: float, prefer: str | None = None
                         ) -> dict[str, list[HandDetection]]:
    """Detections of all views with one label per physical hand (design, issue 14).

    Tracks are formed per view (module docstring); a track of one view and a track of another
    whose detections triangulate as one hand (:func:`stereo_consistency`; each detection paired with
    at most one of the other view, smallest reprojection error first) in at least
    STEREO_MIN_FRAMES frames and half of the frames both have are the same hand. Linked tracks
    pool their score-weighted label votes and all take the pooled label (ambiguous: ``prefer``,
    as in :func:`relabel_by_track`). MediaPipe often mislabels a small hand in one view only
    (bench/hands_small_bench.py: 1280x720, palm 45 px); the other view's label then decides,
    and a disagreement between the views counts as ambiguity. Views without a camera keep
    their per-view track labels.
    """
    names = [v for v in detections_per_view if v in cameras]
    tracks = {v: _tracks(detections_per_view[v], gate_px) for v in detections_per_view}
    nodes = [(v, k) for v in detections_per_view for k in range(tracks[v][1])]
    index = {n: i for i, n in enumerate(nodes)}
    parent = list(range(len(nodes)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for x in range(len(names)):
        for y in range(x + 1, len(names)):
            va, vb = names[x], names[y]
            by_frame: dict[int, list[int]] = defaultdict(list)
            for i, d in enumerate(detections_per_view[vb]):
                by_frame[int(d.frame)].append(i)
            pairs = [(i, j) for i, d in enumerate(detections_per_view[va]) for j in by_frame.get(int(d.frame), [])]
            err = stereo_consistency([cameras[va], cameras[vb]], [detections_per_view[va][i] for i, _ in pairs],
                              [detections_per_view[vb][j] for _, j in pairs])
            both: dict[tuple[int, int], set[int]] = defaultdict(set)
            good: dict[tuple[int, int], int] = defaultdict(int)
            used_a: set[int] = set()
            used_b: set[int] = set()
            for n in np.argsort(err, kind="stable"):  # one twin per detection, best pairs first
                i, j = pairs[n]
                key = (tracks[va][0][i], tracks[vb][0][j])
                both[key].add(int(detections_per_view[va][i].frame))
                if np.isfinite(err[n]) and i not in used_a and j not in used_b:
                    good[key] += 1
                    used_a.add(i)
                    used_b.add(j)
            for key, n in good.items():
                if n >= STEREO_MIN_FRAMES and n >= 0.5 * len(both[key]):
                    parent[root(index[(va, key[0])])] = root(index[(vb, key[1])])
    votes: dict[int, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    per_track = {v: _votes(detections_per_view[v], *tracks[v]) for v in detections_per_view}
    for v, k in nodes:
        for lab, s in per_track[v][k].items():
            votes[root(index[(v, k)])][lab] += s
    label = {n: _vote(votes[root(index[n])], prefer) for n in nodes}
    return {v: [d if d.handedness == label[(v, tracks[v][0][i])] else replace(d, handedness=label[(v, tracks[v][0][i])])
                for i, d in enumerate(ds)] for v, ds in detections_per_view.items()}


def select_active_hand(
    detections_per_view: Mapping[str, Sequence[HandDetection]], n_frames: int, hand: str, gate_px: float,
    relabel_tracks: bool = False, cameras: Mapping[str, CameraModel] | None = None,
) -> tuple[str, dict[str, ViewHands]]:
    """Returns (label, {view: dense ViewHands of the active hand}).

    Raises HandsError ``hands.none_detected`` when the configured hand is never detected but the
    other one is (with the hint to set ``hands_2d.hand``). relabel_tracks: make labels consistent
    along each view's tracks first; with ``cameras`` ({view: CameraModel}) also across the views
    (:func:`relabel_across_views`).
    """
    if relabel_tracks:
        prefer = hand if hand in ("right", "left") else None
        if cameras is not None and sum(v in cameras for v in detections_per_view) >= 2:
            detections_per_view = relabel_across_views(detections_per_view, cameras, gate_px, prefer)
        else:
            detections_per_view = {v: relabel_by_track(ds, gate_px, prefer) for v, ds in detections_per_view.items()}
    label = choose_label(detections_per_view, hand)
    counts = {lab: sum(d.handedness == lab for ds in detections_per_view.values() for d in ds)
              for lab in ("right", "left")}
    other = "left" if label == "right" else "right"
    if counts[label] == 0 and counts[other] > 0:
        raise HandsError(
            "hands.none_detected",
            f"no {label} hand detected in any view, but {counts[other]} {other}-hand detections: "
            f"set hands_2d.hand={other} (or auto) if the {other} hand is the active one",
        )
    return label, {
        view: ViewHands.from_detections(view, n_frames, select_view(dets, label, gate_px))
        for view, dets in detections_per_view.items()
    }
