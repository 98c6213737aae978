"""A synthetic field campaign with known answers: the test bed of the catalog and ``fieldkit campaign``.

:func:`make_campaign` writes ``runs`` recordings spread over ``days`` days into
one folder, the way a lab comes back from a trial week:

- tracking runs of the paper scenario (sine reference) under ``mpc`` or
  ``mpc-cbf``, each in its own water (disturbance scale drawn per run); the
  controller that flew is drawn with a probability that rises with the scale
  (rough water was left to the CBF filter), so the raw average of the two
  controllers mixes the controller with the water — the confounding the
  campaign's adjusted comparison has to remove;
- every ``ident_every``-th run an identification run (the excitation
  scenario), the runs that can pin the hydrodynamic parameters down;
- a known drift of the boat: ``d11`` grows by ``d11_drift_per_day`` (relative)
  per day since the first run (hull fouling), every other parameter fixed;
- some tracking runs logged without the thrust topic, one bag truncated (its
  last 40 % cut off, as a recorder that lost power leaves it), one rosbag2
  recording split into two storage files, and the four formats mixed.

The truth is computed, not assumed: for every tracking run both controllers
are simulated on the same water (same seed, scale and parameters; the plants
stepped together by :func:`~fieldkit.sim.simulate_many`) and both runs'
metrics over t ≥ 15 s go into ``campaign.json``, with the true effect (the
mean over runs of the paired difference, mpc-cbf − mpc). The runs of a chunk
are simulated in lockstep, the controllers of one kind batched into one
compiled call per step (:func:`~fieldkit.sim.simulate_many` with ``batch``):
a 200-run campaign is minutes, not the ~20 min of one run at a time.
Everything is seeded: the same arguments write the same bytes.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.errors import ConfigError

__all__ = ["CampaignSpec", "RunPlan", "plan_campaign", "make_campaign", "write_split_rosbag2", "FIELD_WINDOW_S",
           "CAMPAIGN_FILE"]

#: Start of the paper's field window [s] (DESIGN §6).
FIELD_WINDOW_S = 15.0
#: The manifest :func:`make_campaign` writes beside the recordings.
CAMPAIGN_FILE = "campaign.json"
_FORMATS = ("rosbag2-mcap", "mcap", "ros1", "rosbag2-sqlite3")
_SUFFIX = {"ros1": ".bag", "mcap": ".mcap"}
#: Odometry of an RTK-GNSS/INS-grade boat (as the sample recordings): 1 cm white, 1 mm/sqrt(s) drift.
ODOM_NOISE = {"position_std_m": 0.01, "position_walk_m": 0.001, "heading_std_rad": 0.005, "heading_walk_rad": 0.001}
#: Runs simulated together in lockstep by :func:`make_campaign` (both controllers of 32 tracking runs: 64 loops).
CHUNK_RUNS = 32
#: 2026-06-15 08:00 UTC, the first morning of the campaign [ns].
CAMPAIGN_T0_NS = 1_781_510_400 * 1_000_000_000


@dataclass(frozen=True)
class CampaignSpec:
    """What campaign to write.

    Attributes:
        runs: Number of recordings.
        days: Days they are spread over (the runs of a day start 5 min after the previous one ends).
        duration_s: Length of every run [s].
        seed: Seed of every draw (water, controller choice, noise).
        d11_drift_per_day: Relative growth of d11 per day (0.10: +10 %/day); 0 for none.
        ident_every: Every ``ident_every``-th run is an identification run (0: none).
        no_thrust_every: Every ``no_thrust_every``-th tracking run is logged without thrust (0: none).
        scale_range: Range of the per-run disturbance scale (the paper's river is 1).
        truncate: Cut the end off one bag file.
        split: Write one rosbag2 recording as two storage files.
        formats: The formats cycled through.
        controllers: The two controllers of the tracking runs (A, B); B is flown more often on rough water.
    """

    runs: int = 24
    days: int = 3
    duration_s: float = 100.0
    seed: int = 2026
    d11_drift_per_day: float = 0.10
    ident_every: int = 4
    no_thrust_every: int = 7
    scale_range: tuple[float, float] = (0.4, 2.0)
    truncate: bool = True
    split: bool = True
    formats: tuple[str, ...] = _FORMATS
    controllers: tuple[str, str] = ("mpc", "mpc-cbf")

    def __post_init__(self) -> None:
        if self.runs < 1 or self.days < 1:
            raise ConfigError(f"a campaign needs at least one run and one day, got {self.runs} runs, {self.days} days")
        if not (math.isfinite(self.duration_s) and 20.0 <= self.duration_s <= 3600.0):
            raise ConfigError(f"the run length must be in [20, 3600] s, got {self.duration_s}")
        lo, hi = self.scale_range
        if not 0 <= lo <= hi <= 5:
            raise ConfigError(f"the disturbance scale range must satisfy 0 <= lo <= hi <= 5, got {self.scale_range}")
        if not self.formats or any(f not in _FORMATS for f in self.formats):
            raise ConfigError(f"formats must be among {', '.join(_FORMATS)}, got {self.formats}")


@dataclass(frozen=True)
class RunPlan:
    """One run of the campaign, as planned (and then written)."""

    name: str
    kind: str             # "tracking" or "identification"
    controller: str       # the controller that flew ("excitation" for an identification run)
    format: str
    day: int
    t0_ns: int
    scale: float
    seed: int
    d11: float
    thrust: bool = True
    truncated: bool = False
    split: bool = False
    truth: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def days_since_start(self) -> float:
        return (self.t0_ns - CAMPAIGN_T0_NS) / 86400e9

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "days_since_start": self.days_since_start}


def plan_campaign(spec: CampaignSpec) -> list[RunPlan]:
    """The runs of ``spec``: who flew, in which water, when, in which format (no simulation yet)."""
    rng = np.random.default_rng(spec.seed)
    per_day = math.ceil(spec.runs / spec.days)
    lo, hi = spec.scale_range
    plans: list[RunPlan] = []
    tracking = 0
    for i in range(spec.runs):
        day, slot = divmod(i, per_day)
        t0 = CAMPAIGN_T0_NS + day * 86400 * 10**9 + slot * int(spec.duration_s + 300) * 10**9
        scale = float(np.round(rng.uniform(lo, hi), 3))
        seed = int(rng.integers(1, 2**31 - 1))
        pick = float(rng.uniform())
        days = (t0 - CAMPAIGN_T0_NS) / 86400e9
        d11 = 6.0 * (1.0 + spec.d11_drift_per_day * days)
        fmt = spec.formats[i % len(spec.formats)]
        if spec.ident_every and i % spec.ident_every == 0:
            plans.append(RunPlan(f"run{i:03d}_ident", "identification", "excitation", fmt, day, t0,
                                 float(np.round(0.2 + 0.3 * scale / max(hi, 1e-9), 3)), seed, d11))
            continue
        tracking += 1
        share_cbf = 0.5 if hi == lo else 0.15 + 0.7 * (scale - lo) / (hi - lo)  # rough water: the CBF filter
        controller = spec.controllers[1] if pick < share_cbf else spec.controllers[0]
        thrust = not (spec.no_thrust_every and tracking % spec.no_thrust_every == 0)
        plans.append(RunPlan(f"run{i:03d}_{controller}", "tracking", controller, fmt, day, t0, scale, seed, d11,
                             thrust=thrust))
    if spec.truncate:
        idx = next((i for i in range(len(plans) - 1, -1, -1) if plans[i].format == "mcap"
                    and plans[i].kind == "tracking" and plans[i].thrust), None)
        if idx is not None:
            plans[idx] = replace(plans[idx], truncated=True)
    if spec.split:
        idx = next((i for i, p in enumerate(plans) if p.format.startswith("rosbag2") and p.kind == "tracking"
                    and p.thrust and not p.truncated), None)
        if idx is not None:
            plans[idx] = replace(plans[idx], split=True)
    return plans


def write_split_rosbag2(rec: Any, path: Path, fmt: str = "rosbag2-mcap", parts: int = 2, seed: int = 0) -> Path:
    """Write ``rec`` as one rosbag2 folder of ``parts`` storage files (as ``ros2 bag record --max-bag-duration``).

    Each part is written by the real writer over its time slice; the parts'
    storage files are then gathered in one folder whose ``metadata.yaml`` lists
    them all (``relative_file_paths``, ``files``) with the summed message count.
    """
    import yaml

    from fieldkit.io.writers import OdomNoise, write_recording

    if parts < 2:
        raise ConfigError("a split recording has at least two parts")
    t = rec.table("state").index.to_numpy(float)
    edges = np.linspace(t[0], t[-1] + 1e-6, parts + 1)
    work = path.parent / f".{path.name}.parts"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    metas = []
    try:
        for k in range(parts):
            hi = edges[k + 1] - (1e-9 if k < parts - 1 else 0.0)
            part = write_recording(rec.window(edges[k], hi), work / f"part{k}", format=fmt,
                                   odom_noise=OdomNoise(**ODOM_NOISE), seed=seed + k)
            metas.append(yaml.safe_load((part / "metadata.yaml").read_text()))
        path.mkdir()
        suffix = ".mcap" if fmt.endswith("mcap") else ".db3"
        names = []
        for k in range(parts):
            src = next((work / f"part{k}").glob(f"*{suffix}"))
            name = f"{path.name}_{k}{suffix}"
            shutil.move(str(src), path / name)
            names.append(name)
        info = metas[0]["rosbag2_bagfile_information"]
        infos = [m["rosbag2_bagfile_information"] for m in metas]
        info["relative_file_paths"] = names
        info["message_count"] = sum(int(i["message_count"]) for i in infos)
        info["files"] = [{**(i.get("files") or [{}])[0], "path": n} for i, n in zip(infos, names)]
        end = max(int(i["starting_time"]["nanoseconds_since_epoch"]) + int(i["duration"]["nanoseconds"])
                  for i in infos)
        info["duration"] = {"nanoseconds": end - int(info["starting_time"]["nanoseconds_since_epoch"])}
        counts: dict[str, int] = {}
        for i in infos:
            for tm in i.get("topics_with_message_count", []):
                counts[tm["topic_metadata"]["name"]] = counts.get(tm["topic_metadata"]["name"], 0) + int(
                    tm["message_count"])
        for tm in info.get("topics_with_message_count", []):
            tm["message_count"] = counts.get(tm["topic_metadata"]["name"], 0)
        (path / "metadata.yaml").write_text(yaml.safe_dump(metas[0], sort_keys=False))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return path


def _truncate(path: Path, keep: float = 0.6) -> None:
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.truncate(int(size * keep))


def _field_metrics(rec: Any) -> dict[str, float]:
    from fieldkit.metrics import run_metrics

    m = run_metrics(rec, FIELD_WINDOW_S)
    return {"mae_m": m.mae_m, "effort_n": m.effort_n}


def _simulate_chunk(plans: Sequence[RunPlan], duration_s: float, names: tuple[str, str]
                    ) -> list[tuple[Any, RunPlan]]:
    """The recordings that flew and the plans with their truth, the runs of ``plans`` simulated in lockstep.

    The tracking runs' loops (both controllers on every run's water) are one :func:`~fieldkit.sim.simulate_many`
    call with the controllers batched (one compiled call per step and controller kind), the identification runs
    another; each run keeps its own seed, scale and parameters, so run ``j`` equals its single simulation to
    rounding.
    """
    from fieldkit.control.excitation import ExcitationController
    from fieldkit.model.params import VesselParams
    from fieldkit.sim import get_scenario, scenario_controller, simulate_many

    out: dict[int, tuple[Any, RunPlan]] = {}
    ident = [(i, p) for i, p in enumerate(plans) if p.kind == "identification"]
    if ident:
        params = [VesselParams(d11=p.d11) for _, p in ident]
        recs = simulate_many([ExcitationController(duration_s, seed=p.seed, params=pr)
                              for (_, p), pr in zip(ident, params)],
                             [get_scenario("excitation", p.scale) for _, p in ident], [p.seed for _, p in ident],
                             params=params, duration_s=duration_s)
        out.update({i: (rec, p) for (i, p), rec in zip(ident, recs)})
    tracking = [(i, p) for i, p in enumerate(plans) if p.kind != "identification"]
    if tracking:
        ctrls, scenarios, seeds, params = [], [], [], []
        for _, p in tracking:
            pr, sc = VesselParams(d11=p.d11), get_scenario("paper", p.scale)
            for n in names:
                ctrls.append(scenario_controller(n, pr, sc))
                scenarios.append(sc)
                seeds.append(p.seed)
                params.append(pr)
        recs = simulate_many(ctrls, scenarios, seeds, params=params, duration_s=duration_s, batch=True)
        for k, (i, p) in enumerate(tracking):
            both = recs[2 * k: 2 * k + 2]
            truth = {n: _field_metrics(r) for n, r in zip(names, both)}
            out[i] = (both[names.index(p.controller)], replace(p, truth=truth))
    return [out[i] for i in range(len(plans))]


def make_campaign(out: str | Path, spec: CampaignSpec = CampaignSpec(),
                  progress: Callable[[int, int, RunPlan], None] | None = None, chunk: int = CHUNK_RUNS
                  ) -> dict[str, Any]:
    """Write the campaign of ``spec`` into the new folder ``out`` and return its manifest (also ``campaign.json``).

    The runs are simulated ``chunk`` at a time in lockstep (see :func:`_simulate_chunk`) and written in plan
    order; the chunk size changes the cost, not the runs (each is seeded on its own).

    Raises:
        ConfigError: ``out`` exists and is not empty, or ``spec`` is invalid.
    """
    from fieldkit.atomic.store import atomic_write_text
    from fieldkit.jsonutil import dumps

    if chunk < 1:
        raise ConfigError(f"the chunk of runs simulated together must be at least 1, got {chunk}")
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"cannot write the campaign into {out}: it exists and is not an empty folder")
    out.mkdir(parents=True, exist_ok=True)
    plans = plan_campaign(spec)
    written: list[RunPlan] = []
    for first in range(0, len(plans), chunk):
        for rec, plan in _simulate_chunk(plans[first:first + chunk], spec.duration_s, spec.controllers):
            _write_run(out, rec, plan)
            written.append(plan)
            if progress is not None:
                progress(len(written), len(plans), plan)
    manifest = _manifest(spec, written)
    atomic_write_text(out / CAMPAIGN_FILE, dumps(manifest))
    return manifest


def _write_run(out: Path, rec: Any, plan: RunPlan) -> None:
    """Write one run's recording in its format (without thrust, split or truncated as planned)."""
    from fieldkit.io.writers import OdomNoise, write_recording
    from fieldkit.recording.recording import Recording

    rec = rec.with_meta(t0_ns=plan.t0_ns)
    if not plan.thrust:
        rec = Recording({r: df for r, df in rec.tables.items() if r != "thrust"}, rec.meta, rec.findings)
    target = out / (plan.name + _SUFFIX.get(plan.format, ""))
    if plan.split:
        write_split_rosbag2(rec, target, plan.format, seed=plan.seed)
    else:
        target = write_recording(rec, target, format=plan.format, odom_noise=OdomNoise(**ODOM_NOISE), seed=plan.seed)
    if plan.truncated:
        _truncate(target)


def _manifest(spec: CampaignSpec, plans: Sequence[RunPlan]) -> dict[str, Any]:
    a, b = spec.controllers
    tracked = [p for p in plans if p.truth]
    effect = {k: float(np.mean([p.truth[b][k] - p.truth[a][k] for p in tracked])) if tracked
              else None for k in ("mae_m", "effort_n")}
    flown = {c: [p.truth[c]["mae_m"] for p in tracked if p.controller == c] for c in (a, b)}
    naive = (float(np.mean(flown[b]) - np.mean(flown[a])) if all(flown.values()) else None)
    return {"spec": {**asdict(spec), "scale_range": list(spec.scale_range), "formats": list(spec.formats),
                     "controllers": list(spec.controllers)},
            "t0_ns": CAMPAIGN_T0_NS, "window": f"t ≥ {FIELD_WINDOW_S:g} s",
            "true_effect": {"mae_m": effect["mae_m"], "effort_n": effect["effort_n"],
                            "definition": f"mean over tracking runs of ({b} − {a}), both simulated on each run's "
                                          "water, t ≥ 15 s"},
            "naive_difference_mae_m": naive,
            "d11": {"base": 6.0, "drift_per_day": spec.d11_drift_per_day,
                    "slope_per_day": 6.0 * spec.d11_drift_per_day},
            "runs": [p.to_dict() for p in plans]}
