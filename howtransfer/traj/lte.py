"""Laplacian trajectory editing (LTE, Nierhoff et al. 2016) of gripper positions (paper App. D).

Only the translational trajectory X (T, 3) [m] is edited; orientations stay as propagated.
The edited trajectory solves the least-squares problem of App. D,

    argmin_X ‖L X − L X₀‖² + Σ_c λ_c ‖x_{i_c} − x̂_c‖² + λ_p ‖X − X₀‖²,

with L the uniform second-difference Laplacian of the interior points (row i is
x_i − (x_{i−1} + x_{i+1}) / 2; endpoints have no row, they are held by their constraints) and
constraints (index, target, weight): refinement pins the onset to x₀ + δ̄ (λ_c = 200) and the
release to its propagated position (λ_e = 100), λ_p = 0.01.

Scale (design; App. D leaves L's scale open): the two trajectory terms are the discretised
integrals over normalised segment time s ∈ [0, 1] (N = T − 1 steps): ∫‖x'' − x₀''‖² ds =
4 N³ ‖L X − L X₀‖² and ∫‖x − x₀‖² ds = ‖X − X₀‖² / N, so the λ's mean the same for a short
and a long segment. With the per-frame L unscaled, λ_p = 0.01 confines a 1 cm onset edit to
the first ~5 frames (measured on a 60-frame arc), a kink rather than the smooth deformation
the paper describes; scaled, the correction fades almost linearly to the end (a linear fade
bends nothing).

Contact correction (App. D): the point cloud near the onset grasp is projected on the jaw
axis; the contact centre is the middle of its two extremal sides, δ = c − x, averaged over
the grasp modes. Augmentation: the centre control point is moved by r ∈ U(0.15, 0.25)·D
(D = ‖x_{T−1} − x_1‖) orthogonally to the local tangent and LTE re-solved with the ends
fixed; a variant is kept when at most N_max = 30 clearance points lie within 0.05 m of its
midpoint, up to five per base trajectory.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

LAMBDA_C = 200.0  # paper App. D: onset (contact-corrected) constraint weight
LAMBDA_E = 100.0  # paper App. D: segment endpoint constraint weight
LAMBDA_P = 0.01  # paper App. D: weak regularisation towards the propagated trajectory
AUG_R_MIN, AUG_R_MAX = 0.15, 0.25  # paper App. D: perturbation radius ∈ U(0.15 D, 0.25 D)
CLEARANCE_RADIUS_M = 0.05  # paper App. D: obstacle points counted within this of the midpoint
CLEARANCE_MAX_POINTS = 30  # paper App. D: N_max
AUG_KEEP = 5  # paper App. D: accepted augmentations per refined base trajectory
JAW_RADIAL_M = 0.02  # design: cloud points within this of the jaw axis count for the contact centre
JAW_HALF_OPENING_M = 0.10  # design: ... and within this along it: the whole chord of a hand-sized object (clipped at half the stroke, a surface cloud kept one side only and moved the TCP the wrong way)


def laplacian(T: int) -> np.ndarray:
    """(T − 2, T) uniform Laplacian of the interior points (zero rows for T < 3)."""
    L = np.zeros((max(T - 2, 0), T))
    for r in range(T - 2):
        L[r, r : r + 3] = (-0.5, 1.0, -0.5)
    return L


def lte(X0: np.ndarray, constraints: Sequence[tuple[int, np.ndarray, float | None]], lambda_p: float = LAMBDA_P) -> np.ndarray:
    """Edited positions (T, 3) [m] of X0 (T, 3) under position constraints (index, target
    (3,) [m], weight); weight None holds the point exactly at its target (eliminated)."""
    X0 = np.asarray(X0, dtype=np.float64)
    T = len(X0)
    L = laplacian(T)
    N = max(T - 1, 1)
    w_l, w_p = 4.0 * N**3, lambda_p / N  # integrals over normalised segment time (module docstring)
    A = w_l * (L.T @ L) + w_p * np.eye(T)
    b = w_l * (L.T @ (L @ X0)) + w_p * X0
    X = X0.copy()
    fixed = np.zeros(T, bool)
    for i, target, w in constraints:
        if not -T <= i < T:
            raise ValueError(f"constraint index {i} outside a {T}-point trajectory")
        i %= T
        if w is None:
            fixed[i], X[i] = True, np.asarray(target, dtype=np.float64)
        else:
            A[i, i] += w
            b[i] += w * np.asarray(target, dtype=np.float64)
    free = ~fixed
    if free.any():
        X[free] = np.linalg.solve(A[np.ix_(free, free)], b[free] - A[np.ix_(free, fixed)] @ X[fixed])
    return X


def refine(X0: np.ndarray, delta: np.ndarray, lambda_c: float = LAMBDA_C, lambda_e: float = LAMBDA_E, lambda_p: float = LAMBDA_P) -> np.ndarray:
    """Contact-aware refinement (App. D): the onset moves by delta (3,) [m], the release stays."""
    X0 = np.asarray(X0, dtype=np.float64)
    return lte(X0, [(0, X0[0] + np.asarray(delta, dtype=np.float64), lambda_c), (len(X0) - 1, X0[-1], lambda_e)], lambda_p)


def carried(X0: np.ndarray, delta: np.ndarray, R_seq: np.ndarray) -> np.ndarray:
    """X0 (T, 3) [m] with the onset correction delta (3,) [m, world] carried rigidly with the
    gripper at every frame: x_t + R_t R_0ᵀ delta, R_seq (T, 3, 3) = R_world_tcp. The gripper keeps
    the pose relative to the object it has at the corrected onset, so the grasped object follows
    the demonstrated object path exactly (the wrist carries it rigidly); an LTE blend of the two
    ends' offsets does not when the wrist turns in between (a pour tilts 90° and back: up to
    √2 |delta| off mid-way)."""
    R = np.asarray(R_seq, np.float64)
    return np.asarray(X0, np.float64) + np.einsum("tij,kj,k->ti", R, R[0], np.asarray(delta, np.float64))


def jaw_span(points: np.ndarray, grasp_pos: np.ndarray, jaw_axis: np.ndarray,
             radial_m: float = JAW_RADIAL_M, half_opening_m: float = JAW_HALF_OPENING_M) -> tuple[float, float, int] | None:
    """(s_min, s_max [m], n): the extremal projections on the jaw (closing) axis, measured from
    the grasp position, of the n object points (N, 3) [m] between the jaws (within radial_m of
    the axis and half_opening_m along it); None when no point is there. Same frame throughout."""
    a = np.asarray(jaw_axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    d = np.asarray(points, dtype=np.float64).reshape(-1, 3) - np.asarray(grasp_pos, dtype=np.float64)
    s = d @ a
    radial = np.linalg.norm(d - s[:, None] * a, axis=1)
    sel = (radial <= radial_m) & (np.abs(s) <= half_opening_m)
    if not sel.any():
        return None
    return float(s[sel].min()), float(s[sel].max()), int(sel.sum())


def contact_correction(points: np.ndarray, grasp_pos: np.ndarray, jaw_axis: np.ndarray,
                       radial_m: float = JAW_RADIAL_M, half_opening_m: float = JAW_HALF_OPENING_M) -> np.ndarray | None:
    """δ = c − x (3,) [m] for one grasp: points (N, 3) [m] of the object cloud, the grasp
    position x and its jaw (closing) axis in the same frame; c is the middle of the extremal
    projections on the axis of the points between the jaws. None when no point is there."""
    span = jaw_span(points, grasp_pos, jaw_axis, radial_m, half_opening_m)
    if span is None:
        return None
    a = np.asarray(jaw_axis, dtype=np.float64)
    return a / np.linalg.norm(a) * 0.5 * (span[0] + span[1])


def clearance_count(X: np.ndarray, clearance_points: np.ndarray, radius_m: float = CLEARANCE_RADIUS_M) -> int:
    """Obstacle points within radius_m of the trajectory midpoint X[T // 2]."""
    P = np.asarray(clearance_points, dtype=np.float64).reshape(-1, 3)
    return int((np.linalg.norm(P - np.asarray(X)[len(X) // 2], axis=1) <= radius_m).sum())


@dataclass(frozen=True)
class Augmentation:
    """One drawn perturbation: the re-solved positions (T, 3) [m], the clearance points within
    the radius of its midpoint, and whether it was kept."""

    positions_m: np.ndarray
    clearance_count: int
    accepted: bool


def augmentations(X: np.ndarray, rng: np.random.Generator, clearance_points: np.ndarray | None = None, tries: int = 20,
                  keep: int = AUG_KEEP, lambda_c: float = LAMBDA_C, lambda_p: float = LAMBDA_P,
                  r_min: float = AUG_R_MIN, r_max: float = AUG_R_MAX, clearance_radius_m: float = CLEARANCE_RADIUS_M,
                  clearance_max_points: int = CLEARANCE_MAX_POINTS) -> list[Augmentation]:
    """Every perturbation drawn for a refined trajectory X (T, 3) [m], accepted or not, until
    ``keep`` are accepted or ``tries`` are drawn: the centre point pulled (weight lambda_c)
    to a point moved by r ~ U(r_min D, r_max D) orthogonally to the tangent, the ends fixed;
    accepted when at most ``clearance_max_points`` clearance points lie within
    ``clearance_radius_m`` of the variant's midpoint."""
    X = np.asarray(X, dtype=np.float64)
    T = len(X)
    if T < 5 or keep <= 0:
        return []
    c = T // 2
    D = float(np.linalg.norm(X[-1] - X[1]))
    if D <= 1e-6:
        return []
    tangent = X[c + 1] - X[c - 1]
    tn = np.linalg.norm(tangent)
    tangent = tangent / tn if tn > 1e-9 else (X[-1] - X[0]) / max(float(np.linalg.norm(X[-1] - X[0])), 1e-9)
    out: list[Augmentation] = []
    for _ in range(tries):
        u = rng.normal(size=3)
        u -= (u @ tangent) * tangent
        if np.linalg.norm(u) < 1e-9:
            continue
        u /= np.linalg.norm(u)
        r = rng.uniform(r_min * D, r_max * D)
        Y = lte(X, [(0, X[0], None), (c, X[c] + r * u, lambda_c), (T - 1, X[-1], None)], lambda_p)
        n = 0 if clearance_points is None else clearance_count(Y, clearance_points, clearance_radius_m)
        out.append(Augmentation(Y, n, n <= clearance_max_points))
        if sum(a.accepted for a in out) == keep:
            break
    return out


def augment(X: np.ndarray, rng: np.random.Generator, clearance_points: np.ndarray | None = None, tries: int = 20,
            keep: int = AUG_KEEP, lambda_c: float = LAMBDA_C, lambda_p: float = LAMBDA_P) -> list[np.ndarray]:
    """Up to ``keep`` collision-checked variants (T, 3) of a refined trajectory X (T, 3) [m]
    (the accepted ones of :func:`augmentations`)."""
    return [a.positions_m for a in augmentations(X, rng, clearance_points, tries, keep, lambda_c, lambda_p) if a.accepted]
