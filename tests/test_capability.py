"""What a recording can answer, said before any analysis runs: ``inspect``, ``import`` and ``map`` end with the
capability table, on real bags (the third-party Jackal bag, bags written here with rosbags and fieldkit's writer);
``replay`` accepts an import folder as ``identify`` and ``report`` do."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from bagkit import RCOUT_MSG, Msgs, store, write_bag

from fieldkit.cli import main

JACKAL = Path(__file__).parent / "data" / "real" / "robot_localization_jackal_test2.bag"
T0 = 1_781_510_400 * 10**9


def run(capsys, *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def rows(table: list[dict]) -> dict[str, dict]:
    return {r["name"]: r for r in table}


def test_a_real_bag_without_thrust_says_identification_no_with_the_fix_before_identify(capsys, tmp_path):
    code, out, err = run(capsys, "inspect", JACKAL, "--json")
    assert code == 0, err
    caps = rows(json.loads(out)["capabilities"])
    assert list(caps) == ["audit", "trajectory metrics", "identification", "open-loop replay", "closed-loop replay",
                          "report"]
    ident = caps["identification"]
    assert ident["ok"] is False and ident["detail"] == "no thrust topic"
    assert "`--thrust TOPIC`" in ident["fix"] and "`[thrust]` table in `--mapping`" in ident["fix"]
    assert caps["trajectory metrics"]["ok"] is False and "`--reference TOPIC`" in caps["trajectory metrics"]["fix"]
    assert caps["closed-loop replay"]["ok"] is False and caps["audit"]["ok"] and caps["report"]["ok"]
    # the table a person reads: one row per analysis, the fix on the identification row
    code, text, _ = run(capsys, "inspect", JACKAL)
    assert code == 0 and "What this recording can answer" in text
    line = next(ln for ln in text.splitlines() if "identification" in ln)
    assert " no " in line and "no thrust topic; map one with `--thrust TOPIC`" in line
    # the import says the same, in its JSON and in audit.json
    code, out, err = run(capsys, "import", JACKAL, "--out", tmp_path / "imp", "--json")
    assert code == 0, err
    saved = json.loads((tmp_path / "imp" / "audit.json").read_text())["capabilities"]
    assert saved == json.loads(out)["capabilities"] and rows(saved)["identification"] == ident
    # and identify on that import points at the same fix
    code, _, err = run(capsys, "identify", tmp_path / "imp", "--out", tmp_path / "p.toml")
    assert code == 2 and "import again with `--thrust TOPIC`" in err and err.count("\n") == 1


def _pwm_bag(tmp_path: Path) -> Path:
    """60 s of a moving boat (odometry with a varying twist) and its thrusters as PWM on RCOut, no reference."""
    ts = store(False, {"mavros_msgs/msg/RCOut": RCOUT_MSG})
    mk = Msgs(ts, False)
    t = np.arange(300) * 0.2
    stamps = T0 + np.rint(t * 1e9).astype(np.int64)
    u, v, r = 0.5 + 0.3 * np.sin(0.3 * t), 0.1 * np.sin(0.5 * t), 0.2 * np.cos(0.2 * t)
    psi = np.cumsum(r) * 0.2
    x, y = np.cumsum(u * np.cos(psi)) * 0.2, np.cumsum(u * np.sin(psi)) * 0.2
    pwm = np.column_stack([1500 + 300 * np.sin(0.4 * t + k) for k in range(8)]).round().astype(np.uint16)
    return write_bag(tmp_path / "pwm", ts, [
        ("/mavros/odometry/in", "nav_msgs/msg/Odometry",
         [(int(k), mk.odometry(int(k), x[i], y[i], psi[i], u[i], v[i], r[i])) for i, k in enumerate(stamps)]),
        ("/mavros/rc/out", "mavros_msgs/msg/RCOut", [(int(k), mk.rcout(int(k), p)) for k, p in zip(stamps, pwm)])],
        False)


def test_with_thrust_mapped_identification_says_yes(capsys, tmp_path):
    bag = _pwm_bag(tmp_path)
    code, out, err = run(capsys, "inspect", bag, "--json")
    assert code == 0, err
    ident = rows(json.loads(out)["capabilities"])["identification"]
    # PWM is never guessed as thrust (it needs a curve): the table names the topic that may be it
    assert ident["ok"] is False and "/mavros/rc/out (mavros_msgs/msg/RCOut) may be the thrust" in ident["detail"]
    assert "`--thrust /mavros/rc/out`" in ident["fix"]
    mapping = tmp_path / "mapping.toml"
    mapping.write_text('[thrust]\ntopic = "/mavros/rc/out"\nchannels = [0, 1, 2, 3]\n'
                       "pwm = [[1100, -6.0], [1500, 0.0], [1900, 6.0]]\n")
    code, out, err = run(capsys, "import", bag, "--out", tmp_path / "imp", "--mapping", mapping, "--json")
    assert code == 0, err
    caps = rows(json.loads(out)["capabilities"])
    assert caps["identification"]["ok"] is True and caps["identification"]["fix"] == ""
    # still no reference: the replays and the tracking metrics say so, and only that
    for name in ("trajectory metrics", "open-loop replay", "closed-loop replay"):
        assert caps[name]["ok"] is False and caps[name]["detail"] == "no reference topic", name


def test_map_writes_commented_stubs_for_the_roles_it_found_no_topic_for(capsys, tmp_path):
    out = tmp_path / "mapping.toml"
    code, text, err = run(capsys, "map", JACKAL, "--out", out)
    assert code == 0, err
    assert "identification" in text and "no thrust topic" in text             # the table after "wrote"
    written = out.read_text()
    data = tomllib.loads(written)
    assert set(data) == {"frame", "time", "odom", "imu"}                        # the stubs stay comments
    assert "# [thrust]\n# topic = " in written and "# [reference]\n# topic = " in written
    assert "# identification: no: no thrust topic; map one with `--thrust TOPIC`" in written
    # uncommented, the thrust stub is a table the mapping loader reads
    lines = written.splitlines()
    at = lines.index("# [thrust]")
    stub = [ln.removeprefix("# ") for ln in lines[at:at + 3]]
    from fieldkit.io.mapping import load_mapping

    (tmp_path / "stub.toml").write_text("\n".join(stub) + "\n")
    spec = load_mapping(tmp_path / "stub.toml").get("thrust")
    assert spec.topic == "/your/thrusters" and spec.channels == (0, 1, 2, 3)


@pytest.fixture(scope="module")
def logged_bag(tmp_path_factory):
    """A 12 s MPC run in calm water, written as a real rosbag2-MCAP bag by fieldkit's writer."""
    from fieldkit.control import make_controller
    from fieldkit.io import write_recording
    from fieldkit.sim import get_scenario, simulate

    rec = simulate(make_controller("mpc"), get_scenario("calm"), duration_s=12.0, seed=3)
    return write_recording(rec, tmp_path_factory.mktemp("bag") / "run", seed=3)


def test_replay_accepts_an_import_folder_and_gives_the_bags_answer(capsys, tmp_path, logged_bag):
    code, out, err = run(capsys, "import", logged_bag, "--out", tmp_path / "imp", "--json")
    assert code == 0, err
    caps = rows(json.loads(out)["capabilities"])
    assert caps["closed-loop replay"]["ok"] and "closure replay of mpc" in caps["closed-loop replay"]["detail"]
    assert caps["identification"]["ok"] is False and "s long; the default fit needs 50 s" in caps["identification"]["detail"]
    results = {}
    for name, src in (("bag", logged_bag), ("import", tmp_path / "imp")):
        code, out, err = run(capsys, "replay", src, "--controllers", "mpc", "--mode", "open-loop", "--no-bags",
                             "--out", tmp_path / f"r_{name}", "--json")
        assert code == 0, err
        results[name] = json.loads(out)
    assert results["import"]["runs"] == results["bag"]["runs"]
    assert results["import"]["logged_controller"] == results["bag"]["logged_controller"] == "mpc"
    code, _, err = run(capsys, "replay", tmp_path / "imp", "--mapping", tmp_path / "m.toml", "--out",
                       tmp_path / "r_bad")
    assert code == 2 and "is an import folder, already mapped" in err and err.count("\n") == 1
