"""The folder of fieldkit's caches: compiled casadi functions, parsed message definitions.

In order: ``$FIELDKIT_CACHE_DIR``, ``$XDG_CACHE_HOME/fieldkit``, ``~/.cache/fieldkit``. A module of
its own (no imports beyond the standard library), so that reading a recording can find its cached
definitions without loading the compiler plumbing.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir"]


def cache_dir() -> Path:
    """Where fieldkit's caches live (created by the first one written)."""
    env = os.environ.get("FIELDKIT_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "fieldkit"
