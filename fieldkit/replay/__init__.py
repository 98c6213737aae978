"""Counterfactual replay: what another controller would have done on the same water (DESIGN §7).

- :func:`replay` — closed loop (re-simulate under each controller with the
  reconstructed disturbance, closure error, optional ensemble) or open loop
  (each controller at every logged state against the logged commands);
- :func:`reconstruct_disturbance` — τ̂ = M ν̇ + C(ν)ν + Dν − B f, inertial frame, ν̇ from the odometry
  fused with the IMU when there is one (:mod:`fieldkit.replay.inertial`);
- :class:`ReplayResult` — frozen, ``to_dict()`` and ``save(dir)``.
"""

from fieldkit.replay.api import replay
from fieldkit.replay.counterfactual import replay_closed_loop
from fieldkit.replay.openloop import replay_open_loop
from fieldkit.replay.reconstruct import disturbance_rms_error, reconstruct_disturbance
from fieldkit.replay.result import ReplayResult

__all__ = ["replay", "replay_closed_loop", "replay_open_loop", "reconstruct_disturbance", "disturbance_rms_error",
           "ReplayResult"]
