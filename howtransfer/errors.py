"""One exception base for the whole project; every subclass carries a stable reason code.

The code (``"calibration.not_rigid"``) is what run records, ``status --json`` and outside
checks read; the message is for people. Codes never change once published.
"""

from __future__ import annotations


class HowTransferError(Exception):
    """Base error: ``code`` is the stable reason code, ``demo``/``file`` say where."""

    default_code = "internal.error"

    def __init__(self, code: str | None, message: str, *, demo: str | None = None, file: str | None = None):
        self.code = code or self.default_code
        self.reason = message
        self.demo = demo
        self.file = file
        super().__init__(self._format())

    def _format(self) -> str:
        where = ": ".join(p for p in (self.demo, self.file) if p)
        return f"{where}: {self.reason} [{self.code}]" if where else f"{self.reason} [{self.code}]"

    def located(self, *, demo: str | None = None, file: str | None = None) -> HowTransferError:
        """Fill in demo/file when the raiser did not know them; returns self."""
        self.demo = self.demo or demo
        self.file = self.file or file
        self.args = (self._format(),)
        return self

    def __str__(self) -> str:  # keep located() updates visible
        return self._format()


class CorpusError(HowTransferError):
    """The corpus or a demo folder breaks CORPUS_FORMAT.md (``demo.*``, ``corpus.*``)."""

    default_code = "demo.invalid"


class CalibrationError(HowTransferError):
    """Intrinsics or extrinsics are unusable (``calibration.*``)."""

    default_code = "calibration.invalid"


class VideoError(HowTransferError):
    """A view's video or frame folder cannot be read as promised (``video.*``)."""

    default_code = "video.unreadable"


class ConfigError(HowTransferError):
    """The pipeline configuration is invalid (``config.*``); a usage error, exit code 2."""

    default_code = "config.invalid"


class BackendUnavailableError(HowTransferError):
    """A backend needs a package or local checkpoint that is not there (``backend.*``)."""

    default_code = "backend.unavailable"


class HandsError(HowTransferError):
    """Hand detection or reconstruction cannot produce a trajectory (``hands.*``)."""

    default_code = "hands.invalid"


class ContactError(HowTransferError):
    """Contact localisation cannot bind an object or decode contacts (``contact.*``)."""

    default_code = "contact.invalid"


class ArtifactError(HowTransferError):
    """An artifact on disk is missing or does not match its schema (``artifact.*``)."""

    default_code = "artifact.invalid"
