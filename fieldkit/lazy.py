"""The one lazy-export helper: a package's public names loaded from their modules on first use.

A package that re-exports a heavy name (pandas, casadi, osqp behind it)
lists it in a ``{name: module}`` table and sets::

    __getattr__, __dir__ = lazy_exports(__name__, {"Recording": "fieldkit.recording.recording"}, globals())

so ``import fieldkit.io`` (or ``fieldkit --help``) loads none of them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, where: Mapping[str, str], namespace: dict[str, Any]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """A module ``__getattr__`` that imports ``where[name]`` on first use, and the matching ``__dir__``."""
    table = dict(where)

    def __getattr__(name: str) -> Any:
        if name in table:
            return getattr(import_module(table[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(namespace.get("__all__", ())) | set(table))

    return __getattr__, __dir__
