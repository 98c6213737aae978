"""Recordings in and out (DESIGN §1, floor 2).

- :mod:`.recording` — the :class:`Recording` type every stage shares, and
  :mod:`.align` (its uniform-timebase view);
- :mod:`.readers` — raw, indexed access to ROS1 / rosbag2 / MCAP files, with salvage;
- :mod:`.decode` — whole topics into NumPy columns;
- :mod:`.mapping`, :mod:`.roles`, :mod:`.open` — topic mapping and :func:`open_recording`;
- :mod:`.audit` — data-quality findings; :mod:`.export` — parquet tables;
- :mod:`.writers` — a recording as a real bag; :mod:`.layout` — the DESIGN §8 topics.
"""

from fieldkit.io.open import open_recording
from fieldkit.io.recording import STATE_COLUMNS, THRUST_COLUMNS, Finding, Recording
from fieldkit.io.writers import OdomNoise, write_recording

__all__ = ["Recording", "Finding", "STATE_COLUMNS", "THRUST_COLUMNS", "open_recording", "write_recording",
           "OdomNoise"]
