"""``fieldkit catalog add|list|query`` and ``fieldkit campaign``: a DuckDB catalog of trials, compared across runs."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from fieldkit.cli.app import app

catalog_app = typer.Typer(help="A DuckDB catalog of field trials: add runs, list them, query them with SQL.",
                          no_args_is_help=True, rich_markup_mode=None)
app.add_typer(catalog_app, name="catalog")

_CATALOG = typer.Option(Path("trials.duckdb"), "--catalog", help="The catalog file (.duckdb; created by add).")


@catalog_app.command("add")
def add(
    paths: list[Path] = typer.Argument(..., help="Bags, rosbag2 folders (split ones too), .mcap files or "
                                                 "`fieldkit import` folders; one run each."),
    catalog: Path = _CATALOG,
    workers: int | None = typer.Option(None, help="Local worker processes (default: one per CPU; 1 runs in this "
                                                  "process), or LocalCluster workers."),
    scheduler: str | None = typer.Option(None, help="Dask scheduler tcp://HOST:PORT, or 'local' to start a "
                                                    "LocalCluster on 127.0.0.1."),
    controller: str | None = typer.Option(None, help="The controller of every run added (default: each run's "
                                                     "controller info)."),
    json_out: bool = typer.Option(False, "--json", help="Print what was added as JSON."),
) -> None:
    """Import, audit, measure and identify each run not yet in the catalog (its content hash decides)."""
    from fieldkit.catalog.db import add_runs
    from fieldkit.cli.common import print_json, progress_after
    from fieldkit.errors import ConfigError
    from fieldkit.safe_text import escape

    if scheduler and scheduler != "local" and workers is not None:
        raise ConfigError("--workers sets local processes or LocalCluster workers; a remote scheduler has its own")
    with progress_after("catalog add", enabled=not json_out) as bar:
        summary = add_runs(paths, catalog, workers=workers, scheduler=scheduler, controller=controller,
                           progress=lambda done, total: bar(done / max(total, 1)))
    if json_out:
        print_json({"catalog": str(catalog), "added": list(summary.added), "skipped": list(summary.skipped),
                    "failed": list(summary.failed), "executor": summary.executor})
        return
    typer.echo(f"{escape(catalog)}: added {len(summary.added)} run(s) ({len(summary.failed)} with an error), "
               f"{len(summary.skipped)} unchanged; {escape(summary.executor)}")


_LIST_COLUMNS = ("run_id", "start_utc", "controller", "format", "duration_s", "mae_field_m", "effort_field_n",
                 "disturbance_rms_n", "identified", "findings_error", "findings_warning", "error")


@catalog_app.command("list")
def list_(
    catalog: Path = _CATALOG,
    where: str | None = typer.Option(None, "--where", help="A SQL condition on the runs table (read-only)."),
    json_out: bool = typer.Option(False, "--json", help="Print every column of every run as JSON."),
) -> None:
    """The latest version of every run, oldest first."""
    from fieldkit.catalog.db import list_runs
    from fieldkit.cli.common import print_json
    from fieldkit.jsonutil import json_safe

    rows = list_runs(catalog, where)
    if json_out:
        print_json(json_safe(_plain(rows)))
        return
    _table([[r.get(c) for c in _LIST_COLUMNS] for r in rows], list(_LIST_COLUMNS), f"{catalog}: {len(rows)} run(s)")


@catalog_app.command("query")
def query_(
    sql: str = typer.Argument(..., help="One SELECT over the tables runs, findings and the view samples "
                                        "(every run's aligned table, with run_id)."),
    catalog: Path = _CATALOG,
    json_out: bool = typer.Option(False, "--json", help="Print the rows as JSON objects."),
) -> None:
    """Run one read-only SQL SELECT on the catalog (DROP, ATTACH, COPY ... TO and the like are refused)."""
    from fieldkit.catalog.db import query
    from fieldkit.cli.common import print_json
    from fieldkit.jsonutil import json_safe

    names, rows = query(catalog, sql)
    if json_out:
        print_json(json_safe(_plain([dict(zip(names, r)) for r in rows])))
        return
    _table([list(r) for r in rows], names, f"{len(rows)} row(s)")


def _table(rows: list[list[object]], names: list[str], title: str) -> None:
    from rich.console import Console
    from rich.table import Table

    from fieldkit.safe_text import escape

    def cell(v: object) -> str:
        if v is None:
            return "–"
        if isinstance(v, float):
            return f"{v:.4g}"
        return escape(str(v))

    table = Table(title=escape(title))
    for n in names:
        table.add_column(escape(n), overflow="fold")
    for r in rows:
        table.add_row(*(cell(v) for v in r))
    # piped or logged output gets a wide table rather than 80 columns of wrapped cells
    Console(markup=False, highlight=False, width=None if sys.stdout.isatty() else 250).print(table)


@app.command()
def campaign(
    catalog: Path = typer.Argument(..., help="The catalog file (.duckdb)."),
    compare: str = typer.Option("mpc,mpc-cbf", "--compare", help="Two controllers A,B: the differences are B − A."),
    out: Path = typer.Option(..., "--out", help="Report folder (report.html/.md/.json, figures/, campaign.rrd)."),
    where: str | None = typer.Option(None, "--where", help="A SQL condition selecting the runs (read-only)."),
    trend: bool = typer.Option(False, "--trend", help="Also trend each identified parameter against date."),
    seed: int = typer.Option(0, help="Seed of the bootstrap."),
    counterfactual: bool = typer.Option(False, "--counterfactual", help="Also replay each run under the other "
                                        "controller and the one that flew on its own water (the counterfactual "
                                        "vs the closure replay)."),
    workers: int = typer.Option(1, "--workers", help="Worker processes of the counterfactual replays."),
    json_out: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Compare two controllers over a campaign's runs, adjusted for the water each run met."""
    from fieldkit.catalog.campaign import PAIRINGS
    from fieldkit.catalog.outputs import run_campaign
    from fieldkit.cli.common import check_output, print_json
    from fieldkit.errors import ConfigError
    from fieldkit.jsonutil import json_safe
    from fieldkit.safe_text import escape

    pair = tuple(c.strip() for c in compare.split(",") if c.strip())
    if len(pair) != 2 or pair[0] == pair[1]:
        raise ConfigError(f"--compare takes two different controllers A,B (e.g. mpc,mpc-cbf), got {compare!r}")
    check_output(out, [catalog])
    result = run_campaign(catalog, (pair[0], pair[1]), out, where=where, trend=trend, seed=seed,
                          counterfactual=counterfactual, workers=workers)
    if json_out:
        print_json(json_safe(result.to_dict()))
        return
    typer.echo(escape(result.verdict))
    typer.echo(f"headline: {escape(result.headline_label)}")
    for key, iv in result.unadjusted.items():
        adj = result.adjusted.get(key)
        line = f"{key}: unadjusted {iv.estimate:+.4g} [{iv.lo:+.4g}, {iv.hi:+.4g}] over {iv.n} runs"
        if adj is not None:
            line += f"; adjusted for the water {adj.estimate:+.4g} [{adj.lo:+.4g}, {adj.hi:+.4g}] over {adj.n} runs"
        for kind, (_, label, _method) in PAIRINGS.items():
            iv2 = getattr(result, kind).get(key)
            if iv2 is not None:
                line += f"; {label} {iv2.estimate:+.4g} [{iv2.lo:+.4g}, {iv2.hi:+.4g}] over {iv2.n} runs"
        typer.echo(line)
    for f in result.findings:
        typer.echo(f"warning: {escape(f['detail'])}")
    for n in result.notes:
        typer.echo(f"note: {escape(n)}", err=True)
    typer.echo(f"wrote {escape(out)}")


def _plain(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj.isoformat() if hasattr(obj, "isoformat") else obj
