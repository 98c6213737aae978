"""``open_recording``: a ROS1 bag, rosbag2 directory or bare MCAP -> :class:`Recording`.

Pipeline: :func:`~fieldkit.io.readers.raw.open_raw` finds the bytes, the topic
mapping (given, guessed from message types, or both) says which topics feed
which role, only those topics are read and decoded
(:func:`~fieldkit.io.decode.decode_valid`: damaged messages are skipped
with a ``corrupt_message`` finding), :mod:`fieldkit.io.roles`
converts them to the internal frame, and :mod:`fieldkit.io.audit` checks
them. Damage and surprises become findings on the recording; only input that
cannot mean anything (not a recording, a mapped topic that does not exist, a
mapped field that is not there) raises.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io.audit import TopicStats, audit_counts, audit_topic
from fieldkit.io.guess import Assessment, guess_mapping, state_candidates
from fieldkit.io.imported import ImportedTables, finite_table, outer_join
from fieldkit.io.mapping import TopicMapping, load_mapping
from fieldkit.io.readers.source import shown
from fieldkit.io.roles import Signal, extract_signal
from fieldkit.io.state import assess_topic, build_state, settle_position
from fieldkit.recording.arrays import median
from fieldkit.recording.columns import STATE_COLUMNS
from fieldkit.recording.findings import Finding
from fieldkit.recording.table import Columns

if TYPE_CHECKING:
    from fieldkit.io.readers.raw import RawSource
    from fieldkit.recording.recording import Recording

__all__ = ["open_recording", "read_tables", "resolve_mapping"]

_CLOCK_MISMATCH_S = 1.0


def _as_mapping(mapping: TopicMapping | Mapping[str, Any] | str | Path | None) -> TopicMapping:
    if mapping is None:
        return TopicMapping()
    if isinstance(mapping, TopicMapping):
        return mapping
    if isinstance(mapping, (str, Path)):
        return load_mapping(mapping)
    return TopicMapping.from_dict(mapping)


def resolve_mapping(source: Any, mapping: TopicMapping | Mapping[str, Any] | str | Path | None = None,
                    guess: bool = True, assessed: Mapping[str, Assessment] | None = None) -> TopicMapping:
    """The mapping used for ``source`` (a RawSource): given roles, guesses for the rest, types filled in.

    ``assessed`` (topic -> what its data says) lets the guess rank state
    candidates by plausibility (see :func:`fieldkit.io.guess.guess_mapping`).
    """
    base = _as_mapping(mapping)
    types = {c.topic: c.msgtype for c in source.channels}
    missing = sorted({s.topic for s in base.roles.values() if s.topic not in types})
    if missing:
        have = ", ".join(shown(t) for t in sorted(types)) or "none"
        raise RecordingError(f"mapped topic(s) {', '.join(shown(t) for t in missing)} not in the recording "
                             f"(it has: {have})")
    resolved = guess_mapping(source.channels, base, assessed) if guess else base
    return resolved.with_types(types)


def _reconcile_clocks(signals: dict[str, Signal], log_times: Mapping[str, np.ndarray],
                      findings: list[Finding]) -> dict[str, Signal]:
    """Use log time everywhere when header-stamped and log-timed signals run on different clocks."""
    logged = [s for s in signals.values() if s.time_source == "log"]
    offsets = {s.topic: float(median(log_times[s.topic] - s.t_ns)) * 1e-9
               for s in signals.values() if s.time_source == "header" and len(s.t_ns)}
    far = {t: o for t, o in offsets.items() if abs(o) > _CLOCK_MISMATCH_S}
    if not logged or not far:
        return signals
    worst = max(far, key=lambda t: abs(far[t]))
    findings.append(Finding("warning", "clock-mismatch", worst,
                            f"header stamps differ from log time by {far[worst]:+.3f} s while "
                            f"{', '.join(sorted({s.topic for s in logged}))} only has log time; "
                            "every signal uses log time"))
    return {r: replace(s, t_ns=np.asarray(log_times[s.topic], np.int64), time_source="log")
            for r, s in signals.items()}


def _frame(sig: Signal, t0_ns: int, columns: Sequence[str] | None = None) -> Columns:
    cols = {k: v for k, v in sig.columns.items() if columns is None or k in columns}
    return Columns((sig.t_ns - t0_ns) * 1e-9, cols)


def _logged_settings(sig: Signal, findings: list[Finding]) -> dict[str, Any]:
    """The controller's settings its info topic carries (the first message that has them), checked."""
    from fieldkit.errors import ConfigError
    from fieldkit.io.controller_info import parse_controller_settings

    text = next((str(v) for v in sig.columns.get("settings", ()) if v), "")
    if not text:
        return {}
    try:
        return parse_controller_settings(text)
    except ConfigError as err:
        findings.append(Finding("warning", "controller-settings", sig.topic, str(err)))
        return {}


def _tables(signals: dict[str, Signal], t0_ns: int, findings: list[Finding],
            used: TopicMapping) -> tuple[dict[str, Columns], dict[str, str]]:
    tables: dict[str, Columns] = {}
    state, sources = build_state(signals, used, t0_ns, findings)
    if state is not None:
        tables["state"] = state
    if "reference" in signals:
        tables["reference"] = _frame(signals["reference"], t0_ns, STATE_COLUMNS)
    for role in ("thrust", "imu", "controller", "gps"):
        if role in signals:  # the controller's logged settings go to the metadata, not into its table
            tables[role] = _frame(signals[role], t0_ns, [c for c in signals[role].columns if c != "settings"])
    dist = [_frame(signals[r], t0_ns) for r in ("disturbance", "current") if r in signals]
    if dist:
        tables["disturbance"] = dist[0] if len(dist) == 1 else outer_join(dist[0], dist[1])
    return {role: finite_table(role, df, findings) for role, df in tables.items()}, sources


def _spec_meta(s: Any) -> dict[str, Any]:
    """What ``audit.json`` (and ``fieldkit map``) needs to say about one role: topic, type, and every non-default."""
    out = {"topic": s.topic, "msgtype": s.msgtype, "frame": s.frame, "time": s.time, "guessed": s.guessed}
    extra = {"position": s.position != "auto", "velocity": s.velocity != "auto", "yaw_offset_deg": s.yaw_offset_deg,
             "velocity_frame": s.role == "twist", "fields": bool(s.fields), "unit": s.role == "heading"}
    out.update({k: (dict(s.fields) if k == "fields" else getattr(s, k)) for k, on in extra.items() if on})
    if s.role == "thrust" and s.pwm is None:
        out.update(channels=list(s.channels), scale=list(s.scale), offset=list(s.offset))
    return out


def _why_no_state(used: TopicMapping, raw: Mapping[str, Any], decoded: Mapping[str, Any],
                  findings: Sequence[Finding]) -> str:
    """Why the mapped state topic(s) gave no state: not decodable, no readable message, or a bad field."""
    why = []
    for role in ("odom", "pose", "gps"):
        spec = used.get(role)
        if spec is None:
            continue
        if decoded.get(spec.topic) is None:
            why.append(f"{spec.topic} could not be decoded")
        elif len(raw[spec.topic]) == 0:
            damage = sorted({f.kind for f in findings if f.kind in ("corrupt_chunk", "corrupt_message", "truncated")
                             and f.topic in (spec.topic, None)})
            why.append(f"{spec.topic} has no readable message" + (f" (see the {', '.join(damage)} findings)"
                                                                  if damage else ""))
        else:
            why.append(f"{spec.topic} gave no usable {role} samples (see the role-skipped findings)")
    return "; ".join(why) or "no state topic"


def open_recording(paths: str | Path | Sequence[str | Path],
                   mapping: TopicMapping | Mapping[str, Any] | str | Path | None = None, *,
                   guess: bool = True) -> Recording:
    """Import a recording: per-role tables in the internal frame, audit findings and metadata.

    Args:
        paths: A ROS1 ``.bag`` (or several split ones), a rosbag2 directory
            (MCAP or sqlite3), or bare ``.mcap`` file(s); the format is detected.
        mapping: A :class:`TopicMapping`, a mapping TOML path, its parsed dict,
            or ``None``.
        guess: Guess the roles the mapping does not give from message types.

    Returns:
        A :class:`Recording` with the tables that could be built (``state``,
        ``thrust``, ``reference``, ``imu``, ``disturbance``, ``controller``,
        ``gps``), ``meta`` (format, paths, ``t0_ns``, the mapping used, per-topic
        audit numbers) and every finding. ``t_s`` counts from the earliest sample
        of the mapped topics.

    Raises:
        RecordingError: Not a recording, a mapped topic missing, a mapped field missing.
        ConfigError: An invalid mapping.
    """
    return read_tables(paths, mapping, guess=guess).to_recording()


def read_tables(paths: str | Path | Sequence[str | Path],
                mapping: TopicMapping | Mapping[str, Any] | str | Path | None = None, *,
                guess: bool = True) -> ImportedTables:
    """:func:`open_recording` with its tables as NumPy columns (:class:`~fieldkit.io.imported.ImportedTables`).

    What ``fieldkit import`` reads: the same tables, metadata and findings, without building a DataFrame
    (nor importing pandas); :meth:`ImportedTables.to_recording` gives the :class:`Recording`.
    """
    from fieldkit.io.readers._common import no_gc

    with no_gc():  # hundreds of thousands of acyclic payload views: collections would only rescan them
        return _read_tables(paths, mapping, guess)


def _read_tables(paths: str | Path | Sequence[str | Path],
                 mapping: TopicMapping | Mapping[str, Any] | str | Path | None, guess: bool) -> ImportedTables:
    from fieldkit.io.readers.raw import open_raw

    source = open_raw(paths)
    base = _as_mapping(mapping)
    used = resolve_mapping(source, base, guess)
    findings: list[Finding] = list(source.findings)
    state_guessed = guess and not any(r in base.roles for r in ("odom", "pose", "gps"))
    cands = [c[0] for c in state_candidates(source.channels) if c[2] > 0] if state_guessed else []
    wanted = tuple(dict.fromkeys(used.topics() + tuple(cands)))
    raw = source.read(wanted) if wanted else {}
    for rt in raw.values():
        findings.extend(getattr(rt, "findings", ()))  # damage met while reading the bytes (salvage)
    topics = _Decoder(raw, {}, findings)
    assessed: dict[str, Assessment] = {}
    if cands:  # rank the state candidates by what their data says (a metric pose beats degrees)
        used, assessed = _assess_candidates(source, base, guess, used, cands, topics)
    signals, used = _role_signals(used, topics, assessed)
    signals = _reconcile_clocks(signals, {t: r.log_time_ns for t, r in raw.items()}, findings)
    stats = _topic_audits(source, topics)
    starts = [int(s.t_ns.min()) for s in signals.values() if len(s.t_ns)]
    t0_ns = min(starts) if starts else int(source.start_ns)
    tables, velocity_source = _tables(signals, t0_ns, findings, used)
    if "state" not in tables:
        findings.append(Finding("error", "no-state", None, "no state could be built: " + (
            "; ".join(n.split(": ", 1)[1] for n in used.notes if n.startswith("state: "))
            or _why_no_state(used, raw, topics.decoded, findings))))
    meta = {"source": "import", "format": source.format, "paths": [str(p) for p in source.paths],
            "t0_ns": t0_ns, "duration_s": source.duration_s, "message_count": source.message_count,
            "mapping": {r: _spec_meta(s) for r, s in used.roles.items()},
            "assessed": {t: {"geodetic": a.geodetic, "twist": a.twist} for t, a in assessed.items()},
            "state_sources": velocity_source,
            "mapping_notes": list(used.notes), "mapping_description": used.describe(),
            "time_sources": {r: s.time_source for r, s in signals.items()},
            "topics": [s.to_dict() for s in stats]}
    if "controller" in signals and len(signals["controller"].columns["controller"]):
        meta["controller"] = str(signals["controller"].columns["controller"][0])
        logged = _logged_settings(signals["controller"], findings)
        if logged:
            meta["controller_settings"] = logged
    return ImportedTables(tables, meta, tuple(dict.fromkeys(findings)))  # one finding per distinct problem


@dataclass
class _Decoder:
    """The raw topics read so far, their decoded columns (each topic decoded once) and the findings of both.

    Attributes:
        raw: Raw topics by name; a decoded topic's entry keeps the log times of its valid messages only.
        decoded: Columns by topic, None for a topic that failed to decode.
        findings: The import's findings, appended to.
    """

    raw: dict[str, Any]
    decoded: dict[str, Any]
    findings: list[Finding]

    def decode(self, topic: str, role: str) -> Any:
        from fieldkit.io.decode.topic import DecodeError, decode_valid

        if topic not in self.decoded:
            try:
                got = decode_valid(self.raw[topic], views=True)  # damaged messages skipped, with a finding;
                # the columns are read-only views of the payloads where they can be: only those read are copied
                self.decoded[topic] = got.columns
                self.raw[topic] = got.raw  # log times of the decoded messages only
                self.findings.extend(got.findings)
            except DecodeError as err:
                self.decoded[topic] = None
                self.findings.append(Finding("error", "decode-failed", topic, f"{err}; role {role} skipped"))
        return self.decoded[topic]


def _assess_candidates(source: RawSource, base: TopicMapping, guess: bool, used: TopicMapping, cands: list[str],
                       topics: _Decoder) -> tuple[TopicMapping, dict[str, Assessment]]:
    """The state candidates assessed by their data, and the mapping resolved again when that settles a choice."""
    raw = topics.raw
    assessed: dict[str, Assessment] = {}
    types = {c.topic: c.msgtype for c in source.channels}
    for topic in cands:
        cols = topics.decode(topic, "state")
        if cols is not None and len(raw[topic]):
            role = "odom" if types[topic] == "nav_msgs/msg/Odometry" else "pose"
            spec = replace(base.with_role(role, topic).roles[role], msgtype=types[topic])
            assessed[topic] = assess_topic(cols, raw[topic].log_time_ns, spec)
    if any(a.geodetic or a.twist for a in assessed.values()):
        used = resolve_mapping(source, base, guess, assessed)
        unread_roles = [t for t in used.topics() if t not in raw]
        if unread_roles:
            raw.update(source.read(unread_roles))
    return used, assessed


def _role_signals(used: TopicMapping, topics: _Decoder,
                  assessed: dict[str, Assessment]) -> tuple[dict[str, Signal], TopicMapping]:
    """The signal of every mapped role (a guessed role that does not fit is skipped with a finding), and the
    mapping with each role's position settled."""
    raw, findings = topics.raw, topics.findings
    signals: dict[str, Signal] = {}
    for role, spec in used.roles.items():
        cols = topics.decode(spec.topic, role)
        if cols is None or len(raw[spec.topic]) == 0:
            continue
        if role in ("odom", "pose", "reference") and (spec.position != "geodetic" or spec.guessed):
            known = assessed.get(spec.topic) or assess_topic(cols, raw[spec.topic].log_time_ns, spec)
            spec = settle_position(spec, known, findings)
        try:
            sig = extract_signal(cols, raw[spec.topic].log_time_ns, spec)
        except RecordingError as err:
            if not spec.guessed:
                raise
            findings.append(Finding("warning", "role-skipped", spec.topic, f"guessed role {role}: {err}"))
            continue
        signals[role] = sig
        findings.extend(sig.findings)
        if spec is not used.roles[role]:
            used = used.with_role(role, spec)
    return signals, used


def _topic_audits(source: RawSource, topics: _Decoder) -> list[TopicStats]:
    """The audit of every read topic (with its decoded columns) and the cheap audit of the unread ones."""
    stats = []
    for topic, rt in topics.raw.items():
        cols = topics.decoded.get(topic) or {}
        st, fs = audit_topic(topic, rt.channel.msgtype, rt.log_time_ns, cols.get("header.stamp", cols.get("timestamp")),
                             cols)
        stats.append(st)
        topics.findings.extend(fs)
    unread = [c for c in source.channels if c.topic not in topics.raw]
    more, fs = audit_counts(unread, source.start_ns, source.end_ns)
    stats.extend(more)
    topics.findings.extend(fs)
    return stats
