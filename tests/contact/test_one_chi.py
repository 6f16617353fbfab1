"""One χ (issue 16): the evidence stage fuses χ with the ablation switches and the engaged
gating (pipeline.decoded_chi), and the contacts stage's run decodes exactly the stored χ."""

from __future__ import annotations

import dataclasses

import numpy as np

from howtransfer.contact.config import ContactsConfig, EvidenceConfig
from howtransfer.contact.decode import frames
from howtransfer.contact.evidence import Evidence
from howtransfer.contact.pipeline import decoded_chi
from howtransfer.contact.stages.contacts import ContactsInputs, run

FPS = 30.0
T = 200


def evidence(f_hand=0.0, f_geo=0.0, delta=0.0, chi=0.0) -> Evidence:
    z = np.zeros(T)
    full = {k: z.copy() for k in (f.name for f in dataclasses.fields(Evidence))}
    for k, v in {"f_hand": f_hand, "f_geo": f_geo, "delta": delta, "chi": chi}.items():
        full[k] = np.broadcast_to(np.asarray(v, float), (T,)).copy()
    full["kappa"], full["nu"], full["alpha"], full["alpha_track"] = np.ones(T), np.ones(T), np.ones(T), np.zeros(T)
    return Evidence(**full)


def block(s: int, e: int, level: float = 1.0) -> np.ndarray:
    x = np.zeros(T)
    x[s : e + 1] = level
    return x


def test_geometry_keeps_chi_only_near_a_displaced_object():
    cfg = EvidenceConfig()
    reach = frames(cfg.engaged_reach_s, FPS)
    _, chi = decoded_chi(evidence(f_hand=block(20, 180), delta=block(100, 120)), FPS, cfg)
    assert chi[110] > 0.9 and chi[100 - reach - 2] == 0.0 and chi[120 + reach + 2] == 0.0


def test_without_geometry_neither_gating_nor_the_geometric_branch_nor_coupled_alpha_raise_chi():
    cfg = EvidenceConfig(use_geometry=False)
    ev = evidence(f_hand=block(20, 180), f_geo=block(100, 120), delta=block(100, 120))
    f_hand, chi = decoded_chi(ev, FPS, cfg)
    assert np.all(f_hand == 0.0) and np.all(chi == 0.0)  # α of the track alone is 0 here: F_hand falls, F_geo is dropped
    _, chi_geo = decoded_chi(ev, FPS, EvidenceConfig())
    assert chi_geo[110] > 0.9


def test_contacts_decode_the_stored_chi_not_a_recomputed_one():
    """Branches all zero, χ one block: a χ recomputed from the branches would find nothing."""
    ev = evidence(chi=block(60, 120), delta=block(60, 120))
    inputs = ContactsInputs(FPS, None, ev, True, True, None, None, None)
    dec = run(inputs, ContactsConfig(hand_snap=False))
    assert len(dec.contacts) == 1 and abs(dec.contacts[0][0] - 60) <= 2 and abs(dec.contacts[0][1] - 120) <= 2
