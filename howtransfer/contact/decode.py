"""Temporal decoding (paper App. B.9): hysteresis verifier, boundary refinement, the
segment gate Ψ_seg and non-semantic phase intervals Q.

Intervals are ``(start, end)`` tuples of 0-based frame indices, both inclusive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.contact.config import ContactsConfig

Interval = tuple[int, int]
PHASE_ALPHA_MIN = 0.05  # design: outside contact, a hand with proximity α above this approaches / retreats (else idle)


def frames(seconds: float, fps: float, minimum: int = 1) -> int:
    """Seconds -> whole frames (at least ``minimum``)."""
    return max(minimum, int(round(seconds * fps)))


def rolling_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average with edge replication; window in frames (≤1: identity)."""
    x = np.asarray(x, dtype=np.float64)
    if window <= 1 or len(x) == 0:
        return x.copy()
    k = np.ones(window) / window
    pad = window // 2
    xp = np.pad(x, (pad, window - 1 - pad), mode="edge")
    return np.convolve(xp, k, mode="valid")


def hysteresis(score: np.ndarray, tau_on: float, tau_off: float, release_gap: int) -> list[Interval]:
    """Decode_hyst: a span opens at the first frame with score ≥ τ_on and closes once the
    score has stayed below τ_off for ``release_gap`` consecutive frames; the span ends at
    the last frame before that run. A span never starts on a frame below τ_on.

    score: (T,) in [0, 1]; τ_on > τ_off. Returns sorted, disjoint intervals.
    """
    if not tau_on > tau_off:
        raise ValueError(f"hysteresis needs tau_on > tau_off, got {tau_on} <= {tau_off}")
    s = np.nan_to_num(np.asarray(score, dtype=np.float64), nan=0.0)
    out: list[Interval] = []
    start, below, last_high = -1, 0, -1
    for t, v in enumerate(s):
        if start < 0:
            if v >= tau_on:
                start, below, last_high = t, 0, t
        elif v < tau_off:
            below += 1
            if below >= max(1, release_gap):
                out.append((start, last_high))
                start = -1
        else:
            below, last_high = 0, t
    if start >= 0:
        out.append((start, last_high))
    return out


def mask_to_intervals(mask: np.ndarray) -> list[Interval]:
    """(T,) bool -> runs of True as inclusive intervals."""
    m = np.asarray(mask, dtype=bool).astype(np.int8)
    d = np.diff(np.concatenate(([0], m, [0])))
    return [(int(s), int(e) - 1) for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]


def intervals_to_mask(intervals: list[Interval], n: int) -> np.ndarray:
    """Inclusive intervals -> (n,) bool."""
    m = np.zeros(n, dtype=bool)
    for s, e in intervals:
        m[max(0, s) : min(n, e + 1)] = True
    return m


def refine_boundaries(spans: list[Interval], chi: np.ndarray, level: float, max_move: int, pad: int) -> list[Interval]:
    """Boundary snapping: walk each onset back and each release forward while χ stays
    ≥ ``level`` (at most ``max_move`` frames), then pad ends; overlapping spans are merged."""
    n = len(chi)
    out: list[Interval] = []
    for s, e in spans:
        k = 0
        while s > 0 and k < max_move and chi[s - 1] >= level:
            s, k = s - 1, k + 1
        k = 0
        while e < n - 1 and k < max_move and chi[e + 1] >= level:
            e, k = e + 1, k + 1
        s, e = max(0, s - pad), min(n - 1, e + pad)
        if out and s <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(e, out[-1][1]))
        else:
            out.append((s, e))
    return out


def _first(cond: np.ndarray) -> int | None:
    idx = np.flatnonzero(cond)
    return int(idx[0]) if len(idx) else None


def _runs(mask: np.ndarray, gap: int = 0) -> list[Interval]:
    """Runs of True, merged across gaps of at most ``gap`` frames (speed noise)."""
    out: list[Interval] = []
    for s, e in mask_to_intervals(mask):
        if out and s - out[-1][1] - 1 <= gap:
            out[-1] = (out[-1][0], e)
        else:
            out.append((s, e))
    return out


HALF_LEVEL = 0.5  # design: a hand event is κ crossing half way between its base and the span's plateau (robust to κ noise)
RELEASE_BASE_PERCENTILE = 10.0  # design: the release base is at most this κ percentile of the demo (a span may run to the video's end)
GRASP_HEIGHT_FRAMES = 2  # design: the grasp height is the median wrist height within this many frames of the onset


def _levels(k: np.ndarray, span: Interval, W: int) -> tuple[float, int, int]:
    """(plateau = median κ inside the span, first and last frame of its reach ± W)."""
    s, e = span
    return float(np.median(k[s : e + 1])), max(0, s - W), min(len(k) - 1, e + W)


def snap_onset(span: Interval, kappa: np.ndarray, rest: np.ndarray, fps: float, cfg: ContactsConfig) -> int:
    """The onset of ``span`` snapped to the hand (design): the fingers meet the object late in
    the closure, while the hand rests at the grasp pose. The estimate is the mean of (κ's rising
    half-level crossing + ``onset_delay_s``) and the midpoint of the wrist rest (``rest`` (T,)
    bool) around it, when that rest is shorter than ``rest_max_s``. Unchanged when κ rises less
    than ``min_rise`` from its base (the minimum within ``hand_snap_s`` before the span). Not
    yet clamped (:func:`refine_with_hand`)."""
    s, _ = span
    n = len(kappa)
    W = frames(cfg.hand_snap_s, fps)
    plateau, lo, _ = _levels(kappa, span, W)
    base = float(kappa[lo : s + 1].min())
    if plateau - base < cfg.min_rise:
        return s
    half = base + HALF_LEVEL * (plateau - base)
    win = kappa[lo : min(n, s + W + 1)]
    below = np.flatnonzero(win < half)
    start = int(below[0]) if len(below) else 0
    t = _first(win[start:] >= half)
    if t is None:
        return s
    a = lo + start + t + frames(cfg.onset_delay_s, fps, 0)
    a0 = max(0, a - W)
    near = [(rs + a0, re + a0) for rs, re in _runs(rest[a0 : min(n, a + W + 1)]) if re - rs + 1 <= frames(cfg.rest_max_s, fps)]
    if near:
        rs, re = min(near, key=lambda r: 0 if r[0] <= a <= r[1] else min(abs(r[0] - a), abs(r[1] - a)))
        a = int(round(0.5 * (a + 0.5 * (rs + re))))
    return a


def snap_release(span: Interval, onset: int, kappa: np.ndarray, rest: np.ndarray, fps: float, cfg: ContactsConfig,
                 wrist_height: np.ndarray | None = None, placed: np.ndarray | None = None) -> int:
    """The release of ``span`` (whose snapped onset is ``onset``) snapped to the hand (design).

    With ``placed`` (T,) bool, the first frame in the span's reach where a carried object
    arrived back on the table (:mod:`howtransfer.contact.carry`) gives it directly: arrival +
    ``place_dwell_s`` (the hand sets the object down, then lets go). Else the object is let go
    shortly after the hand came to rest at the place pose and before the fingers open: t_open
    is the end of the last closed run (κ ≥ half level, ≥ ``open_min_s``) reaching the search
    window; the last rest (``rest`` (T,) bool, gaps ≤ ``rest_gap_s`` merged) starting after the
    hand left the grasp pose, within ``release_search_s`` before t_open (or ``hand_snap_s``
    after it) and — with ``wrist_height`` (T,) [m] over the table — within
    ``place_height_tol_m`` of the grasp height, gives rest start + ``release_dwell_s``; without
    such a rest, t_open − ``release_lead_s`` (a drop while moving). Unchanged when κ falls less
    than ``min_rise``. Not yet clamped (:func:`refine_with_hand`)."""
    _, e = span
    n = len(kappa)
    W, Wb = frames(cfg.hand_snap_s, fps), frames(cfg.release_search_s, fps)
    plateau, _, hi = _levels(kappa, span, W)
    arrival = None if placed is None else _first(np.asarray(placed, bool)[onset : hi + 1])
    if arrival is not None:
        return onset + arrival + frames(cfg.place_dwell_s, fps, 0)
    base = min(float(kappa[e : hi + 1].min()), float(np.percentile(kappa, RELEASE_BASE_PERCENTILE)))
    if plateau - base < cfg.min_rise:
        return e
    half = base + HALF_LEVEL * (plateau - base)
    w0 = max(onset, e - Wb)
    # t_open: end of the last *sustained* closed run (≥ open_min_s) that reaches the search window
    # [w0, hi]; short κ blips after the opening are noise
    held = [(rs + onset, re + onset) for rs, re in _runs(kappa[onset : hi + 1] >= half)
            if re - rs + 1 >= frames(cfg.open_min_s, fps) and re + onset >= w0]
    if not held:
        return e
    t_open = held[-1][1] + 1
    r0 = max(onset + 1, t_open - Wb)
    at_rest = np.flatnonzero(rest[onset : min(t_open, onset + W + 1)])  # the grasp rest ...
    if len(at_rest):
        grasp_rest_start = onset + int(at_rest[0])
        left = np.flatnonzero(~rest[grasp_rest_start:t_open])  # ... ends when the hand leaves the grasp pose (lift, slide)
        if len(left):
            r0 = max(r0, grasp_rest_start + int(left[0]))
    # rests starting up to hand_snap_s after t_open count too (a noisy κ can seem to open early)
    runs = [(rs + r0, re + r0) for rs, re in _runs(rest[r0 : min(n, t_open + W + 1)], frames(cfg.rest_gap_s, fps, 0))]
    if wrist_height is not None and len(runs):
        h = np.asarray(wrist_height, dtype=np.float64)
        h_grasp = float(np.nanmedian(h[max(0, onset - GRASP_HEIGHT_FRAMES) : onset + GRASP_HEIGHT_FRAMES + 1]))
        runs = [r for r in runs if abs(float(np.nanmedian(h[r[0] : r[1] + 1])) - h_grasp) <= cfg.place_height_tol_m]
    if runs:
        return runs[-1][0] + frames(cfg.release_dwell_s, fps, 0)
    return t_open - frames(cfg.release_lead_s, fps, 0)


def refine_with_hand(spans: list[Interval], kappa: np.ndarray, wrist_speed: np.ndarray, fps: float, cfg: ContactsConfig,
                     wrist_height: np.ndarray | None = None, placed: np.ndarray | None = None) -> list[Interval]:
    """Boundary snapping to hand events (the paper names "boundary snapping"): per span
    :func:`snap_onset`, then :func:`snap_release` from that onset; the onset moves at most
    ``hand_snap_s``, the release at most ``release_search_s`` earlier (the closure episode ends
    when the fingers have opened, well after the release) and ``hand_snap_s`` later; a span
    that would invert keeps its boundaries; overlapping spans are merged. The wrist rests
    where its speed (T,) [m/s] is below ``rest_speed_mps``."""
    n = len(kappa)
    k = np.nan_to_num(np.asarray(kappa, dtype=np.float64))
    rest = np.nan_to_num(np.asarray(wrist_speed, dtype=np.float64)) < cfg.rest_speed_mps
    W, Wb = frames(cfg.hand_snap_s, fps), frames(cfg.release_search_s, fps)
    out: list[Interval] = []
    for s, e in spans:
        onset = snap_onset((s, e), k, rest, fps, cfg)
        release = snap_release((s, e), onset, k, rest, fps, cfg, wrist_height, placed)
        ns = max(0, min(max(onset, s - W), s + W))
        ne = min(n - 1, max(min(release, e + W), e - Wb))
        if ne < ns:
            ns, ne = s, e
        if out and ns <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(ne, out[-1][1]))
        else:
            out.append((ns, ne))
    return out


def segment_gate(
    verifier: list[Interval],
    backbone: list[Interval],
    chi: np.ndarray,
    xi: np.ndarray,
    fps: float,
    cfg: ContactsConfig,
    object_support: np.ndarray | None = None,
) -> list[Interval]:
    """Ψ_seg(V, C̃, χ, ξ): deterministic interval-consistency rules (paper App. B.9).

    1. merge: consecutive verifier spans inside one backbone interval, separated by less
       than ``merge_gap_s``, are merged when in the gap ξ stays < ``merge_max_breaker``
       and χ stays ≥ ``merge_min_chi`` (a jointly supported, fragmented interaction);
    2. split: a backbone interval covered ≥ ``split_min_cover`` by ≥ 2 verifier spans is
       represented by those spans (the verifier splits it), which rule 1 already keeps;
    3. add: a backbone interval without any verifier span is added when its length lies in
       [add_min_s, add_max_s], its mean χ ≥ ``add_min_chi`` and its max ξ < ``add_max_breaker``;
    4. verifier spans shorter than ``min_segment_s`` are dropped, and so are spans whose
       object-side support (motion μ / geometry δ, when given) never reaches
       ``min_object_support``: hand closure without object support is insufficient
       (paper App. B.8); additions must pass the same check.
    The breaker can only veto merges and additions, never create an interval.
    """
    gap_max = frames(cfg.merge_gap_s, fps)
    merged: list[Interval] = []
    for s, e in sorted(verifier):
        if merged:
            ps, pe = merged[-1]
            gs, ge = pe + 1, s - 1
            same_backbone = any(bs <= pe and s <= be for bs, be in backbone)
            if (
                ge - gs + 1 < gap_max
                and same_backbone
                and (ge < gs or (np.max(xi[gs : ge + 1]) < cfg.merge_max_breaker and np.min(chi[gs : ge + 1]) >= cfg.merge_min_chi))
            ):
                merged[-1] = (ps, max(pe, e))
                continue
        merged.append((s, e))
    min_len = frames(cfg.min_segment_s, fps)
    out = [iv for iv in merged if iv[1] - iv[0] + 1 >= min_len]
    if object_support is not None:  # closure near an object that never moves is not a contact
        out = [(s, e) for s, e in out if np.max(object_support[s : e + 1]) >= cfg.min_object_support]
    lo, hi = frames(cfg.add_min_s, fps), frames(cfg.add_max_s, fps)
    for bs, be in backbone:
        if any(s <= be and bs <= e for s, e in out):
            continue
        length = be - bs + 1
        supported = object_support is None or np.max(object_support[bs : be + 1]) >= cfg.min_object_support
        if supported and lo <= length <= hi and np.mean(chi[bs : be + 1]) >= cfg.add_min_chi and np.max(xi[bs : be + 1]) < cfg.add_max_breaker:
            out.append((bs, be))
    return sorted(out)


@dataclass(frozen=True)
class Decoded:
    """Decoder result: verifier spans V, backbone C̃, final contacts C and phases Q."""

    contacts: list[Interval]
    verifier: list[Interval]
    backbone: list[Interval]
    phases: list[tuple[int, int, str]]


PHASES = ("idle", "approach", "hold", "object_motion", "place_release", "retreat")


def phase_intervals(contacts: list[Interval], alpha: np.ndarray, motion: np.ndarray, level: float) -> list[tuple[int, int, str]]:
    """Q: deterministic state rules over contact, proximity α and object-motion support.

    In contact: "object_motion" where the motion/geometry support ≥ level, else "hold";
    the trailing frames after the last motion frame of a segment are "place_release".
    Outside contact: "approach" while α is rising towards the next contact, "retreat"
    while α falls after one, else "idle".
    """
    n = len(alpha)
    label = np.array(["idle"] * n, dtype=object)
    for s, e in contacts:
        seg = np.arange(s, e + 1)
        moving = motion[seg] >= level
        label[seg] = np.where(moving, "object_motion", "hold")
        if moving.any():
            last = s + int(np.flatnonzero(moving)[-1])
            label[last + 1 : e + 1] = "place_release"
    in_contact = intervals_to_mask(contacts, n)
    d_alpha = np.gradient(alpha) if n > 1 else np.zeros(n)
    for t in range(n):
        if not in_contact[t] and alpha[t] > PHASE_ALPHA_MIN:
            label[t] = "approach" if d_alpha[t] >= 0 else "retreat"
    out: list[tuple[int, int, str]] = []
    for t in range(n):
        if out and out[-1][2] == label[t] and out[-1][1] == t - 1:
            out[-1] = (out[-1][0], t, label[t])
        else:
            out.append((t, t, str(label[t])))
    return out


def decode_contacts(chi: np.ndarray, xi: np.ndarray, alpha: np.ndarray, motion: np.ndarray, fps: float, cfg: ContactsConfig,
                    kappa: np.ndarray | None = None, wrist_speed: np.ndarray | None = None,
                    object_support: np.ndarray | None = None, wrist_height: np.ndarray | None = None,
                    placed: np.ndarray | None = None) -> Decoded:
    """χ, ξ, α, motion support (T,) -> contacts C via V = refine(Decode_hyst(χ)) and Ψ_seg."""
    chi = np.nan_to_num(np.asarray(chi, dtype=np.float64))
    xi = np.nan_to_num(np.asarray(xi, dtype=np.float64))
    gap = frames(cfg.release_gap_s, fps)
    v0 = hysteresis(chi, cfg.tau_on, cfg.tau_off, gap)
    verifier = refine_boundaries(v0, chi, cfg.snap_level, frames(cfg.snap_max_s, fps, 0), cfg.end_pad_frames)
    smooth = rolling_mean(chi, frames(cfg.backbone_window_s, fps))
    backbone = hysteresis(smooth, cfg.tau_on * cfg.backbone_level_rel, cfg.tau_off * cfg.backbone_level_rel, gap)
    contacts = segment_gate(verifier, backbone, chi, xi, fps, cfg, object_support)
    if cfg.hand_snap and kappa is not None and wrist_speed is not None:
        contacts = refine_with_hand(contacts, kappa, wrist_speed, fps, cfg, wrist_height, placed)
    phases = phase_intervals(contacts, np.asarray(alpha, dtype=np.float64), np.asarray(motion, dtype=np.float64), cfg.phase_motion_level)
    return Decoded(contacts=contacts, verifier=verifier, backbone=backbone, phases=phases)
