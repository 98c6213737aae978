"""Recordings in and out (DESIGN §1, floor 2).

- the shared type is :mod:`fieldkit.recording` (one floor down); ``Recording``,
  ``Finding`` and the column names are re-exported here for the API's sake;
- :mod:`.readers` — raw, indexed access to ROS1 / rosbag2 / MCAP files, with salvage;
- :mod:`.decode` — whole topics into NumPy columns;
- :mod:`.mapping`, :mod:`.roles`, :mod:`.importer` — topic mapping and :func:`open_recording`;
- :mod:`.audit` — data-quality findings; :mod:`.export` — parquet tables;
- :mod:`.writers` — a recording as a real bag; :mod:`.layout` — the DESIGN §8 topics.

The names below are loaded on first use, so ``from fieldkit.io import layout``
(or any other submodule) does not import pandas or the writers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fieldkit.lazy import lazy_exports

if TYPE_CHECKING:
    from fieldkit.io.importer import open_recording
    from fieldkit.io.writers import OdomNoise, write_recording
    from fieldkit.recording.columns import STATE_COLUMNS, THRUST_COLUMNS
    from fieldkit.recording.findings import Finding
    from fieldkit.recording.recording import Recording

__all__ = ["Recording", "Finding", "STATE_COLUMNS", "THRUST_COLUMNS", "open_recording", "write_recording",
           "OdomNoise"]

#: public name -> module that defines it
_WHERE = {
    "Recording": "fieldkit.recording.recording",
    "Finding": "fieldkit.recording.findings",
    "STATE_COLUMNS": "fieldkit.recording.columns",
    "THRUST_COLUMNS": "fieldkit.recording.columns",
    "open_recording": "fieldkit.io.importer",
    "write_recording": "fieldkit.io.writers",
    "OdomNoise": "fieldkit.io.writers",
}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, globals())
