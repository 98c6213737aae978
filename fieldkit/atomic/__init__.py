"""The ground floor of every output (floor 0): atomic writes, temporaries and the output-target check.

- :mod:`.store` — files and folders that are never half-written (a temporary
  renamed or swapped into place), the input/output check;
- :mod:`.temporaries` — the temporaries' names, the stale ones a killed process
  left, a previous result an interrupted swap hid;
- :mod:`.owner` — which existing path fieldkit may replace (its own outputs
  only), and the one "cannot write X: ..." message;
- :mod:`.fsops` — the atomic exchange, fsync and the umask's modes.

It imports nothing from fieldkit but :mod:`fieldkit.errors` and
:mod:`fieldkit.jsonutil`, so ``config`` and every wing can write through it.
"""
