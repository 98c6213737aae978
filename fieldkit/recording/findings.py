"""Audit and salvage findings: what went wrong with a recording, as data.

Damage never raises or asserts: every reader, decoder and audit check turns
what it found into :class:`Finding` values that travel with the recording.
This module depends on nothing but the standard library, so the byte readers
can report findings without importing pandas.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Finding", "SEVERITIES"]

SEVERITIES: tuple[str, ...] = ("info", "warning", "error")


@dataclass(frozen=True)
class Finding:
    """One audit or salvage finding about a recording."""

    severity: str
    kind: str
    topic: str | None
    detail: str

    def __post_init__(self) -> None:
        if self.severity not in SEVERITIES:
            raise ValueError(f"severity must be one of {SEVERITIES}, got {self.severity!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"severity": self.severity, "kind": self.kind, "topic": self.topic, "detail": self.detail}
