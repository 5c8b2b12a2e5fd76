"""The one error type every importer raises for bad input."""

from __future__ import annotations


class ScenarioImportError(ValueError):
    """A source file that cannot be imported; names the file and what is wrong with it.

    Attributes:
        path: The offending file (or ``<memory>``).
        reason: What is wrong, in words.
    """

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = path
        self.reason = reason
