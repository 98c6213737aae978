"""Raw access to recordings: ROS1 bags, rosbag2 (MCAP, sqlite3) and bare MCAP.

:func:`open_raw` detects the format and returns a :class:`RawSource` that
reads only the wanted topics' bytes (indexed readers over a memory map),
salvaging truncated or damaged files with findings (:mod:`.salvage`).
"""

from fieldkit.io.readers.raw import Channel, RawSource, RawTopic, open_raw

__all__ = ["open_raw", "RawSource", "RawTopic", "Channel"]
