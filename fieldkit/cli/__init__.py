"""Thin command-line interface: parse, call the library, print.

Heavy libraries (casadi, pandas, rosbags, mcap, rerun) are imported inside
the commands, so ``fieldkit --help`` answers instantly, and the commands and
typer themselves are loaded only when a command line needs them: a
well-formed ``fieldkit import`` is read by :mod:`fieldkit.cli.import_run`
without them (``app`` is loaded on first use). :func:`main` is the
one place where errors meet the terminal: a :class:`FieldkitError` (or a
usage error, an OS error) is one escaped line on stderr and exit code 2,
SIGINT and SIGTERM end the run cleanly (exit 130 / 143, temporary outputs
removed by the writers), and ``fieldkit --debug ...`` shows the traceback.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from types import FrameType, ModuleType
from typing import Any

from fieldkit.safe_text import one_line

__all__ = ["app", "main", "EXIT_ERROR", "EXIT_SIGINT", "EXIT_SIGTERM"]

EXIT_ERROR = 2
EXIT_SIGINT = 128 + signal.SIGINT
EXIT_SIGTERM = 128 + signal.SIGTERM


def _application() -> Any:
    """The typer application with every command registered (imported on first use)."""
    from fieldkit.cli.commands import app

    globals()["app"] = app
    return app


def __getattr__(name: str) -> Any:
    if name == "app":
        return _application()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class _Package(ModuleType):
    """This package, whose ``app`` is the typer application even once the submodule ``app`` is imported.

    Importing ``fieldkit.cli.app`` (every command module does) binds the submodule as the package's
    attribute ``app``; that binding is dropped, so ``from fieldkit.cli import app`` gives the application
    however the modules were imported before, as it did when this package imported every command.
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "app" and isinstance(value, ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM, so it unwinds (and cleans up) exactly like Ctrl-C."""


@contextmanager
def _signals(received: list[int]) -> Iterator[None]:
    """Turn SIGTERM (and SIGINT) into an exception in the main thread while a command runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        received.append(signum)
        if len(received) == 1:  # a second signal while unwinding must not interrupt the cleanup
            raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()
        if len(received) >= 3:  # the user insists: leave now (temporaries stay; the next run removes them)
            os._exit(128 + signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _forget_interrupt() -> None:
    """Keep ``python -m fieldkit``'s exit status 130 once the interrupt has been handled.

    CPython (3.11, 3.12) remembers a KeyboardInterrupt that escaped code run by
    ``exec`` of a string (as the ``__init__`` of a dataclass being created is)
    in a process-wide flag that only the next ``exec`` of a string resets; at the
    end of ``python -m`` a set flag makes the interpreter kill itself with SIGINT
    (status -2) whatever ``sys.exit`` was given. A Ctrl-C that lands while such a
    class is created (about 1 in 20 imports interrupted after their first line)
    then ended the import cleanly but with the wrong status. An empty ``exec``
    clears the flag.
    """
    exec("")  # an empty module: resets the interpreter's "unhandled KeyboardInterrupt" flag


def _debug_requested(args: Sequence[str]) -> bool:
    """Whether ``--debug`` is among the root options (before the command name)."""
    for arg in args:
        if arg == "--debug":
            return True
        if not arg.startswith("-"):
            return False
    return False


def _command(args: Sequence[str]) -> str | None:
    """The command name: the first argument that is not a root option."""
    return next((arg for arg in args if not arg.startswith("-")), None)


def _error(message: object) -> int:
    print(f"fieldkit: error: {one_line(message)}", file=sys.stderr)
    return EXIT_ERROR


def _usage_error(err: Any) -> int:
    if type(err).__name__ == "NoArgsIsHelpError":  # `fieldkit` or `fieldkit CMD` alone: the help, as before
        print(err.format_message(), file=sys.stderr)
        return EXIT_ERROR
    ctx = getattr(err, "ctx", None)
    hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
    return _error(f"{err.format_message()}{hint}")


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run one command and return its exit code.

    A :class:`FieldkitError`, a usage error or an OS error becomes one line on
    stderr (control characters escaped) and exit code 2; an unexpected
    exception is one line too, with exit code 1 and a hint to rerun with
    ``--debug``, which re-raises everything with its traceback. SIGINT
    and SIGTERM end the command as Ctrl-C does (exit 130 and 143).
    """
    from fieldkit.cli.import_run import parse_import
    from fieldkit.errors import FieldkitError

    args = list(sys.argv[1:] if argv is None else argv)
    fast = parse_import(args)  # a well-formed `fieldkit import` runs without typer (see import_run)
    debug = _debug_requested(args)
    received: list[int] = []
    try:
        with _signals(received):
            if fast is not None:
                from fieldkit.cli.import_run import prepare_process, run_import

                if argv is None:  # this process runs one import (see import_run)
                    prepare_process()
                run_import(**fast)
                code = 0
            else:
                code = _application()(args=args, prog_name="fieldkit", standalone_mode=False)
    except KeyboardInterrupt:
        code = EXIT_SIGINT
    except FieldkitError as err:
        if debug:
            raise
        return _error(err)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BrokenPipeError:  # `fieldkit inspect big.bag | head`: the reader left, nothing to report
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 1
    except Exception as err:
        if hasattr(err, "format_message") and hasattr(err, "exit_code"):  # click's UsageError, BadParameter...
            return _usage_error(err)
        if type(err).__name__ == "Abort":
            print("fieldkit: aborted", file=sys.stderr)
            return 1
        if debug:
            raise
        if isinstance(err, OSError):
            name = f" {err.filename}" if err.filename else ""
            return _error(f"cannot access{name}: {err.strerror or err}")
        print(f"fieldkit: internal error: {type(err).__name__}: {one_line(err)} "
              "(rerun as `fieldkit --debug ...` for the traceback, and please report it)", file=sys.stderr)
        return 1
    if received or code == EXIT_SIGINT:
        sig = received[0] if received else signal.SIGINT
        print(f"fieldkit: interrupted by {signal.Signals(sig).name}; finished results are kept, "
              "unfinished ones were removed", file=sys.stderr)
        _forget_interrupt()
        return EXIT_SIGTERM if sig == signal.SIGTERM else EXIT_SIGINT
    # this process ran one import, or one demo (its helper already stopped): no teardown (import_run.leave_now)
    if argv is None and code in (0, None) and (fast is not None or _command(args) == "demo"):
        from fieldkit.cli.import_run import leave_now

        leave_now(0)
    return code if isinstance(code, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
