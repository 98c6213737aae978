"""Write a :class:`Recording` as a real ROS recording (DESIGN §8).

Four formats, all written by the libraries the ROS ecosystem reads with:

==================  ==========================================================
``rosbag2-mcap``    rosbag2 directory, MCAP storage (rosbags), ROS 2 Jazzy types
``rosbag2-sqlite3`` rosbag2 directory, sqlite3 storage (rosbags)
``ros1``            ROS 1 ``.bag`` file (rosbags), Noetic types
``mcap``            bare ``.mcap`` file, ``ros2`` profile, ``ros2msg`` schemas,
                    CDR messages, zstd chunks (mcap)
==================  ==========================================================

Frames on disk follow REP-103/105 (poses in ``map`` ENU, body quantities in
``base_link`` FLU); :mod:`fieldkit.io.writers.messages` converts from the internal
frame. Header stamps and log times are both ``t0 + t_s`` (``t0`` =
``meta["t0_ns"]``, or :data:`~fieldkit.io.layout.DEFAULT_T0_NS` when that is
0), so writes are deterministic: the same recording and seed give the same
bytes. Files are written under a temporary name beside the target and moved
into place at the end, so a failed write leaves nothing behind.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fieldkit.atomic import fsops
from fieldkit.atomic.owner import check_parent, check_plain
from fieldkit.atomic.store import staging_dir
from fieldkit.errors import ConfigError, FieldkitError, RecordingError
from fieldkit.io import layout
from fieldkit.io.layout import FORMATS
from fieldkit.io.writers.messages import TopicData, build_topics
from fieldkit.io.writers.noise import OdomNoise
from fieldkit.recording.recording import Recording

__all__ = ["FORMATS", "write_recording", "output_path", "OdomNoise"]

_SUFFIX = {"ros1": ".bag", "mcap": ".mcap"}


def output_path(path: str | Path, fmt: str) -> Path:
    """The path :func:`write_recording` writes for ``path`` in format ``fmt``, checked to be free.

    Call it before a long computation to fail early on an unusable output path.

    Raises:
        ConfigError: unknown format, wrong suffix, an existing target, or a missing or read-only folder.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"unknown format {fmt!r}; choose one of: {', '.join(FORMATS)}")
    path = Path(path)
    if fmt in _SUFFIX and path.suffix == "":
        check_plain(path.with_suffix(_SUFFIX[fmt]))
    check_plain(path)  # a link (never written through or replaced), a device, a FIFO
    if fmt in _SUFFIX:
        suffix = _SUFFIX[fmt]
        if path.suffix == "":
            path = path.with_suffix(suffix)
        elif path.suffix != suffix:
            raise ConfigError(f"format {fmt!r} writes a {suffix} file; got output path {path}")
        if path.exists():
            raise ConfigError(f"cannot write {path}: it exists already (remove it or choose another path)")
    else:
        if path.suffix.lower() in (".bag", ".mcap", ".db3"):
            raise ConfigError(f"format {fmt!r} writes a rosbag2 directory; {path} looks like a file name "
                              f"(drop the {path.suffix} suffix, or write the ros1 or mcap format)")
        if path.exists() and not path.is_dir():
            raise ConfigError(f"cannot write {path}: {fmt} creates a directory and a file of that name exists")
        if path.is_dir() and any(path.iterdir()):
            raise ConfigError(f"cannot write {path}: it is a non-empty directory")
    check_parent(path)
    return path


def _ordered(topics: list[TopicData]) -> Iterator[tuple[int, int, Any]]:
    """All messages as (stamp, topic index, payload), in log-time order (stable across topics)."""
    streams = [[(t, i, p) for t, p in zip(td.stamps_ns, td.payloads)] for i, td in enumerate(topics)]
    return heapq.merge(*streams, key=lambda m: (m[0], m[1]))


def _meta_json(rec: Recording, t0_ns: int) -> str:
    meta = {**dict(rec.meta), "t0_ns": int(t0_ns), "layout": "fieldkit DESIGN §8"}
    return json.dumps(meta, sort_keys=True, default=str)


def _write_rosbag2(path: Path, rec: Recording, t0_ns: int, plugin: str, noise: OdomNoise | None,
                   seed: int) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    topics = build_topics(rec, t0_ns, store, ros1=False, noise=noise, seed=seed)
    storage = StoragePlugin.MCAP if plugin == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(path, version=9, storage_plugin=storage)
    writer.set_custom_data("fieldkit.meta", _meta_json(rec, t0_ns))
    with writer:
        conns = [writer.add_connection(td.topic, td.msgtype, typestore=store) for td in topics]
        for stamp, i, payload in _ordered(topics):
            writer.write(conns[i], stamp, payload)


def _write_ros1(path: Path, rec: Recording, t0_ns: int, noise: OdomNoise | None, seed: int) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    topics = build_topics(rec, t0_ns, store, ros1=True, noise=noise, seed=seed)
    with Writer(path) as writer:
        conns = [writer.add_connection(td.topic, td.msgtype, typestore=store, callerid="/fieldkit")
                 for td in topics]
        for stamp, i, payload in _ordered(topics):
            writer.write(conns[i], stamp, payload)


def _write_mcap(path: Path, rec: Recording, t0_ns: int, noise: OdomNoise | None, seed: int) -> None:
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    topics = build_topics(rec, t0_ns, store, ros1=False, noise=noise, seed=seed)
    with path.open("xb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="fieldkit")
        schemas: dict[str, int] = {}
        channels = []
        for td in topics:
            if td.msgtype not in schemas:
                msgdef, _ = store.generate_msgdef(td.msgtype, ros_version=2)
                schemas[td.msgtype] = writer.register_schema(td.msgtype, "ros2msg", msgdef.encode())
            channels.append(writer.register_channel(td.topic, "cdr", schemas[td.msgtype]))
        writer.add_metadata("fieldkit", {"meta": _meta_json(rec, t0_ns)})
        sequence = [0] * len(topics)
        for stamp, i, payload in _ordered(topics):
            writer.add_message(channels[i], log_time=stamp, data=payload, publish_time=stamp, sequence=sequence[i])
            sequence[i] += 1
        writer.finish()


def _noise_of(odom_noise: bool | OdomNoise) -> OdomNoise | None:
    if isinstance(odom_noise, OdomNoise):
        return odom_noise
    if isinstance(odom_noise, bool):
        return OdomNoise() if odom_noise else None
    raise ConfigError(f"odom_noise must be True, False or an OdomNoise, got {type(odom_noise).__name__}")


def write_recording(rec: Recording, path: str | Path, format: str = "rosbag2-mcap",
                    odom_noise: bool | OdomNoise = True, seed: int = 0) -> Path:
    """Write ``rec`` as a ROS recording and return the path written.

    Args:
        rec: The recording (needs a ``state`` table; thrust, reference, imu,
            disturbance and controller are written when present).
        path: Output path. rosbag2 formats create a directory there (it must
            not exist or be empty); ``ros1`` writes a ``.bag`` and ``mcap`` a
            ``.mcap`` file (the suffix is added when missing; the file must not
            exist).
        format: One of :data:`FORMATS`.
        odom_noise: ``True`` for the default :class:`OdomNoise`, ``False`` for
            exact odometry, or custom levels.
        seed: Seed of the odometry noise.

    Raises:
        ConfigError: Unknown format or unusable output path.
        RecordingError: The recording cannot be written (e.g. no state table).
    """
    if format not in FORMATS:
        raise ConfigError(f"unknown format {format!r}; choose one of: {', '.join(FORMATS)}")
    noise = _noise_of(odom_noise)
    target = output_path(path, format)
    t0_ns = int(rec.meta.get("t0_ns", 0) or 0) or layout.DEFAULT_T0_NS
    with staging_dir(target) as workdir:
        staged = workdir / target.name
        try:
            if format == "ros1":
                _write_ros1(staged, rec, t0_ns, noise, seed)
            elif format == "mcap":
                _write_mcap(staged, rec, t0_ns, noise, seed)
            else:
                _write_rosbag2(staged, rec, t0_ns, format.split("-", 1)[1], noise, seed)
            if staged.is_dir():
                fsops.fsync_tree(staged)  # the bytes on the disk before the rename publishes them
            else:
                fsops.fsync_file(staged)
            if target.is_dir():
                target.rmdir()  # empty (checked above): replaced by the bag directory
            staged.rename(target)
        except FieldkitError:
            raise
        except Exception as err:  # OSError and the rosbags / mcap writer errors (no common base class)
            raise RecordingError(f"writing {target} failed: {_one_line(err)}") from err
    return target


def _one_line(err: Any) -> str:
    return " ".join(str(err).split()) or type(err).__name__
