"""Recordings in and out: the Recording type, readers, writers, audit."""

from fieldkit.io.noise import OdomNoise
from fieldkit.io.open import open_recording
from fieldkit.io.recording import STATE_COLUMNS, THRUST_COLUMNS, Finding, Recording
from fieldkit.io.writers import write_recording

__all__ = ["Recording", "Finding", "STATE_COLUMNS", "THRUST_COLUMNS", "open_recording", "write_recording",
           "OdomNoise"]
