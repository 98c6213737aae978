"""``fieldkit campaign`` as a library call: select the runs, compare, and write the report and the ``.rrd``.

Above :mod:`fieldkit.catalog.campaign` (the statistics) and
:mod:`fieldkit.catalog.campaign_report` (the pages), so imports run one way.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from fieldkit.catalog.campaign import CampaignResult, compare_campaign

__all__ = ["run_campaign"]


def run_campaign(catalog: str | Path, controllers: tuple[str, str], out: str | Path, *, where: str | None = None,
                 trend: bool = False, seed: int = 0, truth: Mapping[str, float] | None = None,
                 counterfactual: bool = False, workers: int | None = 1, scheduler: str | None = None
                 ) -> CampaignResult:
    """Compare ``controllers`` over the catalog's latest runs (filtered by the SQL ``where``) and write ``out``.

    ``out`` receives the report (``report.html``, ``report.md``, ``report.json``,
    ``figures/``) and ``campaign.rrd``, every run under its own entity path
    ``map/<controller>/<run_id>``. ``truth`` (a synthetic campaign's true effect)
    is shown beside the estimates. With ``counterfactual``, every compared run that logged thrust is replayed
    under the other controller (on ``workers`` processes or the Dask ``scheduler``) and the paired differences
    are added: counterfactual vs closure replay, and observed vs replay (:mod:`fieldkit.catalog.counterfactual`).
    """
    from fieldkit.catalog.campaign_report import campaign_report
    from fieldkit.catalog.db import list_runs, run_folder
    from fieldkit.report.recording_report import read_import_dir
    from fieldkit.report.render import write_report
    from fieldkit.viz.rrd import write_rrd

    catalog, out = Path(catalog), Path(out)
    rows = list_runs(catalog, where)
    result = compare_campaign(rows, controllers, seed=seed, trend=trend, where=where)
    if counterfactual:
        from fieldkit.catalog.counterfactual import replay_counterfactuals

        cf = replay_counterfactuals(result.runs, controllers, catalog, workers=workers, scheduler=scheduler)
        result = compare_campaign(rows, controllers, seed=seed, trend=trend, where=where, counterfactuals=cf)
    recs = {}
    for r in result.runs:
        folder = run_folder(catalog, r["import_dir"])
        if folder is not None:
            recs[r["run_id"]] = read_import_dir(folder)[0]
    write_report(campaign_report(result, recs, str(catalog), truth), out)
    controller_of = {r["run_id"]: r["controller"] for r in result.runs}
    if recs:
        write_rrd(out / "campaign.rrd", {f"{controller_of[k]}/{k}": v for k, v in recs.items()},
                  name=f"campaign {controllers[1]} vs {controllers[0]}", source=str(catalog),
                  command="fieldkit campaign")
    return result

