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
    add_help_option=False,  # the root's --help is the bool option below (see _print_help)
)


def _print_version(value: bool) -> None:
    if value:
        from fieldkit import __version__

        typer.echo(f"fieldkit {__version__}")
        raise typer.Exit()


def _print_help(ctx: typer.Context, value: bool) -> None:
    """The root's ``--help``, declared as a plain bool option.

    Typer coerces every root option on every command line, and its own help
    option (value ``None`` unless given) goes through a pydantic adapter: that
    imported pydantic (about a tenth of a second) even for ``fieldkit import
    --help``. A bool with a bool value is not coerced (tests/test_startup_imports.py).
    """
    if value:
        typer.echo(ctx.get_help())
        raise typer.Exit()


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show the full traceback of an error (for bug reports)."),
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                 help="Print fieldkit's version and exit."),
    show_help: bool = typer.Option(False, "--help", callback=_print_help, is_eager=True, expose_value=False,
                                   help="Show this message and exit."),
) -> None:
    """fieldkit: import, audit, identify, replay and report ASV field trials."""
    # read by fieldkit.cli.main before the command runs; nothing to do here
