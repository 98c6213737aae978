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


def test_osqp_fast_path_is_checked_for_the_installed_release() -> None:
    """Fails loudly when OSQP changes: a new release must be checked against the private API and listed."""
    import osqp
    import scipy.sparse as sp

    from fieldkit.control import cbf_qp

    version = ".".join(osqp.__version__.split(".")[:2])
    assert version in cbf_qp.FAST_PATH_OSQP, (
        f"OSQP {osqp.__version__} is not in fieldkit.control.cbf_qp.FAST_PATH_OSQP: check that OSQP._solver still "
        "has update_data_vec/update_data_mat/solve/solution/info with the same meaning (tests/test_cbf.py "
        "compares both paths), then add the release")
    solver = osqp.OSQP()
    solver.setup(sp.eye(2, format="csc"), np.zeros(2), sp.eye(2, format="csc"), -np.ones(2), np.ones(2),
                 verbose=False, eps_abs=1e-9, eps_rel=1e-9, polishing=True)
    assert cbf_qp.fast_path_supported(solver)
    # the fast path on a tiny QP with a known answer: min ½|z|² - z·(2, 0.5) s.t. |z_i| <= 1 -> z = (1, 0.5)
    status, z = cbf_qp._update_solve(solver, np.array([-2.0, -0.5]), -np.ones(2), np.ones(2), fast=True)
    assert status == 1 and z is not None
    np.testing.assert_allclose(z, [1.0, 0.5], atol=1e-6)
    status, z = cbf_qp._update_solve(solver, np.array([-2.0, -0.5]), -np.ones(2), np.ones(2), fast=False)
    np.testing.assert_allclose(z, [1.0, 0.5], atol=1e-6)
