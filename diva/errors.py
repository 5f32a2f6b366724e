"""The error of data that cannot be used, shared by the method and every source."""

from __future__ import annotations


class LogError(ValueError):
    """A log that cannot be read, written or learned from; the message names the file and the field."""
