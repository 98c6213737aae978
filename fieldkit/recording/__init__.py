"""The shared data type (floor 1): :class:`~fieldkit.recording.recording.Recording` and what travels with it.

- :mod:`.recording` — the :class:`Recording` every stage shares (tables, metadata, findings);
- :mod:`.align` — its uniform-timebase view (``Recording.aligned()``);
- :mod:`.columns` — the column names of its tables; :mod:`.findings` — :class:`Finding`.

It lives below ``io``, ``sim``, ``metrics``, ``sysid`` and ``replay``, which
all hand it around, so none of them depends on another for the type.
:mod:`.columns` and :mod:`.findings` import nothing but the standard
library (the byte readers report findings without pandas).
"""
