"""The typer application object; command modules register on it.

Help is rendered by click as plain text (``rich_markup_mode=None``): Rich
markup would swallow the bracketed units and tables the help strings name
(``[s]``, ``[vessel]``, ``[nmpc]``), and plain text keeps boolean flags free
of value placeholders and piped help free of escape codes.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="fieldkit",
    help="The day after an ASV field trial: simulate, import and audit bags, identify, replay, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _print_version(value: bool) -> None:
    if value:
        from fieldkit import __version__

        typer.echo(f"fieldkit {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show the full traceback of an error (for bug reports)."),
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                 help="Print fieldkit's version and exit."),
) -> None:
    """fieldkit: import, audit, identify, replay and report ASV field trials."""
    # read by fieldkit.cli.main before the command runs; nothing to do here
