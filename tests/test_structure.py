"""The shared pieces the refactor of issue 10 introduced: one role-flag list, one format tuple,
the excitation as a registered controller, the aligned-parquet reader in the library."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from fieldkit.cli import app
from fieldkit.cli.common import ROLE_FLAGS
from fieldkit.control.excitation import excitation_signal
from fieldkit.control.registry import make_controller
from fieldkit.errors import ConfigError, RecordingError
from fieldkit.io import layout
from fieldkit.io.export import read_aligned
from fieldkit.io.readers.raw import OPENERS
from fieldkit.io.writers import FORMATS


def _flags(command: str) -> set[str]:
    import re

    res = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "200", "NO_COLOR": "1"})
    assert res.exit_code == 0, res.output
    return set(re.findall(r"(--[a-z][a-z-]*)", res.output))


def test_import_and_identify_share_the_role_flags() -> None:
    imp, ident = _flags("import"), _flags("identify")
    roles = {f"--{r}" for r in ROLE_FLAGS}
    assert roles <= imp
    assert {"--odom", "--pose", "--twist", "--thrust"} <= ident and "--imu" not in ident
    assert "--roles" not in imp | ident  # the collected dict is not itself a flag


def test_one_format_tuple_for_writers_readers_and_cli() -> None:
    assert FORMATS is layout.FORMATS
    assert set(OPENERS) == set(FORMATS)
    res = CliRunner().invoke(app, ["simulate", "--format", "rosbag3"])
    assert res.exit_code != 0 and "choose one of: rosbag2-mcap, rosbag2-sqlite3, ros1, mcap" in str(res.exception)


def test_excitation_is_a_registered_controller() -> None:
    ctrl = make_controller("excitation", duration_s=20.0, seed=4)
    t, f = excitation_signal(20.0, 0.1, seed=4)
    assert ctrl.name == "excitation"
    for k in (0, 57, 199):  # a thrust program held between its samples, whatever the state
        got, _info = ctrl.step(float(t[k]) + 0.05, np.full(6, 3.0), None)
        np.testing.assert_array_equal(got, f[k])
    with pytest.raises(ConfigError, match="positive duration_s"):
        make_controller("excitation")
    with pytest.raises(ConfigError, match="do not apply to 'excitation'"):
        make_controller("excitation", duration_s=5.0, cbf_norm="acceleration")


def test_read_aligned_rebuilds_state_and_thrust(tmp_path) -> None:
    t = np.arange(5) * 0.1
    df = pd.DataFrame({"t_s": t, "u": t, "v": -t, "r": 2 * t, "f1": 1.0, "f2": 2.0, "f3": 3.0, "f4": 4.0,
                       "valid": True})
    df.to_parquet(tmp_path / "aligned.parquet")
    rec = read_aligned(tmp_path / "aligned.parquet")
    assert list(rec.state.columns) == ["u", "v", "r"] and list(rec.thrust.columns) == ["f1", "f2", "f3", "f4"]
    np.testing.assert_array_equal(rec.t_s, t)
    np.testing.assert_array_equal(rec.thrust["f3"], 3.0)
    df.drop(columns=["f2"]).to_parquet(tmp_path / "bad.parquet")
    with pytest.raises(RecordingError, match="lacks column"):
        read_aligned(tmp_path / "bad.parquet")
