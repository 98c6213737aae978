"""The registry builds every controller: one name check, the settings file read once, one thrust bound.

The bound of a ``[nmpc] f_max`` override reaches the CBF filter as well as the
NMPC inside it: before the registry resolved it once, the MPC capped its
thrust at 2 N while the filter around it kept the boat's 6 N and commanded
3.6 N at scale 2.5.
"""

from __future__ import annotations

import numpy as np
import pytest

from fieldkit.control.registry import check_controller_names, make_controller, read_controller_config
from fieldkit.errors import ConfigError
from fieldkit.sim import get_scenario, scenario_controller, simulate


@pytest.mark.parametrize("name", ["mpc", "mpc-cbf"])
def test_nmpc_f_max_bounds_the_thrust_of_nmpc_and_cbf_filter(tmp_path, name):
    config = tmp_path / "controller.toml"
    config.write_text("[nmpc]\nf_max = 2\n")
    scenario = get_scenario("paper", 2.5)
    ctrl = scenario_controller(name, scenario=scenario, config=config)
    rec = simulate(ctrl, scenario, duration_s=40.0, seed=0)
    thrust = rec.table("thrust")[["f1", "f2", "f3", "f4"]].to_numpy(float)
    peak = float(np.abs(thrust).max())
    assert peak <= 2.0 + 1e-6, f"{name} commanded {peak:.3f} N with [nmpc] f_max = 2"
    assert peak > 1.9  # the bound is reached at scale 2.5: the run says something about it


def test_thrust_bound_is_the_boats_without_override():
    ctrl = make_controller("mpc-cbf")
    assert ctrl.f_max == ctrl.inner.f_max == 6.0


def test_controller_names_checked_once():
    assert check_controller_names("mpc, mpc-cbf,mpc") == ("mpc", "mpc-cbf")
    assert check_controller_names(["mpc-stiff", " mpc "]) == ("mpc-stiff", "mpc")
    with pytest.raises(ConfigError, match="unknown controller 'pid'; choose from: baseline, mpc"):
        check_controller_names("mpc,pid")
    with pytest.raises(ConfigError, match="no controller given; choose from: baseline"):
        check_controller_names(" , ")


def test_settings_file_tables_checked(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[nmpc]\nhorizon = 20\n[mpc]\nq = 1\n")
    with pytest.raises(ConfigError, match=r"unknown table\(s\) mpc; allowed: \[nmpc\], \[cbf\]"):
        read_controller_config(path)
    path.write_text("[nmpc]\nhorizon = 20\n")
    assert read_controller_config(path) == {"nmpc": {"horizon": 20}}
    with pytest.raises(ConfigError, match="apply to the NMPC controllers, not to 'baseline'"):
        make_controller("baseline", config=path)
