"""Bounded decompression of chunks and messages (zstd, lz4, bz2).

A compressed chunk declares its uncompressed size before its data. That size, not the
data, bounds what is inflated: decompression stops one byte past the declared size, so a
chunk that inflates to gigabytes (a "decompression bomb") costs at most its declared size,
and a declared size is only believed up to :data:`MAX_RATIO` times the compressed bytes
(plus :data:`SLACK`). A forged frame size inside the data (zstd frames carry their own)
is never used to allocate. Everything raises :class:`InflateError`, which the readers turn
into a ``corrupt_chunk`` finding.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["InflateError", "MAX_RATIO", "SLACK", "MAX_MESSAGE", "inflate", "declared_ok", "budget"]

#: the most a chunk's declared size may exceed its compressed size (real ROS data compresses far less)
MAX_RATIO = 64
#: bytes always allowed on top of ``MAX_RATIO`` times the compressed size
SLACK = 1 << 20
#: the largest single message inflated when no size is declared (rosbag2 per-message zstd; also at most
#: ``MAX_RATIO`` times its compressed size)
MAX_MESSAGE = 256 << 20


class InflateError(ValueError):
    """Compressed data that is damaged, or inflates beyond what was declared."""


def budget(file_size: int) -> int:
    """The most bytes inflated from one file in one read: the larger of 256 MiB and 6 times the file.

    A file under 100 MB so never holds more than about 600 MB of inflated chunks, whatever its
    chunks declare; real recordings compress their analysis topics far less than that.
    """
    return max(256 << 20, 6 * file_size)


def declared_ok(declared: int, compressed: int) -> bool:
    """Whether a chunk of ``compressed`` bytes may believably inflate to ``declared`` bytes."""
    return 0 <= declared <= MAX_RATIO * compressed + SLACK


def inflate(codec: str, data: bytes | memoryview, size: int | None) -> bytes:
    """``data`` decompressed with ``codec`` (``zstd``, ``lz4``, ``bz2``), exactly ``size`` bytes when given.

    Args:
        codec: The compression name.
        data: The compressed bytes.
        size: The declared uncompressed size, or ``None`` (then at most :data:`MAX_MESSAGE` bytes).

    Raises:
        InflateError: unknown codec, damaged data, a declared size beyond belief, or output
            that differs from the declared size (the message says which).
    """
    if size is not None and not declared_ok(size, len(data)):
        raise InflateError(f"declares {size} uncompressed bytes from {len(data)} compressed bytes "
                           f"(more than {MAX_RATIO}:1); not inflated")
    limit = min(MAX_MESSAGE, MAX_RATIO * len(data) + 4096) if size is None else size
    try:
        out = _inflate(codec, data, limit + 1)
    except InflateError:
        raise
    except Exception as err:  # zstd/lz4/bz2 raise their own error types (and MemoryError)
        raise InflateError(f"{codec} decompression failed ({type(err).__name__}: {err})") from None
    if len(out) > limit:
        raise InflateError(f"inflates beyond its declared {limit} bytes; not inflated further")
    if size is not None and len(out) != size:
        raise InflateError(f"holds {len(out)} bytes, its header says {size}")
    return out


def _inflate(codec: str, data: bytes | memoryview, cap: int) -> bytes:
    """At most ``cap`` bytes of the decompressed stream (stopping there; never allocating more)."""
    if codec == "zstd":
        import zstandard

        if zstandard.frame_content_size(data) == cap - 1:  # one frame of the declared size: one allocation
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=cap - 1)
        with zstandard.ZstdDecompressor().stream_reader(bytes(data), read_across_frames=True) as reader:
            return _drain(reader.read, cap)
    if codec == "lz4":
        import lz4.frame

        return _drain_decompressor(lz4.frame.LZ4FrameDecompressor(), data, cap)
    if codec == "bz2":
        import bz2

        return _drain_decompressor(bz2.BZ2Decompressor(), data, cap)
    raise InflateError(f"unsupported compression {codec!r}")


def _drain_decompressor(dec: Any, data: bytes | memoryview, cap: int) -> bytes:
    """At most ``cap`` bytes from an incremental decompressor with ``decompress(buf, max_length)`` and ``eof``
    (lz4.frame and bz2 share that interface): the input is fed once, then drained in bounded pieces."""
    parts: list[bytes] = []
    got, buf = 0, bytes(data)
    while got < cap and not dec.eof:
        piece = dec.decompress(buf, max_length=cap - got)
        buf = b""
        if not piece:
            break
        parts.append(piece)
        got += len(piece)
    return b"".join(parts)


def _drain(read: Callable[[int], bytes], cap: int) -> bytes:
    parts, got = [], 0
    while got < cap:
        piece = read(cap - got)
        if not piece:
            break
        parts.append(piece)
        got += len(piece)
    return b"".join(parts)
