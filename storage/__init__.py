"""Artifact store, run records, corpus reading and writing, video I/O."""
