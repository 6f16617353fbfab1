"""Evaluation of the method against ground truth (paper App. H)."""
