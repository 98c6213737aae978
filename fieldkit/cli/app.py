"""The typer application object; command modules register on it."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="fieldkit",
    help="The day after an ASV field trial: simulate, import and audit bags, identify, replay, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show the full traceback of an error (for bug reports)."),
) -> None:
    """fieldkit: import, audit, identify, replay and report ASV field trials."""
    # read by fieldkit.cli.main before the command runs; nothing to do here
