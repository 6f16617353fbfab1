"""Temporal decoding (paper App. B.9): hysteresis verifier, boundary refinement, the
segment gate Ψ_seg and non-semantic phase intervals Q.

Intervals are ``(start, end)`` tuples of 0-based frame indices, both inclusive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howtransfer.contact.config import ContactsConfig

Interval = tuple[int, int]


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


def segment_gate(
    verifier: list[Interval],
    backbone: list[Interval],
    chi: np.ndarray,
    xi: np.ndarray,
    fps: float,
    cfg: ContactsConfig,
) -> list[Interval]:
    """Ψ_seg(V, C̃, χ, ξ): deterministic interval-consistency rules (paper App. B.9).

    1. merge: consecutive verifier spans inside one backbone interval, separated by less
       than ``merge_gap_s``, are merged when in the gap ξ stays < ``merge_max_breaker``
       and χ stays ≥ ``merge_min_chi`` (a jointly supported, fragmented interaction);
    2. split: a backbone interval covered ≥ ``split_min_cover`` by ≥ 2 verifier spans is
       represented by those spans (the verifier splits it), which rule 1 already keeps;
    3. add: a backbone interval without any verifier span is added when its length lies in
       [add_min_s, add_max_s], its mean χ ≥ ``add_min_chi`` and its max ξ < ``add_max_breaker``;
    4. verifier spans shorter than ``min_segment_s`` are dropped.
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
    lo, hi = frames(cfg.add_min_s, fps), frames(cfg.add_max_s, fps)
    for bs, be in backbone:
        if any(s <= be and bs <= e for s, e in out):
            continue
        length = be - bs + 1
        if lo <= length <= hi and np.mean(chi[bs : be + 1]) >= cfg.add_min_chi and np.max(xi[bs : be + 1]) < cfg.add_max_breaker:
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
        if not in_contact[t] and alpha[t] > 0.05:
            label[t] = "approach" if d_alpha[t] >= 0 else "retreat"
    out: list[tuple[int, int, str]] = []
    for t in range(n):
        if out and out[-1][2] == label[t] and out[-1][1] == t - 1:
            out[-1] = (out[-1][0], t, label[t])
        else:
            out.append((t, t, str(label[t])))
    return out


def decode_contacts(chi: np.ndarray, xi: np.ndarray, alpha: np.ndarray, motion: np.ndarray, fps: float, cfg: ContactsConfig) -> Decoded:
    """χ, ξ, α, motion support (T,) -> contacts C via V = refine(Decode_hyst(χ)) and Ψ_seg."""
    chi = np.nan_to_num(np.asarray(chi, dtype=np.float64))
    xi = np.nan_to_num(np.asarray(xi, dtype=np.float64))
    gap = frames(cfg.release_gap_s, fps)
    v0 = hysteresis(chi, cfg.tau_on, cfg.tau_off, gap)
    verifier = refine_boundaries(v0, chi, cfg.snap_level, frames(cfg.snap_max_s, fps, 0), cfg.end_pad_frames)
    smooth = rolling_mean(chi, frames(cfg.backbone_window_s, fps))
    backbone = hysteresis(smooth, cfg.tau_on * cfg.backbone_level_rel, cfg.tau_off * cfg.backbone_level_rel, gap)
    contacts = segment_gate(verifier, backbone, chi, xi, fps, cfg)
    phases = phase_intervals(contacts, np.asarray(alpha, dtype=np.float64), np.asarray(motion, dtype=np.float64), cfg.phase_motion_level)
    return Decoded(contacts=contacts, verifier=verifier, backbone=backbone, phases=phases)
