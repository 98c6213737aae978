#!/usr/bin/env python3
"""Write a synthetic field campaign (seeded; generated, never committed) for the catalog and `fieldkit campaign`.

N runs over D days: tracking runs of the paper scenario under mpc or mpc-cbf (disturbance scale drawn per run,
the CBF filter chosen more often on rough water), identification runs, a known drift of d11, some runs without
thrust, one truncated bag, one split rosbag2 recording, the four formats mixed. `campaign.json` beside the runs
holds the plan and the truth (both controllers simulated on every run's water). See fieldkit/catalog/synthetic.py.

    python scripts/make_campaign.py --out /tmp/campaign --runs 24 --days 3 --seed 2026
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fieldkit.catalog.synthetic import CampaignSpec, make_campaign  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="new (or empty) folder")
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--days", type=int, default=3)
    parser.add_argument("--duration", type=float, default=100.0, help="run length [s]")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--d11-drift", type=float, default=0.10, help="relative d11 growth per day (0: none)")
    parser.add_argument("--ident-every", type=int, default=4, help="every N-th run is an identification run")
    parser.add_argument("--no-thrust-every", type=int, default=7, help="every N-th tracking run logs no thrust")
    args = parser.parse_args()
    spec = CampaignSpec(runs=args.runs, days=args.days, duration_s=args.duration, seed=args.seed,
                        d11_drift_per_day=args.d11_drift, ident_every=args.ident_every,
                        no_thrust_every=args.no_thrust_every)
    start = time.perf_counter()

    def progress(done: int, total: int, plan: object) -> None:
        print(f"[{done}/{total}] {plan.name} ({plan.format})", flush=True)  # type: ignore[attr-defined]

    manifest = make_campaign(args.out, spec, progress)
    size = sum(p.stat().st_size for p in args.out.rglob("*") if p.is_file())
    effect = manifest["true_effect"]
    print(f"{args.out}: {spec.runs} runs over {spec.days} days, {size / 1e6:.1f} MB, "
          f"{time.perf_counter() - start:.1f} s; true effect mpc-cbf − mpc (t ≥ 15 s): MAE {effect['mae_m']:+.4f} m, "
          f"effort {effect['effort_n']:+.2f} N; naive difference of the flown runs "
          f"{manifest['naive_difference_mae_m']}")


if __name__ == "__main__":
    main()
