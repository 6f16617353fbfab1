"""The contact stages (DESIGN §2): hand_cues, object_proposals, object_capsule, scene_geometry,
evidence, contacts. Each has its own task module (tasks/<stage>.py: load the inputs once, call
the pure ``run`` of howtransfer/contact/stages/<stage>.py or howtransfer/contact/scene_geometry.py,
convert); this module lists them in graph order.

No object bound is an outcome, not a failure: object_capsule then publishes an empty capsule
(zero rows) noted ``contact.no_object``; scene_geometry, evidence and contacts publish empty
artifacts carrying that root note. Contacts with zero contact segments for any other reason
are noted ``contacts.none``.
"""

from __future__ import annotations

from tasks.contacts import CONTACTS
from tasks.evidence import EVIDENCE
from tasks.hand_cues import HAND_CUES
from tasks.object_capsule import OBJECT_CAPSULE
from tasks.object_proposals import OBJECT_PROPOSALS
from tasks.scene_geometry import SCENE_GEOMETRY

CONTACT_STAGES = (HAND_CUES, OBJECT_PROPOSALS, OBJECT_CAPSULE, SCENE_GEOMETRY, EVIDENCE, CONTACTS)
