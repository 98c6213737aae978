"""Explicit configuration: TOML file -> frozen settings -> overridden by CLI flags.

:func:`read_toml` turns every file problem into a one-line
:class:`~fieldkit.errors.ConfigError`; :class:`TomlSettings` gives a frozen
settings dataclass ``replace`` (validated again), ``from_mapping`` (unknown
keys rejected, TOML lists become tuples) and ``load`` of its own table;
:class:`SettingsCheck` is the one validator their ``__post_init__`` uses, so
every settings error reads ``"<table> setting <name> must ..., got ..."``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, ClassVar, NoReturn, TypeVar, cast

from fieldkit.errors import ConfigError

__all__ = ["read_toml", "write_text", "TomlSettings", "SettingsCheck", "is_number", "COMPILE_MODES"]

S = TypeVar("S", bound="TomlSettings")

#: Largest value of a float setting without a tighter bound of its own (weights, penalties, tolerances).
MAX_SETTING = 1e9
#: How a settings object may build its casadi functions: compile with gcc when it can, always, or never.
COMPILE_MODES: tuple[str, ...] = ("auto", "always", "never")


def read_toml(path: str | Path, kind: str = "settings file") -> dict[str, Any]:
    """The parsed TOML file ``path``; ``kind`` names it in error messages ("mapping file", ...).

    Read by :func:`fieldkit.inputs.load_toml`: a FIFO or device is refused without
    blocking, the size is capped, and deep nesting, integers beyond 64 bits and
    ``nan``/``inf`` are one-line :class:`ConfigError` s.
    """
    from fieldkit.inputs import load_toml

    return load_toml(path, kind)


def write_text(path: str | Path, text: str, kind: str = "settings file") -> Path:
    """Write the TOML ``text`` to ``path`` under the first line ``# <kind> written by fieldkit``.

    An existing file is replaced only if it is a ``kind`` fieldkit wrote
    (:func:`check_toml_target`); the write is atomic. An OS error becomes a
    one-line :class:`ConfigError` naming the ``kind``.
    """
    from fieldkit.atomic.owner import is_own_toml, toml_header
    from fieldkit.atomic.store import atomic_write_text

    path = Path(path)
    header = toml_header(kind)
    if not text.startswith(header + "\n"):
        text = f"{header}\n{text}"
    check_toml_target(path, kind)
    try:  # a temporary file renamed into place: never half-written
        return atomic_write_text(path, text, kind=kind, is_own=is_own_toml(kind))
    except ConfigError as err:
        raise ConfigError(f"cannot write {kind} {path}: {str(err).split(': ', 1)[-1]}") from None


def check_toml_target(path: str | Path, kind: str, table: str | None = None) -> Path:
    """Check that a ``kind`` TOML may be written at ``path``: a new file, or an earlier one fieldkit wrote.

    Only a file whose first line is ``# <kind> written by fieldkit`` (or the
    first line fieldkit wrote before that header) is replaced: any other file
    — a ``pyproject.toml``, a hand-written parameter file, a recording,
    notes — and any link, folder or device is refused, before any work
    (:mod:`fieldkit.atomic.owner`). ``table`` is kept for callers of the old signature.

    Raises:
        ConfigError: ``path`` exists and is not a ``kind`` fieldkit wrote.
    """
    from fieldkit.atomic.owner import check_file, is_own_toml

    del table
    path = Path(path)
    try:
        return check_file(path, kind, is_own_toml(kind))
    except ConfigError as err:
        raise ConfigError(f"cannot write the {kind} {str(err).removeprefix('cannot write ')}") from None


class TomlSettings:
    """Mixin for frozen settings dataclasses stored as one TOML table named ``TOML_TABLE``."""

    TOML_TABLE: ClassVar[str] = ""

    def replace(self: S, **changes: Any) -> S:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in fields(cast(Any, self))}
        if unknown:
            raise ConfigError(f"unknown {self.TOML_TABLE} setting(s): {', '.join(sorted(unknown))}")
        return cast(S, replace(cast(Any, self), **changes))

    @classmethod
    def from_mapping(cls: type[S], table: dict[str, Any], base: S | None = None, source: str = "settings") -> S:
        """Settings from a mapping (e.g. a TOML table); missing keys come from ``base``."""
        allowed = {f.name for f in fields(cast(Any, cls))}
        unknown = set(table) - allowed
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {', '.join(sorted(unknown))} in [{cls.TOML_TABLE}]; "
                              f"allowed: {', '.join(sorted(allowed))}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
        try:
            return cast(S, replace(cast(Any, base or cls()), **values))
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from None

    @classmethod
    def load(cls: type[S], path: str | Path, base: S | None = None) -> S:
        """The ``[TOML_TABLE]`` table of a TOML file (an absent table keeps ``base``)."""
        table = read_toml(path).get(cls.TOML_TABLE)
        if table is not None and not isinstance(table, dict):
            raise ConfigError(f"settings file {path}: [{cls.TOML_TABLE}] must be a table")
        return cls.from_mapping(table or {}, base, source=str(path))


def is_number(value: Any) -> bool:
    """A finite int or float (``True``/``False`` are not numbers here, nor integers too large for a float)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # a 400-digit integer from a TOML file
        return False


class SettingsCheck:
    """Checks and normalises the fields of a frozen settings dataclass, in its ``__post_init__``.

    Every check stores the normalised value (floats, tuples of floats) back on the
    object and raises :class:`ConfigError` as ``"<kind> <name> must <what>, got <value>"``.

    Args:
        settings: The (frozen) settings object being validated.
        kind: What its fields are called in messages (``"nmpc setting"``, ``"vessel parameter"``).
    """

    def __init__(self, settings: object, kind: str) -> None:
        self.settings = settings
        self.kind = kind

    def fail(self, name: str, must: str, value: Any) -> NoReturn:
        shown = repr(value)
        shown = shown if len(shown) <= 40 else f"{shown[:20]}...({len(shown)} characters)"
        raise ConfigError(f"{self.kind} {name} must {must}, got {shown}")

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self.settings, name, value)

    def positive(self, *names: str, must: str | None = None, high: float = MAX_SETTING) -> None:
        """Finite numbers in ``(0, high]``, stored as floats."""
        for name in names:
            value = getattr(self.settings, name)
            if not is_number(value) or not 0 < value <= high:
                self.fail(name, must or f"be a positive number up to {high:g}", value)
            self._set(name, float(value))

    def non_negative(self, *names: str, high: float = MAX_SETTING) -> None:
        """Finite numbers in ``[0, high]``, stored as floats."""
        for name in names:
            value = getattr(self.settings, name)
            if not is_number(value) or not 0 <= value <= high:
                self.fail(name, f"be a number in [0, {high:g}]", value)
            self._set(name, float(value))

    def count(self, high: int, *names: str) -> None:
        """Integers in ``[1, high]``: every count has an upper bound, so no setting asks for a year of work."""
        for name in names:
            value = getattr(self.settings, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
                self.fail(name, f"be an integer in [1, {high}]", value)

    def flag(self, *names: str) -> None:
        """Booleans."""
        for name in names:
            value = getattr(self.settings, name)
            if not isinstance(value, bool):
                self.fail(name, "be true or false", value)

    def choice(self, name: str, allowed: Sequence[str]) -> None:
        """One of ``allowed``."""
        value = getattr(self.settings, name)
        if value not in allowed:
            self.fail(name, f"be one of {', '.join(allowed)}", value)

    def vector(self, name: str, sizes: int | range, sign: str | None = None, must: str | None = None) -> None:
        """A list of finite numbers of a length in ``sizes``, stored as a tuple of floats.

        Args:
            name: The field.
            sizes: The allowed length (or lengths).
            sign: ``"positive"`` (every entry > 0), ``"non-negative"`` or None.
            must: One description for every failure (default: one per kind of failure).
        """
        value = getattr(self.settings, name)
        allowed = sizes if isinstance(sizes, range) else range(sizes, sizes + 1)
        length = f"{allowed[0]}" if len(allowed) == 1 else f"{allowed[0]} to {allowed[-1]}"
        try:
            items = tuple(value)
        except TypeError:
            self.fail(name, must or f"be a list of {length} numbers", value)
        if len(items) not in allowed or not all(is_number(v) and abs(v) <= MAX_SETTING for v in items):
            self.fail(name, must or f"be a list of {length} finite numbers within ±{MAX_SETTING:g}", list(items))
        if sign == "positive" and not all(v > 0 for v in items):
            self.fail(name, must or "be positive (the QP needs it)", list(items))
        if sign == "non-negative" and not all(v >= 0 for v in items):
            self.fail(name, must or "be non-negative", list(items))
        self._set(name, tuple(float(v) for v in items))
