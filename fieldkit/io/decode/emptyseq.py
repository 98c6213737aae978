"""Message types whose sequences cannot be bounded by the message size.

A ROS1 message with no fields serializes to no bytes, so a sequence of them is a bare
four-byte length: 2**32 - 1 elements fit in any payload, and a deserializer would loop
over them for hours. :func:`empty_sequence` finds such a field so the decoder can refuse
the type up front.
"""

from __future__ import annotations

from typing import Any

__all__ = ["empty_sequence"]

_PLACEHOLDER = "structure_needs_at_least_one_member"


def _zero_size(store: Any, msgtype: str, seen: frozenset[str] = frozenset()) -> bool:
    """Whether a ROS1 ``msgtype`` message serializes to no bytes at all (an empty message, say)."""
    from rosbags.interfaces import Nodetype

    if msgtype in seen or msgtype not in store.fielddefs:
        return False
    for name, desc in store.fielddefs[msgtype][1]:
        node = desc[0]
        if name == _PLACEHOLDER:  # rosbags' stand-in member of an empty message: no bytes in ROS1
            continue
        if node == Nodetype.NAME and _zero_size(store, desc[1], seen | {msgtype}):
            continue
        if node == Nodetype.ARRAY and (desc[1][1] == 0 or desc[1][0][0] == Nodetype.NAME
                                       and _zero_size(store, desc[1][0][1], seen | {msgtype})):
            continue
        return False
    return True


def empty_sequence(store: Any, msgtype: str, seen: frozenset[str] = frozenset()) -> str:
    """The field path of a sequence of zero-size messages in ``msgtype`` ("" if none).

    Its length field is the only bound on the loop that deserializes it: 2**32 - 1 empty
    elements fit in four bytes, and would keep a reader busy for hours.
    """
    from rosbags.interfaces import Nodetype

    if msgtype in seen or msgtype not in store.fielddefs:
        return ""
    for name, desc in store.fielddefs[msgtype][1]:
        node = desc[0]
        if node == Nodetype.NAME:
            sub = empty_sequence(store, desc[1], seen | {msgtype})
            if sub:
                return f"{name}.{sub}"
        elif node in (Nodetype.SEQUENCE, Nodetype.ARRAY) and desc[1][0][0] == Nodetype.NAME:
            elem = desc[1][0][1]
            if node == Nodetype.SEQUENCE and _zero_size(store, elem, seen | {msgtype}):
                return f"{name}[]"
            sub = empty_sequence(store, elem, seen | {msgtype})
            if sub:
                return f"{name}[].{sub}"
    return ""
