"""Explicit configuration: TOML file -> frozen settings -> overridden by CLI flags.

:func:`read_toml` turns every file problem into a one-line
:class:`~fieldkit.errors.ConfigError`; :class:`TomlSettings` gives a frozen
settings dataclass ``replace`` (validated again), ``from_mapping`` (unknown
keys rejected, TOML lists become tuples) and ``load`` of its own table.
"""

from __future__ import annotations

import tomllib
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from fieldkit.errors import ConfigError

__all__ = ["read_toml", "write_text", "TomlSettings"]

S = TypeVar("S", bound="TomlSettings")


def read_toml(path: str | Path, kind: str = "settings file") -> dict[str, Any]:
    """The parsed TOML file ``path``; ``kind`` names it in error messages ("mapping file", ...)."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{kind} {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"cannot read {kind} {path}: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{kind} {path} is not valid TOML: {err}") from None


def write_text(path: str | Path, text: str, kind: str = "settings file") -> Path:
    """Write ``text`` to ``path``; an OS error becomes a one-line :class:`ConfigError` naming the ``kind``."""
    path = Path(path)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot write {kind} {path}: {err.strerror or err}") from err
    return path


class TomlSettings:
    """Mixin for frozen settings dataclasses stored as one TOML table named ``TOML_TABLE``."""

    TOML_TABLE: ClassVar[str] = ""

    def replace(self: S, **changes: Any) -> S:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ConfigError(f"unknown {self.TOML_TABLE} setting(s): {', '.join(sorted(unknown))}")
        return replace(self, **changes)

    @classmethod
    def from_mapping(cls: type[S], table: dict, base: S | None = None, source: str = "settings") -> S:
        """Settings from a mapping (e.g. a TOML table); missing keys come from ``base``."""
        allowed = {f.name for f in fields(cls)}
        unknown = set(table) - allowed
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {', '.join(sorted(unknown))} in [{cls.TOML_TABLE}]; "
                              f"allowed: {', '.join(sorted(allowed))}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
        try:
            return replace(base or cls(), **values)
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from None

    @classmethod
    def load(cls: type[S], path: str | Path, base: S | None = None) -> S:
        """The ``[TOML_TABLE]`` table of a TOML file (an absent table keeps ``base``)."""
        table = read_toml(path).get(cls.TOML_TABLE)
        if table is not None and not isinstance(table, dict):
            raise ConfigError(f"settings file {path}: [{cls.TOML_TABLE}] must be a table")
        return cls.from_mapping(table or {}, base, source=str(path))
