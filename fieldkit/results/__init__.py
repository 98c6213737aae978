"""Result folders (floor 1): the ``result.json`` every command writes beside its outputs.

- :mod:`.types` — one frozen dataclass per result kind with ``save`` / ``load`` and a format version,
  and :func:`~fieldkit.results.types.load_result`, the one loader, dispatching on the kind;
- :mod:`.files` — the file itself: written atomically, read bounded and strict, paths kept inside the folder.
"""
