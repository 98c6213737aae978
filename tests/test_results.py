"""Typed results: every kind round-trips save -> load -> equal through the one loader, and a result of an
unknown or newer format version is one clear error (never a half-read result)."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from fieldkit.errors import FieldkitError, RecordingError
from fieldkit.results.files import write_result
from fieldkit.results.types import (
    RESULT_TYPES,
    RESULT_VERSION,
    DemoSummary,
    IdentifySummary,
    ImportSummary,
    ReplaySummary,
    ReproduceSummary,
    SweepSummary,
    load_result,
)

ROW = {"scale": 1.5, "seed": 0, "disturbance_seed": 123, "controller": "mpc", "mae_m": 0.3, "effort_n": 99.5,
       "relaxed_steps": 0, "steps": 1000, "error": None}
EXAMPLES = {
    "import": ImportSummary(extra={"source": "paper_run.mcap"}),
    "identify": IdentifySummary(params="identified.toml"),
    "replay": ReplaySummary(mode="closed-loop", source="run.mcap", logged_controller="mpc",
                            controllers=["mpc-cbf"], runs={"closure": {"mae_m": 0.21}, "mpc-cbf": {"mae_m": 0.16}},
                            differences={"mpc-cbf": {"mae_pct": -23.8, "band95": [-30.0, -17.5],
                                                     "verdict": "resolved"}},
                            closure_error_m=0.012, disturbance_rms_error=None, params="identified.toml",
                            ensemble=8, t_start_s=15.0,
                            extra={"w_bar_mode": "deployed", "trust": {"closure_limit_m": 0.05, "reasons": []}}),
    "sweep": SweepSummary(rows=[ROW, {**ROW, "controller": "mpc-cbf", "mae_m": 0.25}],
                          summary={"mpc-cbf": {"mae_pct": -16.7}}, scales=[1.5], seeds=[0],
                          controllers=["mpc", "mpc-cbf"], duration_s=100.0, scenario="paper", t_start_s=0.0,
                          params={"m11": 12.0}, tasks=2, resumed=1,
                          rejected_task_files=[{"task_id": "mpc_scale1.5_seed0", "reason": "2 rows"}]),
    "reproduce": ReproduceSummary(single={"mpc": {"mae_m": 0.27}}, single_seeds={"mpc": [{"seed": 0}]},
                                  single_settings={"scale": 1.0, "seed": 0}, sweep={"mpc-cbf": {"mae_pct": -17.8}},
                                  sweep_settings={"scales": [0.7, 2.5]}, table=[["single MAE", 0.27, 0.26]],
                                  quick=True),
    "demo": DemoSummary(parts={"import": "paper_run", "identify": "identified.toml", "replay": "replay"},
                        identify_recording="recordings/excitation_run.mcap",
                        inspect={"format": "rosbag2-mcap", "message_count": 4000, "topics": 5},
                        replay={"closure_error_m": 0.01}),
}


def test_every_kind_has_a_type_and_an_example() -> None:
    assert set(RESULT_TYPES) == set(EXAMPLES) == {"import", "identify", "replay", "sweep", "reproduce", "demo"}


@pytest.mark.parametrize("kind", sorted(EXAMPLES))
def test_result_round_trips_through_its_folder(tmp_path, kind: str) -> None:
    result = EXAMPLES[kind]
    result.save(tmp_path)
    on_disk = json.loads((tmp_path / "result.json").read_text())
    assert on_disk["kind"] == kind and on_disk["version"] == RESULT_VERSION
    assert {k: v for k, v in on_disk.items() if k not in ("kind", "version", "fieldkit_version")} == result.to_dict()
    loaded = load_result(tmp_path)
    assert type(loaded) is type(result) and loaded == result
    assert type(result).load(tmp_path) == result


def test_to_dict_keeps_the_keys_the_commands_wrote() -> None:
    replay = EXAMPLES["replay"].to_dict()
    assert {"closure_error_m", "runs", "differences", "mode", "controllers", "w_bar_mode", "trust"} <= set(replay)
    assert "kind" not in replay and "version" not in replay
    again = ReplaySummary.from_dict(replay)
    assert again.extra == {"w_bar_mode": "deployed", "trust": {"closure_limit_m": 0.05, "reasons": []}}
    assert replace(again, fieldkit_version=EXAMPLES["replay"].fieldkit_version) == EXAMPLES["replay"]


def test_the_keys_the_report_reads_beyond_the_typed_fields_are_attributes_that_stay_in_extra() -> None:
    """``trust`` and ``stand_in`` of a replay, ``t_start_s`` of a reproduction: read as attributes by the report,
    written back exactly as the file had them (no key added when the file has none)."""
    replay = EXAMPLES["replay"]
    assert replay.trust == {"closure_limit_m": 0.05, "reasons": []} and replay.stand_in is None
    bare = ReplaySummary.from_dict({"mode": "open-loop"})
    assert bare.trust is None and not {"trust", "stand_in"} & set(bare.to_dict())
    stand_in = ReplaySummary.from_dict({"stand_in": True})
    assert stand_in.stand_in is True and stand_in.to_dict()["stand_in"] is True
    reproduce = ReproduceSummary.from_dict({"t_start_s": 15.0})
    assert reproduce.t_start_s == 15.0 and reproduce.to_dict()["t_start_s"] == 15.0
    assert ReproduceSummary().t_start_s is None and "t_start_s" not in ReproduceSummary().to_dict()


def test_a_result_written_before_versions_is_version_1(tmp_path) -> None:
    write_result(tmp_path, "sweep", {"rows": [ROW], "tasks": 1})
    loaded = load_result(tmp_path)
    assert isinstance(loaded, SweepSummary) and loaded.version == 1 and loaded.rows == [ROW] and loaded.tasks == 1


@pytest.mark.parametrize("version", [RESULT_VERSION + 1, 0, "2", True, None])
def test_a_newer_or_unknown_version_is_one_clear_error(tmp_path, version) -> None:
    write_result(tmp_path, "replay", {"version": version, "mode": "closed-loop"})
    with pytest.raises(RecordingError, match=rf"a replay result of format version {version!r}; this fieldkit "
                                             rf"reads versions 1 to {RESULT_VERSION}: upgrade fieldkit") as err:
        load_result(tmp_path)
    assert isinstance(err.value, FieldkitError) and "\n" not in str(err.value)


def test_an_unknown_kind_or_the_wrong_kind_is_refused(tmp_path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "result.json").write_text(json.dumps({"kind": "forecast", "version": 1}))
    with pytest.raises(RecordingError, match="does not say which fieldkit command wrote it"):
        load_result(tmp_path / "a")
    EXAMPLES["sweep"].save(tmp_path)
    with pytest.raises(RecordingError, match="holds a 'sweep' result, not a 'replay' result"):
        ReplaySummary.load(tmp_path)


def test_an_import_folder_is_an_import_result(tmp_path) -> None:
    (tmp_path / "audit.json").write_text("{}")
    assert load_result(tmp_path) == ImportSummary(fieldkit_version=load_result(tmp_path).fieldkit_version)
    with pytest.raises(RecordingError, match="is not a fieldkit result folder"):
        load_result(tmp_path / "missing")
