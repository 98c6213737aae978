"""Fuzz the recording readers, the import and the mapping files with mutated real and generated inputs.

Every case takes one seed input (a small generated recording in each of the four formats — ROS1
``.bag`` plain/bz2/lz4, rosbag2 MCAP, rosbag2 sqlite3, bare MCAP zstd/lz4/plain/without summary —
the real third-party fixtures of ``tests/data/real`` and, with ``--full``, the bundled
``recordings/``), damages it (bit flips, truncation, duplicated and deleted ranges, bogus lengths,
zero padding, schema / metadata / sqlite cell garbage, hostile topic and frame names, a mapping
file with wrong types) and runs what ``fieldkit inspect`` and ``fieldkit import`` run, in a worker
process. The property checked for every case:

* only a :class:`fieldkit.errors.FieldkitError` with a non-empty one-line message escapes;
* the case finishes within ``--timeout`` seconds of CPU time, and within :data:`WALL_FACTOR` times that
  of wall-clock time (a worker that does not answer is killed): a case that spins is caught by its CPU
  time however loaded the machine, one that blocks (a FIFO) by the wall clock;
* the worker's address space is capped (``RLIMIT_AS``), and its peak RSS is reported: ``VmHWM`` of a
  worker started with ``spawn``. A forked worker's RSS counts the pages it shares with its parent, and
  ``ru_maxrss`` keeps the RSS a process had before its exec: both counted the test process's memory (a
  gigabyte and more after it has run a demo), not what the cases use.

A few fixed cases run first in every budget: a FIFO and ``/dev/zero`` given as a bag and as a
mapping file, and decompression bombs (zstd, lz4, bz2 chunks that inflate far beyond the size
they declare).

Usage::

    python scripts/fuzz_readers.py --cases 100000 --workers 2
    python scripts/fuzz_readers.py --replay 1234          # rerun one case in-process, with its traceback

It prints the cases run, failures by class (exception type and where it was raised), the slowest
case and the peak memory. The seed makes every case reproducible.
"""

from __future__ import annotations

import argparse
import io
import multiprocessing
import os
import random
import resource
import shutil
import signal
import sqlite3
import struct
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # fieldkit, and the small bag writers of the test suite

#: extra address space a worker may take beyond what it holds after importing fieldkit
MEMORY_CAP = 1 << 30
HOSTILE_NAMES = ("/\x1b[2J\x1b[31mred", "/a\n  [error] forged finding", "/" + "x" * 3000, "/ünï/çødé/日本",
                 "/../../etc/passwd", "/\x00nul", "/tab\there", "/%s%n{0}", "", "/" + "/" * 50)


# -- seed inputs -----------------------------------------------------------------------------------------------

def _streams(store, topic: str = "/vessel/odom", frame: str = "map", n: int = 40) -> list:
    from bags import float32_array, odom_stream

    t0, dt = 10**18, 10**8
    thrust = ("/thrusters", "std_msgs/msg/Float32MultiArray",
              [(t0 + i * dt + 3, float32_array(store, [0.1 * i, 1.0, -1.0, 0.5])) for i in range(n)])
    return [odom_stream(store, topic, n=n, t0=t0, dt=dt, frames=(frame,)), thrust]


def build_seeds(out: Path, full: bool = False) -> list[Path]:
    """Write the generated seed recordings into ``out``; return them with the real fixtures."""
    from bags import write_mcap, write_ros1, write_rosbag2

    from fieldkit.io.readers.typestores import default_store

    out.mkdir(parents=True, exist_ok=True)
    ros1, cdr = default_store("ros1"), default_store("cdr")
    seeds = [
        write_ros1(out / "plain.bag", _streams(ros1), chunk_threshold=2048),
        write_ros1(out / "bz2.bag", _streams(ros1), compression="bz2", chunk_threshold=2048),
        write_ros1(out / "lz4.bag", _streams(ros1), compression="lz4", chunk_threshold=2048),
        write_rosbag2(out / "r2mcap", _streams(cdr)),
        write_rosbag2(out / "r2sqlite", _streams(cdr), storage="sqlite3"),
        write_mcap(out / "zstd.mcap", _streams(cdr), compression="zstd", chunk_size=2048),
        write_mcap(out / "lz4.mcap", _streams(cdr), compression="lz4", chunk_size=2048),
        write_mcap(out / "plain.mcap", _streams(cdr), compression="", chunk_size=2048),
        write_mcap(out / "nosummary.mcap", _streams(cdr), compression="zstd", summary=False),
        write_mcap(out / "ros1prof.mcap", _streams(ros1), profile="ros1", compression=""),
    ]
    for i, name in enumerate(HOSTILE_NAMES[:4]):
        seeds.append(write_ros1(out / f"hostile{i}.bag", _streams(ros1, topic=name, frame=name[::-1], n=8)))
        seeds.append(write_mcap(out / f"hostile{i}.mcap", _streams(cdr, topic=name, frame=name, n=8)))
    real = ROOT / "tests" / "data" / "real"
    seeds += [real / "rosbag2_talker_mcap", real / "rosbag2_talker_sqlite3", real / "robot_localization_jackal_test2.bag"]
    if full:
        seeds += sorted((ROOT / "recordings").glob("*.mcap")) + [ROOT / "recordings" / "paper_run"]
    return seeds


# -- hand-built containers for the bombs -------------------------------------------------------------------------

def _mcap_record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _mcap_str(s: str) -> bytes:
    return struct.pack("<I", len(s)) + s.encode()


def mcap_bomb(path: Path, compression: str, inflated: int, declared: int | None = None) -> Path:
    """A bare MCAP whose one chunk holds ``inflated`` bytes of zeros but declares ``declared`` (default: 1 KiB)."""
    zeros = _compress(compression, inflated)
    schema = _mcap_record(0x03, struct.pack("<H", 1) + _mcap_str("std_msgs/msg/String") + _mcap_str("ros2msg")
                          + struct.pack("<I", 13) + b"string data\n\n")
    channel = _mcap_record(0x04, struct.pack("<HH", 1, 1) + _mcap_str("/chatter") + _mcap_str("cdr")
                           + struct.pack("<I", 0))
    size = 1024 if declared is None else declared
    chunk = _mcap_record(0x06, struct.pack("<QQQI", 0, 10**9, size, 0) + _mcap_str(compression)
                         + struct.pack("<Q", len(zeros)) + zeros)
    header = _mcap_record(0x01, _mcap_str("ros2") + _mcap_str("fuzz"))
    footer = _mcap_record(0x02, struct.pack("<QQI", 0, 0, 0))
    magic = b"\x89MCAP0\r\n"
    path.write_bytes(magic + header + schema + channel + chunk + _mcap_record(0x0F, struct.pack("<I", 0)) + footer
                     + magic)
    return path


def json_mcap(path: Path, payload: bytes, n: int = 5) -> Path:
    """A bare MCAP with one JSON channel whose ``n`` messages are ``payload``."""
    from mcap.writer import Writer

    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="fuzz")
        cid = w.register_channel("/json", "json", w.register_schema("S", "jsonschema", b"{}"))
        for i in range(n):
            w.add_message(cid, log_time=10**9 + i * 10**8, data=payload, publish_time=0)
        w.finish()
    return path


def empty_sequence_mcap(path: Path, count: int = 2**32 - 1) -> Path:
    """A ROS1-profile MCAP whose messages hold a sequence of ``count`` empty messages (four bytes each)."""
    from mcap.writer import Writer

    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="ros1", library="fuzz")
        sid = w.register_schema("pkg/L", "ros1msg", b"pkg/E[] items\n" + b"=" * 80 + b"\nMSG: pkg/E\n")
        cid = w.register_channel("/empties", "ros1", sid)
        for i in range(3):
            w.add_message(cid, log_time=10**9 + i * 10**8, data=struct.pack("<I", count), publish_time=0)
        w.finish()
    return path


def padded(path: Path, zeros: int) -> Path:
    """``path`` with ``zeros`` zero bytes appended (written in 1 MiB blocks)."""
    block = bytes(1 << 20)
    with path.open("ab") as fh:
        for i in range(0, zeros, len(block)):
            fh.write(block[:min(len(block), zeros - i)])
    return path


def _ros1_record(fields: dict[str, bytes], data: bytes) -> bytes:
    head = b"".join(struct.pack("<I", len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in fields.items())
    return struct.pack("<I", len(head)) + head + struct.pack("<I", len(data)) + data


def ros1_bomb(path: Path, compression: str, inflated: int, declared: int = 1024) -> Path:
    """An unindexed ROS1 bag whose one chunk inflates to ``inflated`` zeros but declares ``declared`` bytes."""
    header = _ros1_record({"op": b"\x03", "index_pos": struct.pack("<Q", 0), "conn_count": struct.pack("<I", 0),
                           "chunk_count": struct.pack("<I", 1)}, b" " * 4000)
    chunk = _ros1_record({"op": b"\x05", "compression": compression.encode(), "size": struct.pack("<I", declared)},
                         _compress(compression, inflated))
    path.write_bytes(b"#ROSBAG V2.0\n" + header + chunk)
    return path


def _compress(kind: str, n: int) -> bytes:
    """``n`` zero bytes compressed with ``kind`` (streamed, so the zeros are never all in memory)."""
    block = bytes(1 << 20)
    if kind == "zstd":
        import zstandard

        c = zstandard.ZstdCompressor(level=1).compressobj()
    elif kind == "lz4":
        import lz4.frame

        c = lz4.frame.LZ4FrameCompressor()
        parts = [c.begin()]
        for i in range(0, n, len(block)):
            parts.append(c.compress(block[:min(len(block), n - i)]))
        return b"".join(parts + [c.flush()])
    else:
        import bz2

        c = bz2.BZ2Compressor(1)
    parts = [c.compress(block[:min(len(block), n - i)]) for i in range(0, n, len(block))]
    return b"".join(parts + [c.flush()])


# -- mutations ---------------------------------------------------------------------------------------------------

def _files(p: Path) -> list[Path]:
    return [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())


_WORDS = [b"nav_msgs", b"float64", b"ros2msg", b"ros1msg", b"cdr", b"ros1", b"zstd", b"lz4", b"bz2", b"topic=",
          b"type=", b"md5sum=", b"message_definition=", b"Header", b"string", b"op=", b"size=", b"conn=", b"time=",
          b"/vessel/odom", b"/thrusters", b"[]", b"uint8"]
_GARBAGE = [b"", b"\xff" * 8, b"\x00" * 3, b"x" * 5000, b"float64[99999999999]", b"\x1b[2J", b"\n#", b"int8[-1]",
            b"Unknown/msg/Type", b"std_msgs/Header header\nstring[] a\n", b"=" * 7]
_LENGTHS = [0, 1, 2**31 - 1, 2**31, 2**32 - 1, 2**63, 2**64 - 1, 2**62, 4095, 10**12]


def mutate_bytes(rng: random.Random, data: bytearray) -> str:
    """Apply one random damage to ``data`` in place; return its name."""
    n = len(data)
    kind = rng.choice(["flip", "flip", "overwrite", "truncate", "duplicate", "delete", "length", "length",
                       "pad", "word", "zero"])
    if n == 0:
        kind = "pad"
    if kind == "flip":
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(n)] ^= 1 << rng.randrange(8)
    elif kind == "overwrite":
        at = rng.randrange(n)
        data[at:at + 16] = rng.randbytes(rng.randint(1, 16))
    elif kind == "truncate":
        del data[rng.randrange(n):]
    elif kind == "duplicate":
        a = rng.randrange(n)
        piece = data[a:a + rng.randint(1, 8192)]
        at = rng.randrange(n)
        data[at:at] = piece * rng.choice([1, 1, 2, 5])
    elif kind == "delete":
        a = rng.randrange(n)
        del data[a:a + rng.randint(1, 4096)]
    elif kind == "length":
        at = rng.randrange(max(1, n - 8))
        v = rng.choice(_LENGTHS + [rng.getrandbits(32), n, n - at])
        data[at:at + 8] = struct.pack("<Q", v % 2**64)[: rng.choice([4, 8])] if v < 2**64 else b""
    elif kind == "pad":
        data.extend(bytes(rng.choice([1, 100, 4096, 65536, 1 << 20])))
    elif kind == "zero":
        at = rng.randrange(n)
        data[at:at + rng.randint(1, 4096)] = bytes(min(n - at, 4096))
    else:
        word = rng.choice(_WORDS)
        at = data.find(word, rng.randrange(n))
        if at < 0:
            at = data.find(word)
        if at >= 0:
            data[at:at + len(word)] = rng.choice(_GARBAGE + [rng.randbytes(len(word))])
        else:
            data[rng.randrange(n):][:0] = rng.choice(_GARBAGE)
    return kind


_YAML_VALUES = ["[]", "{}", "null", "-1", "99999999999999999999999999999999", "'text'", "[1, [2]]", "1e308", ".nan",
                "true", "{a: 1}", '"\\x1b[2J"', "2.5"]


def mutate_metadata(rng: random.Random, path: Path) -> str:
    """Replace one scalar value of ``metadata.yaml`` with a value of another type."""
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    keyed = [i for i, line in enumerate(lines) if ":" in line and not line.rstrip().endswith(":")]
    if not keyed:
        return "metadata-none"
    i = rng.choice(keyed)
    key = lines[i].split(":", 1)[0]
    lines[i] = f"{key}: {rng.choice(_YAML_VALUES)}"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return "metadata"


_CELLS: list[object] = [None, b"\x00\xff", "text", -1, 2**63 - 1, 1.5e308, float("nan"), b"", "\x1b[2J\n", 3]


def mutate_sqlite(rng: random.Random, path: Path) -> str:
    """Give one cell of the ``messages`` or ``topics`` table a value of a wrong type (or duplicate a page range)."""
    if rng.random() < 0.25:
        data = bytearray(path.read_bytes())
        page = 4096
        pages = len(data) // page
        if pages >= 3:
            a, b = rng.randrange(1, pages), rng.randrange(1, pages)
            data[b * page:(b + 1) * page] = data[a * page:(a + 1) * page]
            path.write_bytes(bytes(data))
        return "sqlite-page"
    con = sqlite3.connect(path)
    try:
        table, cols = rng.choice([("messages", ["data", "timestamp", "topic_id"]),
                                  ("topics", ["name", "type", "serialization_format", "offered_qos_profiles", "id"])])
        col = rng.choice(cols)
        where = "" if rng.random() < 0.3 else f" WHERE rowid = {rng.randint(1, 30)}"
        con.execute(f"UPDATE {table} SET {col} = ?{where}", (rng.choice(_CELLS),))
        con.commit()
    except (sqlite3.Error, UnicodeDecodeError):  # a file an earlier mutation left unreadable to sqlite3 itself
        pass
    finally:
        con.close()
    return "sqlite-cell"


def mutate_dir(rng: random.Random, d: Path) -> str:
    files = _files(d)
    r = rng.random()
    meta = d / "metadata.yaml"
    if r < 0.25 and meta.exists():
        return mutate_metadata(rng, meta)
    storage = [f for f in files if f.suffix in (".db3", ".mcap")]
    if r < 0.3 and storage:  # a storage file that is a directory, or missing
        victim = rng.choice(storage)
        victim.unlink()
        if rng.random() < 0.5:
            victim.mkdir()
        return "storage-gone"
    victim = rng.choice(files)
    if victim.suffix == ".db3" and rng.random() < 0.6:
        return mutate_sqlite(rng, victim)
    data = bytearray(victim.read_bytes())
    kind = mutate_bytes(rng, data)
    victim.write_bytes(bytes(data))
    return kind


_MAPPING_VALUES = ['"x"', "1", "-1", "1" * 400, "nan", "inf", "-inf", "1e308", "[]", "[1,2,3,4]", "[1e308, 0, 0, 0]",
                   "[[0, 0], [nan, 1]]", "[[0, 1e308], [1, inf]]", "[[0, 0], [1, 1]]", "{}", "{ x = 1 }", "true",
                   '"/vessel/odom"', '"/thrusters"', "[\"a\", 1]", f"[{'1' * 400}, 0, 0, 0]"]
_MAPPING_KEYS = ["topic", "frame", "time", "fields", "channels", "scale", "offset", "pwm", "field", "position",
                 "velocity", "yaw_offset_deg", "unit", "velocity_frame"]


def mapping_text(rng: random.Random) -> str:
    """A mapping TOML with a few keys of random (often wrong) types."""
    lines = ['[odom]', 'topic = "/vessel/odom"']
    for _ in range(rng.randint(0, 2)):
        lines.append(f"{rng.choice(_MAPPING_KEYS)} = {rng.choice(_MAPPING_VALUES)}")
    lines += ['[thrust]', 'topic = "/thrusters"']
    for _ in range(rng.randint(1, 3)):
        key = rng.choice(["scale", "offset", "pwm", "channels", "fields", "field"])
        if key == "fields":
            value = rng.choice(['"data"', '"layout"', '"layout.dim"', "1", '"data.x"'])
            lines.append(f"fields = {{ array = {value} }}")
        else:
            lines.append(f"{key} = {rng.choice(_MAPPING_VALUES)}")
    return "\n".join(dict.fromkeys(lines)) + "\n"


# -- cases -------------------------------------------------------------------------------------------------------

@dataclass
class Outcome:
    case: int
    what: str
    status: str  # "ok" | "error" (a FieldkitError) | "fail"
    klass: str = ""
    detail: str = ""
    seconds: float = 0.0
    rss_mb: float = 0.0


def _run_targets(path: Path, mapping: Path | None) -> None:
    from fieldkit.io.audit import inspect_recording
    from fieldkit.io.importer import open_recording
    from fieldkit.io.mapping import load_mapping

    inspect_recording(path)
    rec = open_recording(path, load_mapping(mapping) if mapping else None)
    rec.to_pandas()


def special_cases(work: Path) -> list[tuple[str, Callable[[], tuple[Path, Path | None]]]]:
    """Fixed cases every budget starts with: FIFOs, /dev/zero, decompression bombs."""
    def fifo(name: str) -> Path:
        p = work / name
        os.mkfifo(p)
        return p

    def zero_link(name: str) -> Path:
        p = work / name
        p.symlink_to("/dev/zero")
        return p

    big = 1 << 31  # 2 GiB of zeros behind a few kB (zstd, lz4) or a few MB (bz2 is slower: 256 MiB)
    return [
        ("fifo.bag", lambda: (fifo("fifo.bag"), None)),
        ("devzero.mcap", lambda: (zero_link("zero.mcap"), None)),
        ("devzero.bag", lambda: (zero_link("zero.bag"), None)),
        ("fifo-mapping", lambda: (_seed_copy(work), fifo("mapping.toml"))),
        ("devzero-mapping", lambda: (_seed_copy(work), zero_link("mapping.toml"))),
        ("zstd-bomb", lambda: (mcap_bomb(work / "bomb.mcap", "zstd", big), None)),
        ("zstd-bomb-declared", lambda: (mcap_bomb(work / "bomb.mcap", "zstd", big, declared=big), None)),
        ("zstd-forged-size", lambda: (mcap_bomb(work / "bomb.mcap", "zstd", 4096, declared=2**62), None)),
        ("lz4-bomb", lambda: (mcap_bomb(work / "bomb.mcap", "lz4", big), None)),
        ("bz2-bomb", lambda: (ros1_bomb(work / "bomb.bag", "bz2", 1 << 28), None)),
        ("lz4-ros1-bomb", lambda: (ros1_bomb(work / "bomb.bag", "lz4", big), None)),
        ("json-deep", lambda: (json_mcap(work / "deep.mcap", b"[" * 100_000 + b"]" * 100_000), None)),
        ("json-400-digits", lambda: (json_mcap(work / "digits.mcap", b'{"x": ' + b"1" * 400 + b"}"), None)),
        ("empty-sequence", lambda: (empty_sequence_mcap(work / "empty.mcap"), None)),
        ("ros1-zero-padding", lambda: (padded(_seed_copy(work, _SEEDS[0]), 200 << 20), None)),
        ("mcap-zero-padding", lambda: (padded(_seed_copy(work, _SEEDS[5]), 200 << 20), None)),
    ]


_SEEDS: list[Path] = []


def _seed_copy(work: Path, seed: Path | None = None) -> Path:
    seed = seed or _SEEDS[0]
    dst = work / ("in" + (seed.suffix if seed.is_file() else ""))
    if seed.is_dir():
        shutil.copytree(seed, dst)
    else:
        shutil.copyfile(seed, dst)
    return dst


def make_case(i: int, seed: int, work: Path) -> tuple[str, Path, Path | None]:
    """Build case ``i`` in the empty folder ``work``: (description, recording path, mapping path or None)."""
    specials = special_cases(work)
    if i < len(specials):
        name, build = specials[i]
        path, mapping = build()
        return name, path, mapping
    rng = random.Random(seed * 1_000_003 + i)
    src = rng.choice(_SEEDS)
    path = _seed_copy(work, src)
    kinds = []
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        if path.is_dir():
            kinds.append(mutate_dir(rng, path))
        else:
            data = bytearray(path.read_bytes())
            kinds.append(mutate_bytes(rng, data))
            path.write_bytes(bytes(data))
    mapping = None
    if rng.random() < 0.15:
        mapping = work / "mapping.toml"
        mapping.write_text(mapping_text(rng), encoding="utf-8")
        kinds.append("mapping")
    return f"{src.name}:{'+'.join(kinds)}", path, mapping


def run_case(i: int, seed: int, base: Path) -> Outcome:
    """Build and run case ``i`` in-process; classify what escapes."""
    from fieldkit.errors import FieldkitError

    work = base / f"case{i}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    t0 = time.perf_counter()
    what = "?"
    try:
        what, path, mapping = make_case(i, seed, work)
        _run_targets(path, mapping)
        out = Outcome(i, what, "ok")
    except FieldkitError as err:
        msg = str(err)
        if not msg.strip() or "\n" in msg.strip():
            out = Outcome(i, what, "fail", f"{type(err).__name__} without a one-line message", repr(msg[:300]))
        else:
            out = Outcome(i, what, "error", type(err).__name__, msg[:300])
    except BaseException as err:  # everything else is a finding of the fuzzer
        if isinstance(err, KeyboardInterrupt):
            raise
        tb = traceback.extract_tb(err.__traceback__)
        where = next((f"{Path(f.filename).name}:{f.lineno}" for f in reversed(tb) if "fieldkit" in f.filename),
                     f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else "?")
        out = Outcome(i, what, "fail", f"{type(err).__name__} at {where}", str(err)[:300])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    out.seconds = time.perf_counter() - t0
    out.rss_mb = peak_rss_mb()
    return out


def peak_rss_mb() -> float:
    """This process's peak resident memory [MiB]: ``VmHWM`` of its own address space (``ru_maxrss`` would
    also hold the parent's pages the process had between its fork and its exec)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


# -- workers -----------------------------------------------------------------------------------------------------

#: A case may take this many times ``--timeout`` of wall-clock time (blocked, or on a loaded machine).
WALL_FACTOR = 10.0


def _cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` [s] (Linux ``/proc``; 0 where it cannot be read)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _worker(conn: Connection, seed: int, base: str, seeds: list[str], cap: int) -> None:
    import fieldkit.io.audit  # noqa: F401  (imported before the cap is set)
    import fieldkit.io.importer  # noqa: F401

    _SEEDS[:] = [Path(s) for s in seeds]
    with open("/proc/self/statm") as fh:
        vm = int(fh.read().split()[0]) * resource.getpagesize()
    resource.setrlimit(resource.RLIMIT_AS, (vm + cap, resource.RLIM_INFINITY))
    conn.send("ready")  # start-up (imports) is not charged to the first case's time limits
    while True:
        i = conn.recv()
        if i is None:
            return
        conn.send(run_case(i, seed, Path(base)))


@dataclass
class Pool:
    """Worker processes fed one case at a time; a worker that exceeds the time limit is killed and replaced."""

    n: int
    seed: int
    base: Path
    seeds: list[Path]
    cap: int
    workers: list[tuple[Any, Connection]] = field(default_factory=list)
    #: ``spawn``: a worker's memory is its own (see the module docstring); a test forks to plant a case
    start_method: str = "spawn"

    def spawn(self) -> tuple[Any, Connection]:
        ctx = multiprocessing.get_context(self.start_method)
        a, b = ctx.Pipe()
        p = ctx.Process(target=_worker, args=(b, self.seed, str(self.base), [str(s) for s in self.seeds], self.cap),
                    daemon=True)
        p.start()
        if not a.poll(120) or a.recv() != "ready":
            p.kill()
            raise RuntimeError("a fuzz worker did not start within 120 s")
        return p, a

    def run(self, cases: range, timeout: float, report: Callable[[Outcome], None]) -> None:
        """Feed ``cases`` to the workers; each long-lived worker runs many cases and is replaced only after a
        failure that kills it or a case over its CPU or wall-clock limit."""
        self.workers = [self.spawn() for _ in range(self.n)]
        todo = iter(cases)
        busy: dict[int, tuple[int, float, float]] = {}  # worker -> (case, wall clock, CPU time at its start)

        def feed(k: int) -> None:
            p, conn = self.workers[k]
            nxt = next(todo, None)
            if nxt is None:
                busy.pop(k, None)
            else:
                conn.send(nxt)
                busy[k] = (nxt, time.monotonic(), _cpu_s(p.pid or 0))

        def replace(k: int) -> None:
            self.workers[k][0].join()
            self.workers[k] = self.spawn()

        for k in range(len(self.workers)):
            feed(k)
        last_check = time.monotonic()
        while busy:
            # block until some worker answers (one wait over all pipes), waking now and then for the limits
            ready = set(wait([self.workers[k][1] for k in busy], timeout=0.05))
            for k in list(busy):
                p, conn = self.workers[k]
                if conn in ready:
                    i, started, _ = busy[k]
                    try:
                        report(conn.recv())
                    except EOFError:  # the worker died (killed by the kernel, a crash in C)
                        p.join()
                        report(Outcome(i, "?", "fail", f"worker died (exit {p.exitcode})", "",
                                       time.monotonic() - started))
                        replace(k)
                    feed(k)
            now = time.monotonic()
            if now - last_check < 0.05:
                continue
            last_check = now
            for k in list(busy):
                p, conn = self.workers[k]
                i, started, cpu0 = busy[k]
                if conn.poll(0):
                    continue  # answered meanwhile: read at the next wait
                if (p.is_alive() and _cpu_s(p.pid or 0) - cpu0 <= timeout
                        and now - started <= WALL_FACTOR * timeout):
                    continue
                dead = p.is_alive()
                p.kill()
                p.join()
                klass = "timeout" if dead else f"worker died (exit {p.exitcode})"
                report(Outcome(i, "?", "fail", klass, f"> {timeout:.0f} s" if dead else "", now - started))
                replace(k)
                feed(k)
        for p, conn in self.workers:
            conn.send(None)
            p.join(5)


def cli_cases(n: int, seed: int, base: Path, timeout: float) -> list[Outcome]:
    """``n`` cases through the real CLI (``python -m fieldkit inspect`` and ``import``) in subprocesses.

    The property: exit 0, or exit 2 with one ``fieldkit: error:`` line on stderr and no traceback.
    """
    import subprocess

    out = []
    for i in range(n):
        work = base / f"cli{i}"
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir(parents=True)
        what, path, mapping = make_case(10**6 + i, seed, work)
        for cmd in (["inspect", str(path)],
                    ["import", str(path), "--out", str(work / "out")] + (["--mapping", str(mapping)] if mapping else [])):
            t0 = time.perf_counter()
            try:
                res = subprocess.run([sys.executable, "-m", "fieldkit", *cmd], capture_output=True, text=True,
                                     timeout=WALL_FACTOR * timeout, cwd=ROOT, errors="replace")
            except subprocess.TimeoutExpired:
                out.append(Outcome(i, f"cli {cmd[0]} {what}", "fail", "timeout", f"> {WALL_FACTOR * timeout:.0f} s",
                                   WALL_FACTOR * timeout))
                continue
            err_lines = [line for line in res.stderr.splitlines() if line.startswith("fieldkit: error:")]
            ok = res.returncode == 0 or (res.returncode == 2 and len(err_lines) == 1 and "Traceback" not in res.stderr)
            out.append(Outcome(i, f"cli {cmd[0]} {what}", "ok" if res.returncode == 0 else "error" if ok else "fail",
                               "" if ok else f"cli exit {res.returncode}", res.stderr.strip()[-300:],
                               time.perf_counter() - t0))
        shutil.rmtree(work, ignore_errors=True)
    return out


def fuzz(cases: int, seed: int = 0, workers: int = 2, timeout: float = 20.0, full: bool = False,
         cap: int = MEMORY_CAP, base: Path | None = None, quiet: bool = True, cli: int = 0, start: int = 0) -> dict:
    """Run cases ``start`` to ``cases - 1``; return counts, failures by class, the slowest case and the peak RSS."""
    own = base is None
    base = Path(tempfile.mkdtemp(prefix="fieldkit-fuzz-")) if base is None else base
    try:
        seeds = build_seeds(base / "seeds", full)
        stats: dict = {"cases": 0, "ok": 0, "errors": 0, "failures": {}, "slowest": (0.0, -1, ""), "peak_rss_mb": 0.0}

        def report(o: Outcome) -> None:
            stats["cases"] += 1
            stats["ok" if o.status == "ok" else "errors" if o.status == "error" else "fail"] = (
                stats.get("ok" if o.status == "ok" else "errors" if o.status == "error" else "fail", 0) + 1)
            if o.status == "fail":
                stats["failures"].setdefault(o.klass, []).append((o.case, o.what, o.detail))
                if not quiet:
                    print(f"case {o.case} ({o.what}): {o.klass}: {o.detail}", flush=True)
            if o.seconds > stats["slowest"][0]:
                stats["slowest"] = (o.seconds, o.case, o.what)
            stats["peak_rss_mb"] = max(stats["peak_rss_mb"], o.rss_mb)
            if not quiet and stats["cases"] % 1000 == 0:
                print(f"... {stats['cases']} cases, {sum(len(v) for v in stats['failures'].values())} failures",
                      flush=True)

        Pool(workers, seed, base / "work", seeds, cap).run(range(start, cases), timeout, report)
        if cli:
            _SEEDS[:] = seeds
            for o in cli_cases(cli, seed, base / "work", timeout):
                report(o)
        return stats
    finally:
        if own:
            shutil.rmtree(base, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start", type=int, default=0, help="first case (continue a budget that was stopped)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=20.0, help="CPU seconds per case (and 10x that of wall-clock time)")
    ap.add_argument("--full", action="store_true", help="also mutate the bundled recordings/ (slower cases)")
    ap.add_argument("--cli", type=int, default=10, help="cases also run through the CLI in subprocesses")
    ap.add_argument("--replay", type=int, default=None, help="run one case in this process and show its traceback")
    args = ap.parse_args(argv)
    if args.replay is not None:
        base = Path(tempfile.mkdtemp(prefix="fieldkit-fuzz-"))
        _SEEDS[:] = build_seeds(base / "seeds", args.full)
        work = base / "case"
        work.mkdir()
        what, path, mapping = make_case(args.replay, args.seed, work)
        print(f"case {args.replay}: {what} ({path})")
        _run_targets(path, mapping)
        print("ok (no error)")
        return 0
    t0 = time.perf_counter()
    s = fuzz(args.cases, args.seed, args.workers, args.timeout, args.full, quiet=False, cli=args.cli, start=args.start)
    out = io.StringIO()
    nfail = sum(len(v) for v in s["failures"].values())
    print(f"cases run: {s['cases']} (cases {args.start} to {args.cases - 1}, and {2 * args.cli} CLI runs: inspect and "
          f"import of {args.cli} cases) in {time.perf_counter() - t0:.0f} s (seed {args.seed}, {args.workers} workers)",
          file=out)
    print(f"clean: {s['ok']}, FieldkitError: {s['errors']}, failures: {nfail}", file=out)
    for klass, items in sorted(s["failures"].items(), key=lambda kv: -len(kv[1])):
        case, what, detail = items[0]
        print(f"  {len(items):6d}  {klass}  (e.g. case {case}, {what}: {detail[:120]})", file=out)
    sec, case, what = s["slowest"]
    print(f"slowest case: {sec:.2f} s (case {case}, {what})", file=out)
    print(f"peak memory (worker RSS): {s['peak_rss_mb']:.0f} MB", file=out)
    print(out.getvalue(), end="")
    return 1 if nfail else 0


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.exit(main())
