"""The settings a controller logs on its info topic (``/controller/info``), read back safely.

fieldkit's controllers log, in the first message of ``/controller/info``, a
``settings`` key-value: a JSON object with ``nmpc`` and ``cbf`` tables (the
NMPC weights, the tube filter's c, k, w̄, barrier). A replay takes them as
the deployed controller's settings when the user gives no controller config
(:mod:`fieldkit.replay.deployed`). The text comes from a recording, so it is
size-capped, depth-checked and never evaluated; the values are validated
later by the settings classes.
"""

from __future__ import annotations

import json
from typing import Any

from fieldkit.errors import ConfigError

__all__ = ["parse_controller_settings", "MAX_SETTINGS_CHARS"]

#: Longest settings text read from a recording.
MAX_SETTINGS_CHARS = 65536
_TABLES = ("nmpc", "cbf")


def parse_controller_settings(text: str) -> dict[str, dict[str, Any]]:
    """The ``settings`` entry of a controller-info message: ``{"nmpc": {...}, "cbf": {...}}`` (checked).

    Raises:
        ConfigError: Too long, not JSON, or not an object of those tables.
    """
    data: Any = None
    if len(text) <= MAX_SETTINGS_CHARS:
        try:
            data = json.loads(text)
        except (ValueError, RecursionError):
            data = None
    if not isinstance(data, dict) or not set(data) <= set(_TABLES) or \
            not all(isinstance(v, dict) for v in data.values()):
        raise ConfigError("the recording's controller settings are not a JSON object with nmpc/cbf tables")
    return {k: dict(v) for k, v in data.items()}
