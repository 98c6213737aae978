"""Helpers shared by the commands: output checks, JSON printing, progress."""

from __future__ import annotations

import json
import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from fieldkit.errors import ConfigError

__all__ = ["check_writable", "print_json", "progress_after", "topic_mapping"]


def check_writable(path: Path) -> Path:
    """Fail before any work if ``path`` cannot be created."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"cannot write {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"cannot write {path}: directory {parent} is not writable")
    if path.is_dir() and any(path.iterdir()):
        raise ConfigError(f"cannot write {path}: it is a non-empty directory")
    return path


def print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False, default=float)
    sys.stdout.write("\n")


@contextmanager
def progress_after(description: str, delay_s: float = 1.0, enabled: bool = True):
    """Yield a ``callback(fraction)`` that shows a progress bar once work has taken ``delay_s``.

    Only on an interactive terminal: piped or logged output stays clean.
    """
    enabled = enabled and sys.stderr.isatty()
    start = time.perf_counter()
    state: dict = {}

    def callback(fraction: float) -> None:
        if not enabled:
            return
        if "bar" not in state:
            if time.perf_counter() - start < delay_s:
                return
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TimeRemainingColumn

            bar = Progress("[progress.description]{task.description}", BarColumn(), "{task.percentage:>3.0f}%",
                           TimeRemainingColumn(), console=Console(stderr=True), transient=True)
            bar.start()
            state["bar"], state["task"] = bar, bar.add_task(description, total=1.0)
        state["bar"].update(state["task"], completed=fraction)

    try:
        yield callback
    finally:
        if "bar" in state:
            state["bar"].stop()


def topic_mapping(path: Path | None = None, **roles: str | None):
    """The mapping file at ``path`` (or none) with single roles overridden by CLI flags (``odom=...``)."""
    from fieldkit.io.mapping import TopicMapping, load_mapping

    base = load_mapping(path) if path else TopicMapping()
    return base.with_overrides(**roles)
