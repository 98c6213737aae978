"""``write_result_rrd``: the ``.rrd`` of a result folder without its pages, the same as ``render_report`` writes."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from fieldkit.errors import ConfigError

PAPER_RUN = Path(__file__).resolve().parents[1] / "recordings" / "paper_run"


def _read(path: Path) -> pd.DataFrame:
    from rerun.chunk import RrdReader

    return RrdReader(str(path)).stream().collect().reader(index="bag_time").to_pandas()


def test_the_rrd_of_a_replay_folder_equals_the_one_the_report_writes(tmp_path):
    from fieldkit.io import open_recording
    from fieldkit.replay import replay
    from fieldkit.report import render_report, write_result_rrd

    folder = replay(open_recording(PAPER_RUN).window(0.0, 12.0), ["mpc-cbf"]).save(tmp_path / "replay")
    files = render_report(folder, tmp_path / "report", rrd=tmp_path / "report.rrd", command="fieldkit replay")
    alone = write_result_rrd(folder, tmp_path / "alone.rrd", command="fieldkit replay")
    assert files.rrd == tmp_path / "report.rrd" and alone == tmp_path / "alone.rrd"
    a, b = _read(files.rrd), _read(alone)
    assert len(a) > 100 and any("closure" in c for c in a.columns) and any("mpc-cbf" in c for c in a.columns)
    pd.testing.assert_frame_equal(a, b)


def test_a_result_without_trajectories_has_no_rrd(tmp_path):
    from fieldkit.io import open_recording
    from fieldkit.report import write_result_rrd
    from fieldkit.sysid import identify

    fit = identify(open_recording([PAPER_RUN.parent / "excitation_run.mcap"]))
    fit.save(tmp_path / "identified.toml", source="excitation_run.mcap")
    with pytest.raises(ConfigError, match="holds no trajectories"):
        write_result_rrd(tmp_path / "identified.toml", tmp_path / "x.rrd")
    assert not (tmp_path / "x.rrd").exists()
