"""Benchmark of the controllers on the paper scenario, all in one process.

Prints, per controller, the per-step solve time (median, p95) and the closed
loop MAE and effort over a full run, the ratio converged/RTI, and the CBF QP
alone (from the filter's ``qp_ms``: the compiled filter, and OSQP — the
reference — by direct calls and by its public API). The RTI solver is first
built in an empty cache (code generation + gcc) and then again (loaded from
the cache). The CBF-filtered step against the RTI step alone is measured in
``--pairs`` interleaved pairs of runs (median of the per-pair ratios), so a
change of the machine's load between two runs moves both. Usage::

    python scripts/bench_controllers.py [--duration 100] [--seed 0] [--scales 1.0 1.5 2.5] [--pairs 3]
                                        [--batch 25]

The batched rows step ``--batch`` runs of one kind (scales spread over 0.7–2.5) together, as a sweep
worker does (:class:`~fieldkit.control.batch.ControllerBatch`: the batch's RTI QPs, and for mpc-cbf its
filters, in one compiled call per control step), and report the controllers' CPU per run and step
against the same runs one by one, interleaved in the same run (``--batch 0``: skip).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from summary_table import emit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout this script is in


class Recorder:
    """Keeps every ``info`` of the wrapped controller."""

    def __init__(self, inner):
        self.inner, self.name, self.infos = inner, inner.name, []

    def reset(self):
        self.inner.reset()
        self.infos = []

    def step(self, t, x, ref):
        f, info = self.inner.step(t, x, ref)
        self.infos.append(info)
        return f, info


def _stats(values) -> tuple[float, float]:
    v = np.asarray(values, float)[1:]  # the first step includes warm-up / set-up
    return float(np.median(v)), float(np.percentile(v, 95))


def _fast_path_used(ctrl: Recorder) -> bool:
    qp = getattr(ctrl.inner, "_qp", None)
    return bool(getattr(qp, "_fast", False))


class _CPUTimed:
    """The controllers of a closed loop (one by one, or a ControllerBatch) behind ``step_batch``, with the
    CPU seconds spent in their steps (CPU, not wall: under load a long batched step is preempted more often
    than a short single one, so per-step wall times are biased against the batch)."""

    def __init__(self, controllers, batched: bool):
        from fieldkit.control.registry import batch_controllers

        self.runs = list(controllers)
        self.inner = batch_controllers(self.runs) if batched else None
        self.cpu = 0.0

    def __len__(self):
        return len(self.runs)

    def __getitem__(self, j):
        return self.runs[j]

    def reset(self):
        if self.inner is not None:
            self.inner.reset()
        else:
            for c in self.runs:
                c.reset()

    def finish(self):
        if self.inner is not None and hasattr(self.inner, "finish"):
            self.inner.finish()

    def step_batch(self, t, X, ref):
        start = time.process_time()
        if self.inner is not None:
            out = self.inner.step_batch(t, X, ref)
        else:
            steps = [c.step(t, X[j].copy(), ref) for j, c in enumerate(self.runs)]
            out = (np.array([np.asarray(f, float) for f, _ in steps]), [i for _, i in steps])
        self.cpu += time.process_time() - start
        return out


def _batched_rows(runs: int, duration: float, pairs: int) -> None:
    """Controller CPU per run and step, batched vs one by one, for mpc and mpc-cbf (interleaved pairs)."""
    from fieldkit.sim import get_scenario, scenario_controller
    from fieldkit.sim.disturbances import DisturbanceProcess
    from fieldkit.sim.loop import GeneratedDisturbance, Plant, run_closed_loop

    scales = np.linspace(0.7, 2.5, runs)
    scenarios = [get_scenario("paper", float(s)) for s in scales]
    first, n = scenarios[0], int(round(duration / 0.1))
    print(f"\nbatched controllers: {runs} runs (scales 0.7-2.5) x {duration:g} s; controller CPU per run and step "
          f"(the CPU of every step call / runs x steps), {pairs} interleaved pairs, best of each")
    for name in ("mpc", "mpc-cbf"):
        cpu: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(pairs):
            for batched in (False, True):
                ctrls = _CPUTimed([scenario_controller(name, None, sc) for sc in scenarios], batched)
                water = GeneratedDisturbance(DisturbanceProcess(first.waves, first.wind, first.current,
                                                                list(scales), list(range(runs))))
                run_closed_loop([Plant() for _ in scenarios], ctrls, water, first.reference, np.asarray(first.x0),
                                n, imu_rate_hz=None)
                cpu[batched].append(ctrls.cpu * 1e3 / (runs * n))
        one, many = min(cpu[False]), min(cpu[True])
        print(f"  {name:8s} one by one {one:.4f} ms, batched {many:.4f} ms per run and step: {one / many:.2f}x; "
              f"pairs {', '.join(f'{a:.4f}/{b:.4f}' for a, b in zip(cpu[False], cpu[True]))} ms")
        emit(f"{name} step, batch of {runs} (CPU per run)", f"{many:.4f} ms", f"one by one {one:.4f} ms", one / many,
             "-")
    print(f"load {os.getloadavg()[0]:.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=100.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scales", type=float, nargs="*", default=[1.0, 1.5, 2.5])
    parser.add_argument("--fatrop", action="store_true", help="also run the converged NMPC with fatrop")
    parser.add_argument("--pairs", type=int, default=3, help="interleaved RTI / CBF-filtered run pairs")
    parser.add_argument("--batch", type=int, default=25, help="runs of a batched row (0: none)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as cache:
        os.environ["FIELDKIT_CACHE_DIR"] = cache
        from fieldkit.control.cbf import CBFFilter, CBFSettings
        from fieldkit.control.nmpc import NMPCController
        from fieldkit.control.nmpc_settings import NMPCSettings
        from fieldkit.control.registry import make_controller
        from fieldkit.metrics import tracking_metrics
        from fieldkit.sim import get_scenario, simulate
        from fieldkit.sim.bounds import disturbance_bound

        start = time.perf_counter()
        NMPCController()
        first = time.perf_counter() - start
        start = time.perf_counter()
        NMPCController()
        second = time.perf_counter() - start
        print(f"RTI construction: {first:.2f} s in an empty cache (codegen + gcc), {second * 1e3:.0f} ms cached\n")

        base = get_scenario("paper", args.scales[0] if args.scales else 1.0)
        runs = [("mpc converged (IPOPT)", "mpc", {"solver": "converged"}),
                ("mpc rti", "mpc", {}),
                ("mpc-stiff rti", "mpc-stiff", {}),
                ("mpc-cbf rti", "mpc-cbf", {}),
                ("mpc-cbf rti, OSQP filter", "mpc-cbf", {"cbf_settings": CBFSettings(qp="osqp")}),
                ("mpc-cbf-weighted rti", "mpc-cbf-weighted", {})]
        if args.fatrop:
            runs.insert(1, ("mpc converged (fatrop)", "mpc", {
                "nmpc_settings": NMPCSettings(solver="converged", nlp_solver="fatrop")}))
        header = (f"{'controller':24s} {'scale':>5s} {'median ms':>10s} {'p95 ms':>8s} {'MAE m':>8s} "
                  f"{'effort N':>9s} {'relaxed':>7s}")
        print(f"paper scenario, {args.duration:g} s, seed {args.seed}, 10 Hz controller, effort over all samples")
        print(header)
        print("-" * len(header))
        times: dict[str, float] = {}
        qp_times: list[float] = []
        osqp_times: list[float] = []
        for scale in args.scales:
            scenario = get_scenario("paper", scale)
            bound = disturbance_bound(scenario)
            for label, name, kw in runs:
                if "converged" in label and scale != base.scale:
                    continue
                ctrl = Recorder(make_controller(name, disturbance_bound=bound, **kw))
                rec = simulate(ctrl, scenario, duration_s=args.duration, seed=args.seed)
                med, p95 = _stats([i["solve_ms"] for i in ctrl.infos])
                m = tracking_metrics(rec)
                relaxed = str(ctrl.inner.relaxed_steps) if isinstance(ctrl.inner, CBFFilter) else "-"
                print(f"{label:24s} {scale:5.2g} {med:10.3f} {p95:8.3f} {m.mae_m:8.4f} {m.effort_n:9.2f} {relaxed:>7s}")
                if scale == base.scale:
                    times[label] = med
                    if label == "mpc-cbf rti":
                        qp_times = [i["qp_ms"] for i in ctrl.infos]
                    elif label == "mpc-cbf rti, OSQP filter":
                        osqp_times = [i["qp_ms"] for i in ctrl.infos]
        print()
        if qp_times and osqp_times:
            import fieldkit.control.cbf_qp as cbf_qp

            med, p95 = _stats(qp_times)
            print(f"CBF QP alone (barrier + QP compiled, scale {base.scale:g}): median {med:.3f} ms, p95 {p95:.3f} ms")
            omed, o95 = _stats(osqp_times)
            print(f"CBF QP alone (barrier + OSQP direct calls, scale {base.scale:g}): median {omed:.3f} ms, "
                  f"p95 {o95:.3f} ms; OSQP / compiled {omed / med:.1f}x")
            cbf_qp._FAST_OSQP = False  # the same run through OSQP's public update/solve
            try:
                ctrl = Recorder(make_controller("mpc-cbf", disturbance_bound=disturbance_bound(base),
                                                cbf_settings=CBFSettings(qp="osqp")))
                simulate(ctrl, base, duration_s=args.duration, seed=args.seed)
            finally:
                cbf_qp._FAST_OSQP = True
            pub, pub95 = _stats([i["qp_ms"] for i in ctrl.infos])
            print(f"CBF QP alone (barrier + OSQP public API, scale {base.scale:g}): median {pub:.3f} ms, "
                  f"p95 {pub95:.3f} ms; public / direct calls {pub / omed:.2f}x")
        ratios, rti_meds, cbf_meds = [], [], []
        for _ in range(args.pairs):
            meds = []
            for name in ("mpc", "mpc-cbf"):
                ctrl = Recorder(make_controller(name, disturbance_bound=disturbance_bound(base)))
                simulate(ctrl, base, duration_s=args.duration, seed=args.seed)
                meds.append(_stats([i["solve_ms"] for i in ctrl.infos])[0])
            rti_meds.append(meds[0])
            cbf_meds.append(meds[1])
            ratios.append(meds[1] / meds[0])
        if ratios:
            ratio = float(np.median(ratios))
            print(f"CBF-filtered step / RTI step alone, {args.pairs} interleaved pairs: "
                  f"{', '.join(f'{r:.2f}' for r in ratios)}; median {ratio:.2f}x (target <= 1.3x); "
                  f"medians {np.median(cbf_meds):.3f} ms / {np.median(rti_meds):.3f} ms")
            emit("CBF-filtered step (RTI + filter)", f"{np.median(cbf_meds):.3f} ms",
                 f"RTI step {np.median(rti_meds):.3f} ms", ratio, "<= 1.3x")
        conv, rti = times.get("mpc converged (IPOPT)"), times.get("mpc rti")
        if conv and rti:
            print(f"converged / RTI median solve time: {conv / rti:.1f}x")
            emit("NMPC step (RTI)", f"{rti:.3f} ms", f"IPOPT converged {conv:.2f} ms", conv / rti, "-")
        if args.batch > 1:
            _batched_rows(args.batch, args.duration, args.pairs)


if __name__ == "__main__":
    main()
