"""Per-demo diagnostic figure: cues, branches, χ, decoded segments against ground truth.

Returns PNG bytes (matplotlib Agg); the caller writes the file.
"""

from __future__ import annotations

import io

import numpy as np


def diagnostic_png(evidence: dict[str, np.ndarray], predicted: list, ground_truth: list, *, title: str = "",
                   tau_on: float | None = None, tau_off: float | None = None) -> bytes:
    """evidence: {name: (T,)} with any of kappa, nu, alpha, mu, delta, xi, f_hand, f_motion,
    f_geo, chi; predicted / ground_truth: [[onset, release], ...] inclusive frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    T = len(next(iter(evidence.values())))
    t = np.arange(T)
    fig, axes = plt.subplots(4, 1, figsize=(11, 8), sharex=True, gridspec_kw={"height_ratios": [3, 3, 3, 1]})
    groups = (("cues", ("kappa", "nu", "alpha", "mu", "delta")), ("branches", ("f_hand", "f_motion", "f_geo", "xi")),
              ("score", ("chi",)))
    for ax, (name, keys) in zip(axes, groups):
        shown = [k for k in keys if k in evidence]
        for k in shown:
            ax.plot(t, evidence[k], label=k, lw=1.2)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel(name)
        if shown:
            ax.legend(loc="upper right", fontsize=7, ncol=5)
        for s, e in ground_truth:
            ax.axvspan(s, e, color="green", alpha=0.08)
    if tau_on is not None:
        axes[2].axhline(tau_on, color="k", ls="--", lw=0.8)
    if tau_off is not None:
        axes[2].axhline(tau_off, color="k", ls=":", lw=0.8)
    ax = axes[3]
    for s, e in ground_truth:
        ax.barh(1, e - s + 1, left=s, color="green", height=0.6)
    for s, e in predicted:
        ax.barh(0, e - s + 1, left=s, color="tab:blue", height=0.6)
    ax.set_yticks([0, 1], ["predicted", "ground truth"])
    ax.set_xlabel("frame")
    ax.set_xlim(0, max(T - 1, 1))
    fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()
