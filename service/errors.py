"""The daemon's error: a machine-readable code (README, "Error codes") and a message."""

from __future__ import annotations


class DaemonError(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
