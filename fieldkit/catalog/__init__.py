"""A catalog of field trials (DuckDB) and the comparison of controllers across a campaign.

- :mod:`fieldkit.catalog.measure`: what one run contributes (import, audit, metrics, water, parameters);
- :mod:`fieldkit.catalog.db`: the ``.duckdb`` file: add runs in parallel, list, read-only queries;
- :mod:`fieldkit.catalog.campaign`: the field comparison across runs and the parameters' trends;
- :mod:`fieldkit.catalog.outputs`: ``fieldkit campaign`` as a call (selection, comparison, report, ``.rrd``);
- :mod:`fieldkit.catalog.synthetic`: a synthetic campaign with known answers.

Only this package imports duckdb, lazily (inside functions).
"""

__all__: list[str] = []
