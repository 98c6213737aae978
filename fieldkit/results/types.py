"""One typed result per kind, one format, one loader.

Every command that makes a result folder writes its ``result.json`` through
the dataclass of its kind — :class:`ImportSummary`, :class:`IdentifySummary`,
:class:`ReplaySummary`, :class:`SweepSummary`, :class:`ReproduceSummary`,
:class:`DemoSummary` (the summary a result folder holds; the in-memory results
such as :class:`fieldkit.replay.ReplayResult` carry the runs besides) — and every reader goes through :func:`load_result`,
which dispatches on the file's ``kind`` and checks its ``version``:

- :meth:`Result.save` writes ``DIR/result.json`` (atomic):
  ``{"kind", "version", "fieldkit_version", **to_dict()}``;
- :meth:`Result.load` / :func:`load_result` read it back, an equal object;
- :meth:`Result.to_dict` is the summary without those three keys — what
  ``--json`` prints — with the keys the commands always wrote.

The fields each kind documents are typed attributes; keys a kind adds beyond
them (a replay's facts about its water and its trust) stay in ``extra``, in
the file as they were. A file without ``version`` is of version 1 (written
before results had one); a newer or unknown version is one
:class:`~fieldkit.errors.RecordingError` saying so, never a half-read result.
An import folder has no ``result.json``: its ``audit.json`` marks it, and
:func:`load_result` returns an :class:`ImportSummary` for it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from fieldkit.errors import RecordingError
from fieldkit.results.files import RESULT_VERSION

__all__ = ["RESULT_VERSION", "Result", "ImportSummary", "IdentifySummary", "ReplaySummary", "SweepSummary",
           "ReproduceSummary", "DemoSummary", "RESULT_TYPES", "load_result"]

_HEADER = ("kind", "version", "fieldkit_version")
R = TypeVar("R", bound="Result")


def _version() -> str:
    from fieldkit import __version__

    return __version__


@dataclass(frozen=True, kw_only=True)
class Result:
    """What every result holds besides its kind's fields: the version of its format and of fieldkit.

    Attributes:
        extra: Keys of the file beyond the kind's typed fields, kept as they are.
        version: Format version of ``result.json`` (:data:`RESULT_VERSION`).
        fieldkit_version: The fieldkit that wrote it.
    """

    KIND: ClassVar[str] = ""

    extra: Mapping[str, Any] = field(default_factory=dict)
    version: int = RESULT_VERSION
    fieldkit_version: str = field(default_factory=_version)

    def _own(self) -> list[str]:
        return [f.name for f in fields(self) if f.name not in ("extra", "version", "fieldkit_version")]

    def to_dict(self) -> dict[str, Any]:
        """The summary (``--json``; ``result.json`` without kind, version and fieldkit version)."""
        return {**{name: getattr(self, name) for name in self._own()}, **dict(self.extra)}

    def to_json(self) -> dict[str, Any]:
        """The whole content of ``result.json``."""
        return {"kind": self.KIND, "version": self.version, "fieldkit_version": self.fieldkit_version,
                **self.to_dict()}

    @classmethod
    def from_dict(cls: type[R], data: Mapping[str, Any], source: str = "result") -> R:
        """The result of a ``result.json``'s content (or of a summary without the header keys).

        Raises:
            RecordingError: another kind, or a version this fieldkit does not read.
        """
        kind = data.get("kind", cls.KIND)
        if kind != cls.KIND:
            raise RecordingError(f"{source} is a {kind!r} result, not a {cls.KIND!r} result")
        version = data.get("version", 1)
        if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= RESULT_VERSION:
            raise RecordingError(f"{source} is a {cls.KIND} result of format version {version!r}; this fieldkit "
                                 f"reads versions 1 to {RESULT_VERSION}: upgrade fieldkit, or rerun the command "
                                 "that made it")
        own = {f.name for f in fields(cls)} - {"extra", "version", "fieldkit_version"}
        typed = {k: v for k, v in data.items() if k in own}
        extra = {k: v for k, v in data.items() if k not in own and k not in _HEADER}
        return cls(**typed, extra=extra, version=version, fieldkit_version=str(data.get("fieldkit_version", "")))

    def save(self, out_dir: str | Path) -> Path:
        """Write ``out_dir/result.json`` (atomic); returns its path."""
        from fieldkit.results.files import write_result

        return write_result(out_dir, self.KIND, {"version": self.version, **self.to_dict()},
                            fieldkit_version=self.fieldkit_version)

    @classmethod
    def load(cls: type[R], path: str | Path) -> R:
        """The result in folder ``path`` (or its ``result.json``); it must be of this kind."""
        result = load_result(path)
        if not isinstance(result, cls):
            raise RecordingError(f"{path} holds a {result.KIND!r} result, not a {cls.KIND!r} result")
        return result


@dataclass(frozen=True, kw_only=True)
class ImportSummary(Result):
    """An import folder (``fieldkit import``): tables, ``audit.json``, the bag; its ``result.json`` is optional."""

    KIND: ClassVar[str] = "import"


@dataclass(frozen=True, kw_only=True)
class IdentifySummary(Result):
    """A folder holding a parameter file written by ``fieldkit identify``.

    Attributes:
        params: The parameter TOML's name inside the folder.
    """

    KIND: ClassVar[str] = "identify"

    params: str = "params.toml"


@dataclass(frozen=True, kw_only=True)
class ReplaySummary(Result):
    """The ``result.json`` of ``fieldkit replay`` (the summary of :class:`fieldkit.replay.ReplayResult`).

    Attributes:
        mode: ``"closed-loop"`` or ``"open-loop"``.
        source: The replayed recording.
        logged_controller: The controller that ran, or None.
        controllers: The counterfactual controllers.
        runs: Metrics per run (``logged``, ``closure``, one per controller).
        differences: Per controller, the changes against the closure run, band and verdict.
        closure_error_m: Closure error [m], or None.
        disturbance_rms_error: The reconstruction's error against the truth, or None.
        params: The parameter file used, or None.
        ensemble: Ensemble size, or None.
        t_start_s: Start of the metrics window [s].
    """

    KIND: ClassVar[str] = "replay"

    mode: str = "closed-loop"
    source: str = ""
    logged_controller: str | None = None
    controllers: list[str] = field(default_factory=list)
    runs: dict[str, Any] = field(default_factory=dict)
    differences: dict[str, Any] = field(default_factory=dict)
    closure_error_m: float | None = None
    disturbance_rms_error: dict[str, float] | None = None
    params: str | None = None
    ensemble: int | None = None
    t_start_s: float = 0.0

    @property
    def trust(self) -> Any:
        """The ``trust`` block (closure error against its limit, reasons), or None; kept in ``extra``."""
        return self.extra.get("trust")

    @property
    def stand_in(self) -> Any:
        """Whether the runs were re-simulated under the recording's own generated water; kept in ``extra``."""
        return self.extra.get("stand_in")


@dataclass(frozen=True, kw_only=True)
class SweepSummary(Result):
    """The ``result.json`` of ``fieldkit sweep``: one row per task and their summary.

    Attributes:
        rows: One row per (scale, seed, controller) (``fieldkit.study.sweep.ROW_KEYS``).
        summary: Paired differences per controller pair, with bootstrap intervals.
        scales, seeds, controllers, duration_s, scenario, t_start_s, params: What was swept.
        tasks: Number of tasks; resumed: how many were read from stored task files.
        rejected_task_files: Stored task files that were rerun, with the reason.
    """

    KIND: ClassVar[str] = "sweep"

    rows: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    scales: list[float] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    controllers: list[str] = field(default_factory=list)
    duration_s: float | None = None
    scenario: str = "paper"
    t_start_s: float = 0.0
    params: dict[str, float] = field(default_factory=dict)
    tasks: int = 0
    resumed: int = 0
    rejected_task_files: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True, kw_only=True)
class ReproduceSummary(Result):
    """The ``result.json`` of ``fieldkit reproduce``: the paper's single run and sweep beside its numbers.

    Attributes:
        single: Metrics of each controller's single run; single_seeds: per seed.
        single_settings: Scenario, scale, seed(s) and duration of the single runs.
        sweep: The sweep's summary; sweep_settings: what it swept.
        table: The rows of the comparison with the paper.
        quick: Whether this was the quick (shorter) reproduction.
    """

    KIND: ClassVar[str] = "reproduce"

    single: dict[str, Any] = field(default_factory=dict)
    single_seeds: dict[str, Any] = field(default_factory=dict)
    single_settings: dict[str, Any] = field(default_factory=dict)
    sweep: dict[str, Any] = field(default_factory=dict)
    sweep_settings: dict[str, Any] = field(default_factory=dict)
    table: list[Any] = field(default_factory=list)
    quick: bool = False

    @property
    def t_start_s(self) -> Any:
        """Start of the single runs' metrics window [s], or None; kept in ``extra``."""
        return self.extra.get("t_start_s")


@dataclass(frozen=True, kw_only=True)
class DemoSummary(Result):
    """The ``result.json`` of ``fieldkit demo``: where its parts are and what they found.

    Attributes:
        parts: Folder or file of each part (``import``, ``identify``, ``replay``) inside the demo folder.
        identify_recording: The recording the identification was fitted on.
        inspect: What the inspection of the logged run found (format, messages, topics).
        replay: The replay's summary.
    """

    KIND: ClassVar[str] = "demo"

    parts: dict[str, str] = field(default_factory=dict)
    identify_recording: str | None = None
    inspect: dict[str, Any] = field(default_factory=dict)
    replay: dict[str, Any] = field(default_factory=dict)


#: The result type of each kind.
RESULT_TYPES: dict[str, type[Result]] = {t.KIND: t for t in (ImportSummary, IdentifySummary, ReplaySummary,
                                                              SweepSummary, ReproduceSummary, DemoSummary)}


def load_result(path: str | Path) -> Result:
    """The typed result of the folder ``path`` (or of its ``result.json``), dispatched on its ``kind``.

    An import folder without ``result.json`` (it has an ``audit.json``) is an :class:`ImportSummary`.

    Raises:
        RecordingError: not a result folder, an unknown kind, or a version this fieldkit does not read.
    """
    from fieldkit.results.files import RESULT_FILE, read_result

    path = Path(path)
    if path.is_dir() and not (path / RESULT_FILE).is_file() and (path / "audit.json").is_file():
        return ImportSummary()
    data = read_result(path)
    return RESULT_TYPES[str(data["kind"])].from_dict(data, source=str(path))
