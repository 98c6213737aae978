"""Thin command-line interface: parse, call the library, print.

Heavy libraries (casadi, pandas, rosbags, mcap, rerun) are imported inside
the commands, so ``fieldkit --help`` answers instantly.
"""

from __future__ import annotations

import sys

from fieldkit.cli import (  # noqa: F401  (register commands)
    cmd_demo,
    cmd_identify,
    cmd_import,
    cmd_inspect,
    cmd_map,
    cmd_replay,
    cmd_report,
    cmd_reproduce,
    cmd_simulate,
    cmd_sweep,
    cmd_view,
)
from fieldkit.cli.app import app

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
