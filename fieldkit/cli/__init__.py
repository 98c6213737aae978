"""Thin command-line interface: parse, call the library, print.

Heavy libraries (casadi, pandas, rosbags, mcap, rerun) are imported inside
the commands, so ``fieldkit --help`` answers instantly.
"""

from __future__ import annotations

import sys

from fieldkit.cli.app import app
from fieldkit.cli import cmd_simulate  # noqa: F401  (registers commands)
from fieldkit.cli import cmd_identify, cmd_import, cmd_inspect  # noqa: F401
from fieldkit.cli import cmd_reproduce, cmd_sweep  # noqa: F401

__all__ = ["app", "main"]


def main(argv: list[str] | None = None) -> int:
    """Console entry point: a :class:`FieldkitError` becomes one line on stderr and exit code 2.

    Usage errors are reported by typer itself (exit code 2).
    """
    from fieldkit.errors import FieldkitError

    try:
        app(args=argv, prog_name="fieldkit")
    except FieldkitError as err:
        print(f"fieldkit: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fieldkit: interrupted", file=sys.stderr)
        return 130
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
