"""Message type definitions for decoding: rosbags typestores per channel.

A channel's type is resolved from the definition the recording carries
(``Channel.msgdef``) and, when that is missing, incomplete or wrong, from
rosbags' bundled definitions (ROS1 Noetic for ``ros1`` payloads, ROS 2 Humble
for ``cdr``). :func:`candidate_stores` lists the usable typestores, best
first; the decoder keeps the first one that deserializes the topic's
messages. Typestores are cached per (encoding, type, definition): building one
generates Python code, which is too slow to repeat per call; a recording's own
definitions are registered only when a message-by-message decode needs them
(:class:`_OwnStore`), and a complete one is parsed once per machine: its field
definitions are cached on disk by their text (:mod:`fieldkit.io.readers.defcache`).
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Any

from fieldkit.errors import RecordingError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

    from fieldkit.io.readers.source import Channel
    from fieldkit.recording.findings import Finding

__all__ = ["DecodeError", "candidate_stores", "definition_findings", "default_store"]


class DecodeError(RecordingError):
    """A topic's messages cannot be decoded (unknown type, missing or wrong definition, damaged payload)."""


def default_store(encoding: str) -> Typestore:
    """rosbags' bundled typestore for ``encoding`` ("ros1" -> Noetic, else Humble)."""
    return _default_store(encoding)


@lru_cache(maxsize=4)
def _default_store(encoding: str) -> Typestore:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if encoding == "ros1" else Stores.ROS2_HUMBLE)


class _BundledStore:
    """rosbags' bundled typestore, imported on first use.

    Importing it (every ROS distribution's module up to Humble) costs more than
    decoding a small recording; a channel whose own definition is complete only
    needs it when its messages turn out not to match that definition.
    """

    def __init__(self, encoding: str) -> None:
        self._encoding = encoding

    def __getattr__(self, name: str) -> Any:
        return getattr(_default_store(self._encoding), name)


class _OwnStore:
    """A typestore of the recording's own definitions, registered with rosbags on first use.

    ``fielddefs`` is what ``Typestore.register`` would store for the parsed definitions in rosbags' empty
    store (which holds ``builtin_interfaces`` Time and Duration): its two types, then each parsed type
    that is not one of them. A parsed Time or Duration that differs from rosbags' is refused here, as
    ``register`` refuses it. So checking that a definition is complete, and the bulk decoder, which reads
    only field definitions, need no registration; registering (rosbags generates, compiles and runs a
    Python module and a dataclass per type) happens when a message-by-message decode first asks for
    anything else (``deserialize_cdr``, ``types``...). Topics that are not imported, or are bulk-decoded,
    cost the parse only; a definition parsed by an earlier import not even that: its ``fielddefs`` come from
    :mod:`fieldkit.io.readers.defcache`, and the text is parsed only if the store is ever registered.
    """

    def __init__(self, typs: dict | None, fielddefs: dict | None = None, source: tuple[str, str, str] = ("", "", "")
                 ) -> None:
        """From the parsed ``typs``; or from ``fielddefs`` a parse gave before (the definition cache), with the
        ``(msgtype, msgdef, fmt)`` to parse again if the store is ever registered."""
        self._typs, self._source = typs, source
        self._empty: Typestore | None = None
        self._store: Typestore | None = None
        if fielddefs is not None:
            self.fielddefs = fielddefs
        else:
            assert typs is not None
            self._load(typs)

    def _load(self, typs: dict) -> None:
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.EMPTY)
        for name, (_consts, fields) in typs.items():
            if have := store.fielddefs.get(name):
                if [(f[0].lower(), f[1]) for f in have[1]] != [(f[0].lower(), f[1]) for f in fields]:
                    raise DecodeError(f"type {name!r} is already present with a different definition")
        self.fielddefs = {**store.fielddefs,
                          **{name: tuple(defs[:2]) for name, defs in typs.items() if name not in store.fielddefs}}
        self._typs, self._empty = typs, store

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._registered(), name)

    def _registered(self) -> Typestore:
        if self._store is None:
            if self._empty is None:  # made from the definition cache: parse the text now
                self._load(_parse(*self._source))
            assert self._empty is not None and self._typs is not None
            try:
                self._empty.register(self._typs)
            except Exception as err:  # rosbags raises several error types; the parse already accepted the text
                raise DecodeError(f"the recording's definitions cannot be registered with rosbags: {err}") from None
            self._store = self._empty
        return self._store


def _parse(msgtype: str, msgdef: str, fmt: str) -> dict:
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if fmt == "idl":
        sep = "=" * 80 + "\n"
        if msgdef.startswith(f"{sep}IDL: "):
            typs: dict = {}
            for part in msgdef.split(sep)[1:]:
                _hdr, idl = part.split("\n", 1)
                typs.update(get_types_from_idl(idl))
            return typs
        return get_types_from_idl(msgdef)
    return get_types_from_msg(msgdef, msgtype)


def _complete(store: Typestore, msgtype: str) -> bool:
    from rosbags.interfaces import Nodetype

    todo, seen = [msgtype], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        if name not in store.fielddefs:
            return False
        for _fname, desc in store.fielddefs[name][1]:
            if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                desc = desc[1][0]
            if desc[0] == Nodetype.NAME:
                todo.append(desc[1])
    return True


@lru_cache(maxsize=256)
def _candidates(encoding: str, msgtype: str, msgdef: str, fmt: str) -> tuple[tuple[Typestore, str], ...]:
    from fieldkit.io.readers import defcache

    out: list[tuple[Typestore, str]] = []
    bundled = "ROS1 Noetic" if encoding == "ros1" else "ROS 2 Humble"
    cached = defcache.load_fielddefs(msgtype, msgdef, fmt) if msgdef.strip() and fmt in ("msg", "idl") else None
    if cached is not None:  # a complete definition parsed before: no parser needed
        out.append((_OwnStore(None, cached, (msgtype, msgdef, fmt)), "recording"))  # type: ignore[arg-type]
    elif msgdef.strip() and fmt in ("msg", "idl"):
        try:
            typs = _parse(msgtype, msgdef, fmt)
        except Exception:  # rosbags raises several error types for bad text
            typs = None
        if typs:
            try:
                own = _OwnStore(typs)
                if _complete(own, msgtype):  # type: ignore[arg-type]
                    out.append((own, "recording"))  # type: ignore[arg-type]
                    defcache.save_fielddefs(msgtype, msgdef, fmt, own.fielddefs)
            except Exception:
                pass
            if not out:
                from rosbags.typesys import Stores, get_typestore

                mixed = get_typestore(Stores.ROS1_NOETIC if encoding == "ros1" else Stores.ROS2_HUMBLE)
                extra = {k: v for k, v in typs.items() if k not in mixed.fielddefs}
                try:
                    mixed.register(extra)
                    if extra and _complete(mixed, msgtype):
                        out.append((mixed, f"recording + {bundled}"))
                except Exception:
                    pass
    if out and out[0][1] == "recording":  # the bundle is only a fallback: load it if it is ever needed
        out.append((_BundledStore(encoding), bundled))  # type: ignore[arg-type]
        return tuple(out)
    base = _default_store(encoding)
    if msgtype in base.fielddefs:
        out.append((base, bundled))
    return tuple(out)


def candidate_stores(channel: Channel) -> tuple[tuple[Typestore, str], ...]:
    """Typestores that define ``channel.msgtype``, best first, each with a label saying where it came from."""
    if channel.encoding not in ("cdr", "ros1"):
        return ()
    return _candidates(channel.encoding, channel.msgtype, channel.msgdef, channel.msgdef_format)


def definition_findings(channels: tuple[Channel, ...]) -> list[Finding]:
    """Findings for channels whose type cannot be resolved (``missing_definition``) or only from rosbags' bundle."""
    from fieldkit.recording.findings import Finding

    out = []
    for ch in channels:
        if ch.encoding == "json":
            continue
        if ch.encoding not in ("cdr", "ros1"):
            out.append(Finding("warning", "unsupported_encoding", ch.topic,
                               f"{ch.msgtype}: message encoding {ch.encoding!r} cannot be decoded "
                               "(fieldkit decodes cdr, ros1 and json)"))
            continue
        stores = candidate_stores(ch)
        if not stores:
            why = "the recording carries no definition" if not ch.msgdef.strip() else "its definition cannot be parsed"
            out.append(Finding("warning", "missing_definition", ch.topic,
                               f"{ch.msgtype}: {why} and rosbags does not bundle this type; "
                               "the topic's messages cannot be decoded"))
        elif ch.msgdef.strip() and stores[0][1] != "recording":
            out.append(Finding("info", "definition_fallback", ch.topic,
                               f"{ch.msgtype}: the recording's definition is incomplete or unparseable; "
                               f"using {stores[0][1]}"))
    return out
