"""Recordings in and out: the Recording type, readers, writers, audit."""

from fieldkit.io.recording import STATE_COLUMNS, THRUST_COLUMNS, Finding, Recording

__all__ = ["Recording", "Finding", "STATE_COLUMNS", "THRUST_COLUMNS"]
