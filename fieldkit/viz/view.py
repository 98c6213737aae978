"""Open a ``.rrd`` in the Rerun viewer when this machine can show one; otherwise say how to open it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from fieldkit.errors import ConfigError

__all__ = ["ViewResult", "open_viewer", "rerun_executable"]


@dataclass(frozen=True)
class ViewResult:
    """Whether a viewer was started, and the line to tell the user."""

    spawned: bool
    message: str
    pid: int | None = None


def rerun_executable() -> str | None:
    """The ``rerun`` command installed with rerun-sdk (beside this Python first, then on PATH)."""
    beside = Path(sys.executable).with_name("rerun")
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which("rerun")


def _has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_viewer(path: str | Path, spawn: bool = True) -> ViewResult:
    """Start ``rerun PATH`` detached when a display and the viewer exist, else explain how to open the file.

    Raises:
        ConfigError: ``path`` is not an existing ``.rrd`` file.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path} does not exist (fieldkit report and fieldkit demo write .rrd recordings)")
    if path.suffix != ".rrd":
        raise ConfigError(f"{path} is not a Rerun recording (.rrd)")
    exe = rerun_executable()
    how = (f"open it with `rerun {path}` on a machine with a display, or drag it into the web viewer "
           "(https://rerun.io/viewer, version 0.41)")
    if not spawn:
        return ViewResult(False, f"{path}: {how}")
    if exe is None:
        return ViewResult(False, f"the Rerun viewer is not installed here (pip install rerun-sdk); {how}")
    if not _has_display():
        return ViewResult(False, f"no display for the Rerun viewer here; {how}")
    proc = subprocess.Popen([exe, str(path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    return ViewResult(True, f"opened {path} in the Rerun viewer (pid {proc.pid})", proc.pid)
