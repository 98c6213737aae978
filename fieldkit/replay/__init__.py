"""Counterfactual replay: what another controller would have done on the same water (DESIGN §7).

- :func:`replay` — closed loop (re-simulate the deployed controllers in the
  reconstructed water, the current as a velocity; closure error against the
  best track estimate; optional parameter ensemble; twin calibration of the
  95 % band and a verdict per difference, :mod:`fieldkit.replay.calibrate`,
  :mod:`fieldkit.replay.trust`) or open loop (each controller at every logged
  state against the logged commands);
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
