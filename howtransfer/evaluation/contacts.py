"""Temporal contact localisation metrics (paper App. H): SR(γ), MAE, MoF, IoU, Precision, F1.

Intervals are ``[onset, release]`` 0-based frame indices, both inclusive.

- Segments: predicted and ground-truth segments are matched one to one by temporal IoU
  (maximum total IoU, Hungarian; only pairs with IoU > 0 may match). Every ground-truth
  segment contributes an onset and a release event. An event of an unmatched ground-truth
  segment fails SR; SR(γ) = events of matched segments with |error| ≤ γ / all events.
  MAE averages |error| over the events of matched segments only.
- Frames: MoF (= recall of in-contact frames), Precision and F1 are frame-level per demo;
  IoU = |P ∩ G| / |P ∪ G| of the in-contact frame sets per demo.
- Aggregation (per task family and overall): SR pools events; MAE pools matched events;
  MoF, IoU, Precision and F1 are averaged over demos where they are defined. A ratio
  0/0 is undefined (a negative demo with no prediction has no MoF, IoU, Precision or F1;
  a negative demo with a false-positive segment scores Precision = IoU = F1 = 0).
  Negative demos (no ground-truth segment) are also reported as the fraction that yields
  no predicted segment.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

TOLERANCES = (3, 5, 10)
METRICS = ("SR(3)", "SR(5)", "SR(10)", "MAE", "MoF", "IoU", "Precision", "F1")

Interval = tuple[int, int]


def _check(intervals, name: str) -> list[Interval]:
    out = [(int(s), int(e)) for s, e in intervals]
    for s, e in out:
        if e < s or s < 0:
            raise ValueError(f"{name}: interval [{s}, {e}] is not a 0-based inclusive [onset, release]")
    return sorted(out)


def interval_iou(a: Interval, b: Interval) -> float:
    """Temporal IoU of two inclusive intervals."""
    inter = min(a[1], b[1]) - max(a[0], b[0]) + 1
    if inter <= 0:
        return 0.0
    return inter / ((a[1] - a[0] + 1) + (b[1] - b[0] + 1) - inter)


def match_segments(pred: list[Interval], gt: list[Interval]) -> list[tuple[int, int]]:
    """One-to-one (pred index, gt index) pairs maximising total IoU; IoU > 0 only."""
    if not pred or not gt:
        return []
    iou = np.array([[interval_iou(p, g) for g in gt] for p in pred])
    rows, cols = linear_sum_assignment(-iou)
    return [(int(r), int(c)) for r, c in zip(rows, cols) if iou[r, c] > 0]


def _ratio(num: float, den: float) -> float:
    return num / den if den > 0 else math.nan


@dataclass
class DemoScore:
    """Per-demo counts and metrics; ``errors`` are |frame errors| of matched events."""

    task_family: str
    predicted: list[Interval]
    ground_truth: list[Interval]
    n_events: int
    errors: list[int]
    tp: int
    pred_frames: int
    gt_frames: int
    union: int
    metrics: dict[str, float] = field(default_factory=dict)


def score_demo(pred, gt, n_frames: int | None = None, task_family: str = "unknown") -> DemoScore:
    """Score one demo. ``n_frames`` (optional) clips intervals to the video."""
    pred, gt = _check(pred, "predicted"), _check(gt, "ground_truth")
    n = n_frames if n_frames is not None else max([e + 1 for _, e in pred + gt] + [0])
    pm, gm = np.zeros(n, bool), np.zeros(n, bool)
    for s, e in pred:
        pm[s : e + 1] = True
    for s, e in gt:
        gm[s : e + 1] = True
    errors: list[int] = []
    for pi, gi in match_segments(pred, gt):
        errors.append(abs(pred[pi][0] - gt[gi][0]))
        errors.append(abs(pred[pi][1] - gt[gi][1]))
    d = DemoScore(
        task_family=task_family,
        predicted=pred,
        ground_truth=gt,
        n_events=2 * len(gt),
        errors=errors,
        tp=int((pm & gm).sum()),
        pred_frames=int(pm.sum()),
        gt_frames=int(gm.sum()),
        union=int((pm | gm).sum()),
    )
    d.metrics = _metrics([d], per_demo=True)
    return d


def _f1(p: float, r: float) -> float:
    if math.isnan(p) and math.isnan(r):
        return math.nan
    p, r = (0.0 if math.isnan(p) else p), (0.0 if math.isnan(r) else r)
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


def _demo_frame_metrics(d: DemoScore) -> dict[str, float]:
    mof = _ratio(d.tp, d.gt_frames)
    prec = _ratio(d.tp, d.pred_frames)
    return {"MoF": mof, "Precision": prec, "IoU": _ratio(d.tp, d.union), "F1": _f1(prec, mof)}


def _metrics(demos: list[DemoScore], per_demo: bool = False) -> dict[str, float]:
    events = sum(d.n_events for d in demos)
    errors = [e for d in demos for e in d.errors]
    out = {f"SR({g})": _ratio(sum(e <= g for e in errors), events) for g in TOLERANCES}
    out["MAE"] = float(np.mean(errors)) if errors else math.nan
    frame = [_demo_frame_metrics(d) for d in demos]
    for k in ("MoF", "IoU", "Precision", "F1"):
        vals = [f[k] for f in frame if not math.isnan(f[k])]
        out[k] = float(np.mean(vals)) if vals else math.nan
    return {k: out[k] for k in METRICS}


def _clean(x):
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def evaluate(demos: dict[str, dict]) -> dict:
    """demos: {demo_id: {"predicted": [[s, e], ...], "ground_truth": [...], "n_frames": int,
    "task_family": str}} -> JSON-ready report (undefined metrics are null):

    {"overall": {metric: value, "demos": n}, "families": {family: {...}},
     "negatives": {"demos": n, "no_contact_fraction": f},
     "demos": {demo_id: {"task_family", metrics..., "predicted", "ground_truth"}}}
    """
    scores = {
        k: score_demo(v.get("predicted", []), v.get("ground_truth", []), v.get("n_frames"), v.get("task_family", "unknown"))
        for k, v in sorted(demos.items())
    }
    groups: dict[str, list[DemoScore]] = defaultdict(list)
    for d in scores.values():
        groups[d.task_family].append(d)
    negatives = [d for d in scores.values() if not d.ground_truth]
    report = {
        "overall": {**_metrics(list(scores.values())), "demos": len(scores)},
        "families": {f: {**_metrics(ds), "demos": len(ds)} for f, ds in sorted(groups.items())},
        "negatives": {
            "demos": len(negatives),
            "no_contact_fraction": _ratio(sum(not d.predicted for d in negatives), len(negatives)),
        },
        "demos": {
            k: {
                "task_family": d.task_family,
                **d.metrics,
                "predicted": [list(iv) for iv in d.predicted],
                "ground_truth": [list(iv) for iv in d.ground_truth],
            }
            for k, d in scores.items()
        },
    }
    return _clean(report)


def format_table(rows: dict[str, dict[str, float]]) -> str:
    """{row name: metrics} -> a fixed-width table like the paper's Table 1."""
    head = f"{'Approach':<22}" + "".join(f"{m:>11}" for m in METRICS)
    lines = [head, "-" * len(head)]
    for name, m in rows.items():
        cells = "".join(f"{'-' if m.get(k) is None else format(m[k], '.3f'):>11}" for k in METRICS)
        lines.append(f"{name:<22}{cells}")
    return "\n".join(lines)


__all__ = ["DemoScore", "METRICS", "evaluate", "format_table", "interval_iou", "match_segments", "score_demo"]
