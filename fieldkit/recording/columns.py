"""Column names of the recording tables (DESIGN §2), shared by every stage.

Kept apart from :mod:`fieldkit.recording.recording` so that modules which only need
the names (the aligned view, the writers) do not depend on the table type.
"""

from __future__ import annotations

__all__ = ["STATE_COLUMNS", "THRUST_COLUMNS", "REFERENCE_PREFIX", "REFERENCE_COLUMNS"]

STATE_COLUMNS: tuple[str, ...] = ("x", "y", "psi", "u", "v", "r")
THRUST_COLUMNS: tuple[str, ...] = ("f1", "f2", "f3", "f4")
#: Prefix of the reference columns in a joined table (``Recording.to_pandas()``, ``Recording.aligned()``).
REFERENCE_PREFIX = "reference_"
REFERENCE_COLUMNS: tuple[str, ...] = tuple(REFERENCE_PREFIX + c for c in STATE_COLUMNS)
