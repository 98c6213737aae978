"""Recordings in and out (DESIGN §1, floor 2).

- :mod:`.recording` — the :class:`Recording` type every stage shares, and
  :mod:`.align` (its uniform-timebase view); :mod:`.columns` and
  :mod:`.findings` — the column names and :class:`Finding`, free of pandas;
- :mod:`.readers` — raw, indexed access to ROS1 / rosbag2 / MCAP files, with salvage;
- :mod:`.decode` — whole topics into NumPy columns;
- :mod:`.mapping`, :mod:`.roles`, :mod:`.importer` — topic mapping and :func:`open_recording`;
- :mod:`.audit` — data-quality findings; :mod:`.export` — parquet tables;
- :mod:`.writers` — a recording as a real bag; :mod:`.layout` — the DESIGN §8 topics.

The names below are loaded on first use, so ``from fieldkit.io import layout``
(or any other submodule) does not import pandas or the writers.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fieldkit.io.columns import STATE_COLUMNS, THRUST_COLUMNS
    from fieldkit.io.findings import Finding
    from fieldkit.io.importer import open_recording
    from fieldkit.io.recording import Recording
    from fieldkit.io.writers import OdomNoise, write_recording

__all__ = ["Recording", "Finding", "STATE_COLUMNS", "THRUST_COLUMNS", "open_recording", "write_recording",
           "OdomNoise"]

#: public name -> module that defines it
_WHERE = {
    "Recording": "fieldkit.io.recording",
    "Finding": "fieldkit.io.findings",
    "STATE_COLUMNS": "fieldkit.io.columns",
    "THRUST_COLUMNS": "fieldkit.io.columns",
    "open_recording": "fieldkit.io.importer",
    "write_recording": "fieldkit.io.writers",
    "OdomNoise": "fieldkit.io.writers",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(_WHERE[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
