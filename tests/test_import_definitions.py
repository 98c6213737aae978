"""A recording's own message definitions are parsed at open, registered with rosbags only when decoded one by one.

:class:`fieldkit.io.readers.typestores._OwnStore` gives the bulk decoder the parsed field definitions
without rosbags' code generation. Checked on the real recordings in the repository (third-party ROS1 and
rosbag2 files, the bundled runs) against what registering the definitions gives: the same candidate
stores, labels and field definitions, the same columns from the bulk decoder and from rosbags' message by
message decode, and no registration for a bulk-decoded topic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldkit.io.decode.topic import _own_bulk, decode_generic, decode_topic
from fieldkit.io.readers import typestores
from fieldkit.io.readers.raw import open_raw
from fieldkit.io.readers.typestores import candidate_stores, definition_findings

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / "tests" / "data" / "real"
RECORDINGS = [REAL / "robot_localization_jackal_test2.bag", REAL / "rosbag2_talker_mcap",
              REAL / "rosbag2_talker_sqlite3", ROOT / "recordings" / "excitation_run.mcap",
              ROOT / "recordings" / "paper_run"]


def _registered(encoding: str, msgtype: str, msgdef: str, fmt: str) -> tuple[dict | None, str | None]:
    """The reference: rosbags' empty store with the parsed definitions registered (fielddefs, label)."""
    from rosbags.typesys import Stores, get_typestore

    if not msgdef.strip() or fmt not in ("msg", "idl"):
        return None, None
    try:
        typs = typestores._parse(msgtype, msgdef, fmt)
    except Exception:
        return None, None
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(typs)
    except Exception:
        return None, None
    if not typestores._complete(store, msgtype):
        return None, None
    return dict(store.fielddefs), "recording"


@pytest.fixture(autouse=True)
def _fresh_cache():
    typestores._candidates.cache_clear()
    yield
    typestores._candidates.cache_clear()


@pytest.mark.parametrize("path", RECORDINGS, ids=lambda p: p.name)
def test_own_definitions_give_the_stores_registration_gives(path):
    src = open_raw(path)
    assert src.channels
    for ch in src.channels:
        want_defs, want_label = _registered(ch.encoding, ch.msgtype, ch.msgdef, ch.msgdef_format)
        stores = candidate_stores(ch)
        if want_label is None:
            assert not stores or stores[0][1] != "recording", ch.topic
            continue
        store, label = stores[0]
        assert label == want_label and store.fielddefs == want_defs, ch.topic
        assert store._store is None  # nothing registered yet: opening parsed the text only


@pytest.mark.parametrize("path", RECORDINGS, ids=lambda p: p.name)
def test_bulk_decoding_registers_nothing_and_matches_rosbags_message_by_message(path):
    src = open_raw(path)
    raw = {t: r for t, r in src.read([ch.topic for ch in src.channels]).items()
           if len(r.payloads) and r.channel.encoding in ("cdr", "ros1")}
    bulk, fast = {}, 0
    for topic, r in raw.items():  # every topic decoded as the import does, before any message-by-message decode
        stores = candidate_stores(r.channel)
        own = stores[0][0] if stores and stores[0][1] == "recording" else None
        if _own_bulk(r) is not None:  # the clean fast path: one bulk decode with the recording's definitions
            assert own is not None and own._store is None, topic  # it read the parsed field definitions only
            fast += 1
        bulk[topic] = decode_topic(r)
    for topic, r in raw.items():
        generic = decode_generic(r)  # rosbags' deserializer: registers the definitions now
        stores = candidate_stores(r.channel)
        if stores[0][1] == "recording":
            assert stores[0][0].types[r.channel.msgtype].__msgtype__ == r.channel.msgtype
        assert bulk[topic].keys() == generic.keys(), topic
        for name, col in generic.items():
            np.testing.assert_array_equal(bulk[topic][name], col, err_msg=f"{topic} {name}")
            assert bulk[topic][name].dtype == col.dtype, f"{topic} {name}"
    assert len(raw) >= 2 and (fast >= 2 or path.name.startswith("rosbag2_talker"))


TIME_OTHER = ("std_msgs/Header header\nfloat64 data\n" + "=" * 80 + "\nMSG: std_msgs/Header\n"
              "builtin_interfaces/Time stamp\nstring frame_id\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\n"
              "int64 seconds\n")
TIME_SAME = TIME_OTHER.replace("int64 seconds\n", "int32 sec\nuint32 nanosec\n")
INCOMPLETE = "std_msgs/Header header\nfloat64 data\n"


@pytest.mark.parametrize(("msgdef", "label", "kinds"), [
    (TIME_OTHER, "recording + ROS 2 Humble", ["definition_fallback"]),
    (TIME_SAME, "recording", []),
    (INCOMPLETE, "recording + ROS 2 Humble", ["definition_fallback"]),
    ("not a ( definition", None, ["missing_definition"]),
    ("", None, ["missing_definition"])], ids=["time-differs", "time-same", "incomplete", "garbage", "none"])
def test_definitions_that_registration_refuses_are_refused_the_same_way(msgdef, label, kinds):
    """rosbags' empty store holds Time and Duration: a recording that redefines Time differently is not its own."""
    from fieldkit.io.readers.source import Channel

    ch = Channel(topic="/t", msgtype="acme_msgs/msg/Stamped", encoding="cdr", msgdef=msgdef, msgdef_format="msg",
                 count=0)
    assert _registered("cdr", ch.msgtype, msgdef, "msg")[1] == ("recording" if label == "recording" else None)
    stores = candidate_stores(ch)
    assert (stores[0][1] if stores else None) == label
    assert [f.kind for f in definition_findings((ch,))] == kinds
