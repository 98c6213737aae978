"""A small seeded synthetic campaign for the catalog tests: six 30-s tracking runs over two days.

Written once per test session by :func:`fieldkit.catalog.synthetic.make_campaign` (real bags of the four
formats, one truncated MCAP, one rosbag2 recording split into two storage files, runs without thrust), with
the truth of every run (both controllers simulated on its water) in ``campaign.json``.
"""

from __future__ import annotations

from pathlib import Path

from fieldkit.catalog.synthetic import CampaignSpec, make_campaign

#: Seed chosen so both controllers fly, one run lacks thrust, one MCAP is truncated and one rosbag2 is split.
SPEC = CampaignSpec(runs=6, days=2, duration_s=30.0, seed=4, ident_every=0, no_thrust_every=5)


def write(root: Path) -> tuple[Path, dict]:
    out = root / "campaign"
    manifest = make_campaign(out, SPEC)
    return out, manifest


def shared(tmp_path_factory) -> tuple[Path, dict]:
    """The session's one campaign (written on first use under the session's base folder; ``campaign.json``,
    written last, marks it complete), shared by the test modules without any module-level state."""
    import json

    root = tmp_path_factory.getbasetemp() / "shared-campaign"
    folder = root / "campaign"
    if not (folder / "campaign.json").is_file():
        import shutil

        shutil.rmtree(root, ignore_errors=True)
        root.mkdir()
        return write(root)
    return folder, json.loads((folder / "campaign.json").read_text())


def shared_catalog(tmp_path_factory) -> Path:
    """A catalog of the shared campaign, added in this process once per session (a marker file says it is done)."""
    from fieldkit.catalog.db import add_runs

    folder, manifest = shared(tmp_path_factory)
    db = folder.parent / "catalog" / "trials.duckdb"
    done = db.with_suffix(".done")
    if not done.exists():
        import shutil

        shutil.rmtree(db.parent, ignore_errors=True)
        db.parent.mkdir()
        add_runs(run_paths(folder, manifest), db, workers=1)
        done.touch()
    return db


def run_paths(folder: Path, manifest: dict) -> list[Path]:
    """The recordings of the campaign, in plan order (a file or a folder each)."""
    paths = []
    for run in manifest["runs"]:
        hits = [p for p in folder.iterdir() if p.name.split(".")[0] == run["name"]]
        assert len(hits) == 1, run["name"]
        paths.append(hits[0])
    return paths
