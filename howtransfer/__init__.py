"""HOWTransfer method code: pure functions of arrays and tables.

Nothing in this package imports prefect, opens a file or reads the environment; the
pipeline around it (``schemas`` <- ``storage`` <- ``tasks`` <- ``flows``) does that.
"""

__version__ = "0.1.0"
