"""Prefect flows over a corpus (convert, rerun, evaluate, sample) and the ``howtransfer`` CLI."""
