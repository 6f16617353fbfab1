"""Synthetic calibrated two-view hand-object corpus generator with ground truth (issue 3).

``generate_demo(seed, index, family, config) -> SyntheticDemo``; writing it to disk in
CORPUS_FORMAT.md form is ``storage.corpus_writer``'s job.
"""

from howtransfer.synth.config import NEGATIVE_FAMILIES, POSITIVE_FAMILIES, TASK_FAMILIES, SynthConfig
from howtransfer.synth.demo import SyntheticDemo, demo_id_for, family_for, generate_demo

__all__ = [
    "NEGATIVE_FAMILIES",
    "POSITIVE_FAMILIES",
    "TASK_FAMILIES",
    "SynthConfig",
    "SyntheticDemo",
    "demo_id_for",
    "family_for",
    "generate_demo",
]
