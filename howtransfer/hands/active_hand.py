"""Choose one active hand per view, consistently over time (paper App. B: one active hand).

Labels are first made consistent along tracks (``relabel_tracks``, design, issue 14): within one
view, a detection continues the track whose last wrist keypoint (at most ``MAX_GAP`` frames back)
is nearest, within ``gate_px`` or the previous hand box's diagonal; every detection of a track
takes the track's score-weighted majority label (an ambiguous track, under DECISIVE of the
score, takes the configured hand). MediaPipe flips the label of a hand seen edge-on
or from the back for a few frames (the caliscope recording: 7 frames of the left hand called
"right" in one view), which would otherwise drop those frames or mix the hands.

Rule: the active hand's label is the configured ``hand`` ("right"/"left"); with ``auto`` it is the
label with the larger total detector score over all views and frames (ties: "right"). In each
frame only detections with that label are candidates; among several (a detector may label both
hands alike), the one whose wrist keypoint is nearest to the previous choice of that view within
``gate_px`` wins, else the highest score. Detections of the other label are never used.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from howtransfer.errors import HandsError
from howtransfer.hands.types import HandDetection, ViewHands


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


def relabel_by_track(detections: Sequence[HandDetection], gate_px: float, prefer: str | None = None
                     ) -> list[HandDetection]:
    """One view's detections with each track's majority label (module docstring), same order.

    A track whose majority has less than DECISIVE of its score is ambiguous: it takes ``prefer``
    (the configured active hand) when given, else its majority. MediaPipe calls the rendered
    right hand of one view "left" in 78 and "right" in 73 of 151 frames (make-demo wipe): a
    majority vote would lose the view."""
    order = sorted(range(len(detections)), key=lambda i: (int(detections[i].frame), -float(detections[i].score)))
    tracks: list[dict] = []  # {"uv": last wrist, "frame": last frame, "diag": last box diagonal, "votes": {label: score}}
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
            tracks.append({"votes": defaultdict(float)})
            best = len(tracks) - 1
        tr = tracks[best]
        tr.update(uv=kp[0], frame=f, diag=float(np.hypot(*(kp.max(axis=0) - kp.min(axis=0)))))
        tr["votes"][d.handedness] += float(d.score)
        member[i] = best
    labels = []
    for tr in tracks:
        best = max(sorted(tr["votes"]), key=lambda lab: tr["votes"][lab])
        total = sum(tr["votes"].values())
        ambiguous = total > 0 and tr["votes"][best] < DECISIVE * total
        labels.append(prefer if ambiguous and prefer in ("right", "left") else best)
    return [d if d.handedness == labels[member[i]] else replace(d, handedness=labels[member[i]])
            for i, d in enumerate(detections)]


def select_active_hand(
    detections_per_view: Mapping[str, Sequence[HandDetection]], n_frames: int, hand: str, gate_px: float,
    relabel_tracks: bool = False,
) -> tuple[str, dict[str, ViewHands]]:
    """Returns (label, {view: dense ViewHands of the active hand}).

    Raises HandsError ``hands.none_detected`` when the configured hand is never detected but the
    other one is (with the hint to set ``hands_2d.hand``). relabel_tracks: make labels consistent
    along each view's tracks first.
    """
    if relabel_tracks:
        prefer = hand if hand in ("right", "left") else None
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
