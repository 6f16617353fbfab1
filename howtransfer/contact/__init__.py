"""Open-world contact localisation (paper §3.2, App. B): hand cues, object proposals,
late-bound object capsule, sparse geometry, evidence fusion and hysteresis decoding.

Pure method code: arrays in, frozen dataclasses out. Configuration lives in
``howtransfer.contact.config``.
"""
