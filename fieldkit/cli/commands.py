"""Every command registered on the typer application (imported by :func:`fieldkit.cli.main` when it needs typer)."""

from __future__ import annotations

from fieldkit.cli import (  # noqa: F401  (register commands)
    cmd_catalog,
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

__all__ = ["app"]
