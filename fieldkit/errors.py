"""One error family for fieldkit.

Every error a user can meet derives from :class:`FieldkitError` and carries a
message that says what went wrong and what to do about it. The CLI prints the
message on one line and exits non-zero, without a traceback. A message is one
line whatever it quotes: a topic name, key or value holding a newline or other
control character reads escaped (``\\n``), in the library as in the CLI.
"""

from __future__ import annotations

from fieldkit.safe_text import one_line

__all__ = [
    "FieldkitError",
    "ConfigError",
    "RecordingError",
    "ModelError",
    "SimulationError",
    "ControllerError",
    "SysidError",
    "CompileError",
    "ExecutorError",
]


class FieldkitError(Exception):
    """Base class of every error fieldkit raises on purpose."""

    def __str__(self) -> str:
        return one_line(super().__str__())


class ConfigError(FieldkitError):
    """A settings, parameter or mapping file (or a CLI option) is invalid."""


class RecordingError(FieldkitError):
    """A recording cannot be read, written or interpreted."""


class ModelError(FieldkitError):
    """The vessel model was given inconsistent parameters or states."""


class SimulationError(FieldkitError):
    """A simulation could not be set up or diverged."""


class ControllerError(FieldkitError):
    """A controller was misconfigured or fed invalid input."""


class SysidError(FieldkitError):
    """System identification cannot run on the given data."""


class CompileError(FieldkitError):
    """A casadi function could not be compiled to C (no compiler, or the compiler failed)."""


class ExecutorError(FieldkitError):
    """Work could not be run: an unreachable scheduler, a worker that died, a cluster that did not start."""
