"""Scripted hand motion: keyframed wrist poses and closure, minimum-jerk between keys.

A ``Script`` is built in seconds: ``move`` appends a rest-to-rest minimum-jerk segment of the
hand pose T_world_hand (hand frame H of ``hand.py``), ``close`` ramps the closure kappa, and
``grasp``/``release`` record contact events. ``realize`` samples it at the frame rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau clipped to [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    return t**3 * (10 - 15 * t + 6 * t**2)


@dataclass
class ContactEvent:
    """A held interval in seconds; mode "place" (object set down) or "drop" (falls after release)."""

    object_id: str
    onset_s: float
    release_s: float | None = None
    mode: str = "place"


@dataclass
class Script:
    """Keyframes: pose keys (t [s], T_world_hand (4, 4)), closure keys (t, kappa), grasp-type keys."""

    start: np.ndarray
    grasp: str = "power"
    keys: list = field(default_factory=list)
    kkeys: list = field(default_factory=list)
    gkeys: list = field(default_factory=list)
    contacts: list[ContactEvent] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.keys = [(0.0, self.start.copy())]
        self.kkeys = [(0.0, 0.0)]
        self.gkeys = [(0.0, self.grasp)]

    @property
    def t(self) -> float:
        return self.keys[-1][0]

    @property
    def pose(self) -> np.ndarray:
        return self.keys[-1][1]

    @property
    def kappa_time(self) -> float:
        return self.kkeys[-1][0]

    def move(self, T_world_hand: np.ndarray, duration: float) -> None:
        self.keys.append((self.t + max(duration, 1e-3), np.array(T_world_hand, dtype=float)))

    def wait(self, duration: float) -> None:
        self.move(self.pose, duration)

    def close(self, t0: float, duration: float, kappa: float) -> None:
        """Ramp closure to ``kappa`` over [t0, t0 + duration] (t0 clamped after the last ramp)."""
        t0 = max(t0, self.kappa_time)
        self.kkeys.append((t0, self.kkeys[-1][1]))
        self.kkeys.append((t0 + max(duration, 1e-3), float(kappa)))

    def set_grasp(self, grasp: str) -> None:
        """Switch the closure shape; only while the hand is fully open (kappa = 0)."""
        self.gkeys.append((self.kappa_time, grasp))

    def grasp_event(self, object_id: str, t: float) -> None:
        self.contacts.append(ContactEvent(object_id, t))

    def release_event(self, t: float, mode: str = "place") -> None:
        self.contacts[-1].release_s = t
        self.contacts[-1].mode = mode

    def scale_time(self, factor: float) -> None:
        self.keys = [(t * factor, T) for t, T in self.keys]
        self.kkeys = [(t * factor, k) for t, k in self.kkeys]
        self.gkeys = [(t * factor, g) for t, g in self.gkeys]
        for c in self.contacts:
            c.onset_s *= factor
            c.release_s = None if c.release_s is None else c.release_s * factor


def _interp_scalar(keys: list, t: np.ndarray) -> np.ndarray:
    ts = np.array([k[0] for k in keys])
    vs = np.array([k[1] for k in keys])
    out = np.full(len(t), vs[-1])
    for i in range(len(ts) - 1):
        m = (t >= ts[i]) & (t < ts[i + 1])
        out[m] = vs[i] + (vs[i + 1] - vs[i]) * min_jerk((t[m] - ts[i]) / (ts[i + 1] - ts[i]))
    out[t < ts[0]] = vs[0]
    return out


def realize(script: Script, fps: float, n_frames: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Sample at frames 0..n_frames-1 (t = i / fps): T_world_hand (T, 4, 4) [m], kappa (T,),
    grasp type per frame."""
    t = np.arange(n_frames) / fps
    T_out = np.tile(np.eye(4), (n_frames, 1, 1))
    T_out[:] = script.keys[-1][1]
    for (t0, A), (t1, B) in zip(script.keys[:-1], script.keys[1:], strict=True):
        m = (t >= t0) & (t < t1)
        if not m.any():
            continue
        s = min_jerk((t[m] - t0) / (t1 - t0))
        T_out[m, :3, 3] = A[:3, 3] + s[:, None] * (B[:3, 3] - A[:3, 3])
        rots = Rotation.from_matrix(np.stack([A[:3, :3], B[:3, :3]]))
        T_out[m, :3, :3] = Slerp([0.0, 1.0], rots)(s).as_matrix()
    kappa = _interp_scalar(script.kkeys, t)
    gts = np.array([g[0] for g in script.gkeys])
    grasp = [script.gkeys[max(0, int(np.searchsorted(gts, ti, side="right")) - 1)][1] for ti in t]
    return T_out, kappa, grasp
