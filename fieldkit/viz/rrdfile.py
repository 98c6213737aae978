"""Recognise ``.rrd`` files: any Rerun recording (by its magic bytes), and the ones fieldkit wrote.

A Rerun recording file starts with the four bytes ``RRF2`` (``RRF0`` in
older releases). fieldkit marks its own recordings with the recording
property :data:`MARK_PROPERTY` (``written_by = "fieldkit"``); ``.rrd`` files
fieldkit wrote before the mark are recognised by their application id
``fieldkit``. ``report --rrd`` replaces an existing file only if it is one of
these (:mod:`fieldkit.atomic.owner`).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["RRD_MAGICS", "MARK_PROPERTY", "APPLICATION_ID", "looks_like_rrd", "is_fieldkit_rrd"]

#: The first four bytes of a Rerun recording file.
RRD_MAGICS: tuple[bytes, ...] = (b"RRF2", b"RRF0")
#: The recording property that marks an ``.rrd`` as written by fieldkit.
MARK_PROPERTY = "fieldkit_output"
#: The Rerun application id of every recording fieldkit writes.
APPLICATION_ID = "fieldkit"


def looks_like_rrd(path: str | Path) -> bool:
    """Whether ``path`` is a regular file that starts like a Rerun recording (read without blocking)."""
    from fieldkit.atomic.owner import read_head

    head = read_head(Path(path), 4)
    return head is not None and head in RRD_MAGICS


def is_fieldkit_rrd(path: str | Path) -> bool:
    """Whether ``path`` is a Rerun recording that fieldkit wrote (its mark, or its application id)."""
    if not looks_like_rrd(path):
        return False
    try:
        from rerun.chunk import RrdReader

        reader = RrdReader(str(path))
        stores = reader.recordings()
        if not stores:
            return False
        if stores[0].application_id == APPLICATION_ID:
            return True
        for chunk in reader.stream().to_chunks():
            if chunk.entity_path == f"/__properties/{MARK_PROPERTY}":
                return "fieldkit" in str(chunk.to_record_batch().to_pydict().get("written_by"))
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException:  # noqa: BLE001 - a damaged file makes Rerun's reader raise anything, a Rust panic too
        return False
    return False
