"""The cache of parsed message definitions (fieldkit.io.readers.defcache, issue 20).

A recording's definitions parse to the same field definitions every time, so ``fieldkit import`` keeps them
in ``<cache>/msgdefs/`` and a later import of the same types reads them instead of importing and running
rosbags' parser. These tests hold a cached entry to a fresh parse on real recordings (ROS1 and rosbag2 bags
made by ROS's own tools, and the bundled run), check that a second import in a new process really skips the
parser and writes the same files, and that a damaged, foreign or unwritable cache only costs the parse.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fieldkit.io.readers import defcache
from fieldkit.io.readers.raw import open_raw
from fieldkit.io.readers.typestores import _candidates, _OwnStore, _parse

ROOT = Path(__file__).resolve().parents[1]
REAL = Path(__file__).resolve().parent / "data" / "real"
RECORDINGS = [REAL / "robot_localization_jackal_test2.bag", REAL / "rosbag2_talker_mcap",
              REAL / "rosbag2_talker_sqlite3", ROOT / "recordings" / "paper_run"]


def _same(a, b) -> bool:
    """Equal values of equal types all the way down (an IntEnum equals its int, a list never equals a tuple)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _channels():
    for path in RECORDINGS:
        for ch in open_raw(path).channels:
            if ch.msgdef.strip() and ch.msgdef_format in ("msg", "idl"):
                yield ch


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FIELDKIT_CACHE_DIR", str(tmp_path / "cache"))
    _candidates.cache_clear()
    yield tmp_path / "cache" / "msgdefs"
    _candidates.cache_clear()


def test_a_cached_entry_is_the_parse_exactly(cache):
    import shutil

    channels = list({(c.msgtype, c.msgdef, c.msgdef_format): c for c in _channels()}.values())  # each text once
    # opening a recording caches its definitions: start from an empty cache
    shutil.rmtree(cache)
    seen = 0
    for ch in channels:
        parsed = _OwnStore(_parse(ch.msgtype, ch.msgdef, ch.msgdef_format)).fielddefs
        assert defcache.load_fielddefs(ch.msgtype, ch.msgdef, ch.msgdef_format) is None  # nothing cached yet
        assert defcache.save_fielddefs(ch.msgtype, ch.msgdef, ch.msgdef_format, parsed)
        got = defcache.load_fielddefs(ch.msgtype, ch.msgdef, ch.msgdef_format)
        assert got is not None and _same(got, parsed), ch.msgtype
        assert defcache.load_fielddefs(ch.msgtype, ch.msgdef + "\nint8 extra", ch.msgdef_format) is None
        seen += 1
    assert seen >= 8 and len(list(cache.iterdir())) >= 6  # the real bags' types: Odometry, Imu, tf, String, Log...


def test_a_store_from_the_cache_decodes_message_by_message_as_a_parsed_one(cache):
    rt = open_raw(REAL / "rosbag2_talker_mcap").read(["/rosout"])["/rosout"]  # rcl_interfaces/Log: strings
    ch = rt.channel
    (fresh, label), *_ = _candidates(ch.encoding, ch.msgtype, ch.msgdef, ch.msgdef_format)  # parses and caches
    _candidates.cache_clear()
    (cached, label2), *_ = _candidates(ch.encoding, ch.msgtype, ch.msgdef, ch.msgdef_format)
    assert label == label2 == "recording" and cached._empty is None  # from the file, not parsed
    assert len(rt.payloads) >= 3
    for payload in rt.payloads:
        want = fresh.deserialize_cdr(bytes(payload), ch.msgtype)
        assert repr(cached.deserialize_cdr(bytes(payload), ch.msgtype)) == repr(want)  # registered on demand
    assert cached._empty is not None


def _import(cache_dir: Path, src: Path, out: Path) -> set[str]:
    env = {**os.environ, "CI": "1", "FIELDKIT_CACHE_DIR": str(cache_dir)}
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "fieldkit", "import", str(src), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return {line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}


@pytest.mark.parametrize("src", [ROOT / "recordings" / "paper_run", REAL / "robot_localization_jackal_test2.bag"])
def test_a_second_import_skips_the_parser_and_writes_the_same_files(tmp_path, src):
    first = _import(tmp_path / "cache", src, tmp_path / "a")
    assert "rosbags.typesys" in first and any((tmp_path / "cache" / "msgdefs").iterdir())
    second = _import(tmp_path / "cache", src, tmp_path / "b")
    assert "rosbags.typesys" not in second and "rosbags.typesys.msg" not in second
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir()) and "audit.json" in names
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_a_damaged_or_foreign_entry_is_a_miss_and_is_written_again(cache):
    ch = next(c for c in _channels() if c.msgtype == "nav_msgs/msg/Odometry")
    _candidates(ch.encoding, ch.msgtype, ch.msgdef, ch.msgdef_format)
    (entry,) = [p for p in cache.iterdir() if p.name.startswith("nav_msgs.msg.Odometry-")]
    good = json.loads(entry.read_text())
    bad = [b"", b"{not json", json.dumps({**good, "parser": [0]}).encode(),  # another rosbags
           json.dumps({**good, "msgdef": good["msgdef"] + "x"}).encode(),  # another text under the same name
           json.dumps({**good, "format": 0}).encode(), json.dumps({**good, "fielddefs": {"d": {}}}).encode(),
           json.dumps({**good, "fielddefs": {"d": {ch.msgtype: {"n": 99}}}}).encode(), b"\xff\xfe"]
    for text in bad:
        entry.write_bytes(text)
        assert defcache.load_fielddefs(ch.msgtype, ch.msgdef, ch.msgdef_format) is None, text[:40]
        _candidates.cache_clear()
        (store, label), *_ = _candidates(ch.encoding, ch.msgtype, ch.msgdef, ch.msgdef_format)
        assert label == "recording" and "nav_msgs/msg/Odometry" in store.fielddefs
        assert json.loads(entry.read_text()) == good  # parsed again and stored again


def test_an_unwritable_cache_costs_only_the_parse(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the cache folder would be")
    monkeypatch.setenv("FIELDKIT_CACHE_DIR", str(blocker))
    ch = next(iter(_channels()))
    assert not defcache.save_fielddefs(ch.msgtype, ch.msgdef, ch.msgdef_format, {"x": ([], [])})
    _candidates.cache_clear()
    try:
        (store, label), *_ = _candidates(ch.encoding, ch.msgtype, ch.msgdef, ch.msgdef_format)
    finally:
        _candidates.cache_clear()
    assert label == "recording" and ch.msgtype in store.fielddefs
    assert blocker.read_text() == "a file where the cache folder would be"
