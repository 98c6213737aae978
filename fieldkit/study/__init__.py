"""Studies over many simulated runs (floor 4, beside ``replay``): the sweep and the paper's reproduction.

- :mod:`.sweep` — the disturbance-scale sweep (:func:`~fieldkit.study.sweep.run_sweep`),
  its tasks (:mod:`.sweep_tasks`, stored one file per run) and its summary
  (:mod:`.sweep_summary`: paired differences with bootstrap intervals);
- :mod:`.paper` — ``fieldkit reproduce``: the paper's single run and sweep, side by side with its numbers;
- :mod:`.executor` — where the runs go: in process, local processes, or a Dask scheduler
  (the only module that imports dask); :mod:`.beside` — work handed to an executor while this process
  goes on.

Nothing here imports the counterfactual replay (:mod:`fieldkit.replay`), which uses the executor.
"""
