"""``fieldkit map``: a commented mapping that ``import --mapping`` accepts unchanged, same tables as the guess."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from bagkit import Msgs, store, write_bag
from bags import boat_truth, odom_of_truth, write_any

from fieldkit.cli import main

T0 = 1_781_510_400 * 10**9
FIXTURES = [Path(__file__).parent / "data" / "real", Path("/work/shared/fixtures/real"),
            Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "real"]
REAL = sorted({p.resolve(): p for d in FIXTURES if d.is_dir() for p in d.iterdir() if p.name != "README.md"}.values())


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def round_trip(capsys, path: Path, tmp: Path) -> str:
    """map -> import --mapping vs import (guess): identical aligned tables, or the same error."""
    mapping = tmp / "mapping.toml"
    code, _, err = run(capsys, "map", str(path), "--out", str(mapping))
    assert code == 0, err
    text = mapping.read_text()
    tomllib.loads(text)  # valid TOML
    guessed = run(capsys, "import", str(path), "--out", str(tmp / "guess"))
    mapped = run(capsys, "import", str(path), "--out", str(tmp / "mapped"), "--mapping", str(mapping))
    assert guessed[0] == mapped[0]
    if guessed[0] == 0:
        audit = json.loads((tmp / "guess" / "audit.json").read_text())
        said = {}  # "fieldkit: state u, v, r <- /topic (twist)" -> {"u": "/topic (twist)", ...}
        for line in guessed[2].splitlines():
            if line.startswith("fieldkit: state "):
                cols, src = line.removeprefix("fieldkit: state ").split(" <- ")
                said.update({c: src for c in cols.split(", ")})
        assert said == audit["state_sources"] and set(said) == {"x", "y", "psi", "u", "v", "r"}
        pd.testing.assert_frame_equal(pd.read_parquet(tmp / "guess" / "aligned.parquet"),
                                      pd.read_parquet(tmp / "mapped" / "aligned.parquet"))
        for role in ("state", "imu", "thrust"):
            if (tmp / "guess" / f"{role}.parquet").exists():
                pd.testing.assert_frame_equal(pd.read_parquet(tmp / "guess" / f"{role}.parquet"),
                                              pd.read_parquet(tmp / "mapped" / f"{role}.parquet"))
    else:
        assert guessed[2].splitlines()[-1] == mapped[2].splitlines()[-1].replace("mapped", "guess")
    return text


@pytest.mark.parametrize("path", REAL, ids=lambda p: p.name)
def test_map_round_trip_on_real_fixtures(capsys, tmp_path, path):
    text = round_trip(capsys, path, tmp_path)
    if "jackal" in path.name:
        assert '[odom]\ntopic = "/jackal_velocity_controller/odom"' in text
        assert "#  * /jackal_velocity_controller/odom (nav_msgs/msg/Odometry) score 13:" in text
        assert "# state u, v, r <- /jackal_velocity_controller/odom (twist)" in text


def test_map_of_the_geodetic_trap_names_candidates_and_warnings(capsys, tmp_path):
    truth = boat_truth()
    path = write_any(tmp_path / "b", "rosbag2-mcap", lambda s: [
        odom_of_truth(s, "/odometry/gps", T0, truth, geodetic=True, zero_twist=True)])
    text = round_trip(capsys, path, tmp_path)
    data = tomllib.loads(text)
    assert data["odom"] == {"topic": "/odometry/gps", "position": "geodetic"}
    assert "# warning: geodetic-position: positions hold latitude/longitude in degrees" in text
    assert "# warning: twist-implausible: the twist is exactly zero" in text
    assert "positions look geodetic" in text and "score -8" in text  # 10 + 2 + 1 - 20 - 1


def test_map_json_and_pwm_template(capsys, tmp_path):
    ts = store(False, {"mavros_msgs/msg/RCOut": "std_msgs/Header header\nuint16[] channels\n"})
    mk = Msgs(ts, False)
    stamps = T0 + np.arange(50) * 100_000_000
    bag = write_bag(tmp_path / "rc", ts, [
        ("/mavros/local_position/pose", "geometry_msgs/msg/PoseStamped",
         [(int(t), mk.pose_stamped(int(t), 0.1 * i, 0.0, 0.0)) for i, t in enumerate(stamps)]),
        ("/mavros/rc/out", "mavros_msgs/msg/RCOut", [(int(t), mk.rcout(int(t), [1500] * 8)) for t in stamps])], False)
    code, out, _ = run(capsys, "map", str(bag), "--json")
    rep = json.loads(out)
    assert code == 0 and rep["roles"]["pose"]["topic"] == "/mavros/local_position/pose"
    thrust = rep["candidates"]["thrust"][0]
    assert thrust["topic"] == "/mavros/rc/out" and thrust["score"] < 0 and "pwm curve" in " ".join(thrust["why"])
    code, text, _ = run(capsys, "map", str(bag))
    assert "# [thrust]\n# topic = \"/mavros/rc/out\"\n# channels = [0, 1, 2, 3]" in text
    assert "# pwm = [[1100, -6.0], [1500, 0.0], [1900, 6.0]]" in text
    lines = text.splitlines()
    at = lines.index("# [thrust]")
    end = next(i for i in range(at, len(lines)) if not lines[i].startswith("# "))  # the thrust block only
    uncommented = "\n".join(line.lstrip("# ") if at <= i < end else line for i, line in enumerate(lines))
    data = tomllib.loads(uncommented)
    assert data["thrust"]["pwm"] == [[1100, -6.0], [1500, 0.0], [1900, 6.0]]
