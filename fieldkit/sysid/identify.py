"""``identify(recording) -> FitResult``: the whole identification pipeline.

1. :func:`~fieldkit.sysid.prepare.prepare`: segments on the state timebase,
   thrust held, holdout split, bad samples dropped (with notes).
2. :func:`~fieldkit.sysid.equation_error.equation_error`: linear starting
   estimate of the six hydrodynamic parameters and of the segment biases.
3. :func:`~fieldkit.sysid.output_error.fit_output_error`: TRF output-error
   fit with per-segment initial states, biases and currents projected out.
4. :func:`~fieldkit.sysid.covariance.sandwich_covariance`: standard errors,
   95 % intervals and correlations valid for autocorrelated residuals;
   bound, conditioning and identifiability warnings.
5. :func:`~fieldkit.sysid.validation.validate` on the held-back windows,
   against the base (paper) parameters.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.errors import SysidError
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.sysid.covariance import identifiability_warnings, sandwich_covariance
from fieldkit.sysid.equation_error import equation_error
from fieldkit.sysid.output_error import LOSSES, fit_output_error
from fieldkit.sysid.prepare import prepare
from fieldkit.sysid.result import FitResult, ParamEstimate
from fieldkit.sysid.segment_sim import FULL_NAMES, N_NUISANCE
from fieldkit.sysid.validation import validate

if TYPE_CHECKING:
    from fieldkit.sysid.prepare import Segments

__all__ = ["check_identifiable_data", "identify"]

_HYDRO = (0, 1, 2, 3, 4, 5)
_GEOMETRY = (6, 7)
_GAINS = (9, 10, 11)  # g1 is the reference: masses, dampings and gains share one overall scale
_LOWER = {"m11": 1e-3, "m22": 1e-3, "m33": 1e-5, "d11": 1e-4, "d22": 1e-4, "d33": 1e-6,
          "a_d": 1e-3, "b_d": 1e-3, "g2": 1e-2, "g3": 1e-2, "g4": 1e-2}
_MIN_SEGMENTS = 2


def check_identifiable_data(recording: Recording) -> None:
    """Refuse data that cannot determine the parameters, with the reason, before any fit.

    Time running backwards, thrust commands that never change (all zero, or a
    constant), or velocities that never change leave the least-squares
    problems without a solution; they would otherwise end in a linear-algebra
    failure far from the cause.

    Raises:
        SysidError: says which signal is unusable and what run is needed.
    """
    if not recording.has("state") or not recording.has("thrust"):
        return  # prepare() explains the missing table
    t = recording.table("state").index.to_numpy(float)
    if t.size > 1 and np.any(np.diff(t[np.isfinite(t)]) < 0):
        raise SysidError("the state time stamps go backwards; identification needs a recording in time order "
                         "(a reversed or shuffled table is not a run)")
    thrust = recording.table("thrust").to_numpy(float)
    finite = thrust[np.isfinite(thrust)]
    if finite.size and np.ptp(finite) <= 1e-9 * max(1.0, float(np.abs(finite).max())):
        raise SysidError(f"the thrust commands never change (all {finite[0]:g} N): the run does not excite the "
                         "dynamics; identify needs a run with varying thrust, such as the excitation scenario")
    state = recording.table("state")
    nu = state[[c for c in ("u", "v", "r") if c in state]].to_numpy(float)
    nu = nu[np.all(np.isfinite(nu), axis=1)] if nu.size else nu
    if nu.size and float(np.ptp(nu, axis=0).max()) <= 1e-9:
        raise SysidError("the vessel velocities u, v, r never change: the run holds no motion to identify from")


def identify(recording: Recording, *, segment_s: float = 20.0, holdout: float = 0.2, loss: str = "linear",
             f_scale: float = 1.0, fit_geometry: bool = False, fit_thrust_gains: bool = False,
             base: VesselParams | None = None, max_gap_s: float = 0.5, nw_lags: int = 1,
             substeps: int | None = None, rel_std_limit: float = 0.1) -> FitResult:
    """Identify m11, m22, m33, d11, d22, d33 (and optionally a_d, b_d and thrust gains) from a recording.

    Args:
        recording: A logged or simulated run with ``state`` (u, v, r; x, y, psi
            for validation) and ``thrust`` (f1..f4, commanded) tables.
        segment_s: Length of the fit segments [s]; each has its own initial
            velocity, constant body-frame bias force/moment and inertial current.
        holdout: Fraction of the run (at its end) kept for validation.
        loss: ``least_squares`` loss: linear, soft_l1, huber, cauchy, arctan.
        f_scale: Robust-loss scale, in units of the residual RMS at the start.
        fit_geometry: Also fit the thruster lever arms a_d, b_d.
        fit_thrust_gains: Also fit the delivered/commanded gains of f2..f4
            relative to f1 (masses, dampings and gains scale together, so one
            gain must be fixed).
        base: Prior parameters: unfitted values, thrust bound, and the baseline
            of the validation (default: the paper's).
        max_gap_s: Longest missing stretch of state or thrust bridged [s].
        nw_lags: Newey–West lags of the covariance, in segments.
        substeps: RK4 steps per sample interval (default: ≥ 1 per 0.1 s).
        rel_std_limit: Relative standard error above which a parameter is
            reported as poorly identifiable.

    Raises:
        SysidError: No thrust, no usable state, too short for one segment,
            or a fit that diverges.
    """
    t_start = time.perf_counter()
    base = base or VesselParams()
    if loss not in LOSSES:
        raise SysidError(f"unknown loss {loss!r}; choose one of: {', '.join(LOSSES)}")
    if not (math.isfinite(f_scale) and f_scale > 0):
        raise SysidError(f"f_scale must be a positive number, got {f_scale}")
    check_identifiable_data(recording)
    prep = prepare(recording, segment_s=segment_s, holdout=holdout, max_gap_s=max_gap_s, f_max=base.f_max)
    seg = prep.fit
    if seg.count < _MIN_SEGMENTS:
        raise SysidError(f"the recording is too short: only {seg.count} fit segment of {segment_s:g} s; "
                         f"identification needs at least {_MIN_SEGMENTS} (record a longer run or lower segment_s)")
    warnings = list(prep.notes)
    free = _HYDRO + (_GEOMETRY if fit_geometry else ()) + (_GAINS if fit_thrust_gains else ())
    names = tuple(FULL_NAMES[i] for i in free)
    if seg.count < 2 * len(free):
        warnings.append(f"only {seg.count} fit segments for {len(free)} parameters: the uncertainty estimate is "
                        "unreliable; record a longer run")
    substeps = substeps or max(1, int(math.ceil(prep.dt_s / 0.1 - 1e-9)))

    p_full, nuis0 = _starting_point(seg, base, warnings)
    theta0 = p_full[list(free)]
    lower = np.array([_LOWER[n] for n in names])
    fit = fit_output_error(seg, theta0, free, p_full, nuis0, lower=lower, loss=loss, f_scale=f_scale,
                           substeps=substeps)
    cov = sandwich_covariance(fit.jac, fit.residual, seg.follows, weights=None if loss == "linear" else fit.irls,
                              n_nuisance=N_NUISANCE * seg.count, n_obs=3 * seg.samples, lags=nw_lags)
    cluster = sandwich_covariance(fit.jac, fit.residual, seg.follows, weights=None if loss == "linear" else fit.irls,
                                  n_nuisance=N_NUISANCE * seg.count, n_obs=3 * seg.samples, lags=0)
    at_bound = (fit.active != 0) | (fit.theta <= lower * (1 + 1e-6))
    weak = _fit_warnings(names, fit, cov, at_bound, seg, base, rel_std_limit, warnings)
    estimates = _estimates(names, fit.theta, cov, theta0, at_bound)
    p_hat = p_full.copy()
    p_hat[list(free)] = fit.theta
    params = VesselParams.from_vector(p_hat[:8], names=FULL_NAMES[:8], base=base)
    gains = (float(p_hat[8]), float(p_hat[9]), float(p_hat[10]), float(p_hat[11]))
    validation = None
    if prep.holdout is not None:
        validation = validate(prep.holdout, params, gains, baseline=base)
    elif holdout > 0:
        warnings.append("no validation: the held-back part of the run is shorter than half a segment")
    info = {"segments": seg.count, "samples": seg.samples, "fit_duration_s": seg.duration_s,
            "holdout_windows": prep.holdout.count if prep.holdout is not None else 0, "loss": loss,
            "nfev": fit.nfev, "njev": fit.njev, "segment_simulations": fit.inner_sims, "status": fit.status,
            "message": fit.message, "substeps": substeps, "backend": fit.backend,
            "std_nw_lag0": tuple(float(x) for x in cluster.std), "t95_nw_lag0": tuple(float(x) for x in cluster.t95),
            "fit_time_s": time.perf_counter() - t_start}
    return FitResult(params=params, estimates=estimates, cov=cov.cov, corr=cov.corr, thrust_gains=gains,
                     validation=validation, warnings=tuple(warnings),
                     poorly_identifiable=tuple(n for n in names if n in weak), info=info)


def _starting_point(seg: Segments, base: VesselParams, warnings: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The full parameter vector and the segments' nuisances the output-error fit starts from.

    Masses and dampings from the equation-error fit (the base values where it
    is not positive, with a warning), lever arms from ``base``, unit thrust
    gains; each segment's initial velocity, the equation-error bias, no current.
    """
    ee = equation_error(seg, base.a_d, base.b_d)
    theta_ee = ee.theta
    hydro0 = base.to_vector()[:6].copy()
    bad = [FULL_NAMES[i] for i in _HYDRO if not (np.isfinite(theta_ee[i]) and theta_ee[i] > 0)]
    hydro0 = np.where(np.isfinite(theta_ee) & (theta_ee > 0), theta_ee, hydro0)
    if bad:
        warnings.append(f"the equation-error estimate of {', '.join(bad)} was not positive (poor excitation?): "
                        "the fit started from the base values")
    p_full = np.concatenate([hydro0, [base.a_d, base.b_d], np.ones(4)])
    nuis0 = np.concatenate([seg.y[:, 0], ee.bias, np.zeros((seg.count, 2))], axis=1)
    return p_full, nuis0


def _fit_warnings(names: tuple[str, ...], fit: Any, cov: Any, at_bound: np.ndarray, seg: Segments,
                  base: VesselParams, rel_std_limit: float, warnings: list[str]) -> set[str]:
    """Add what the fit's user must know to ``warnings`` (bounds hit, excitation, identifiability, convergence);
    returns the poorly identifiable parameters."""
    for n, hit in zip(names, at_bound):
        if hit:
            warnings.append(f"{n} sits on its lower bound: the data do not support a positive value; "
                            "its interval is not meaningful")
    id_warn, weak = identifiability_warnings(names, fit.theta, cov, rel_std_limit=rel_std_limit)
    ex_warn, weak_axes = excitation_warnings(seg, base)
    warnings += ex_warn + id_warn
    if fit.status <= 0:
        warnings.append(f"the output-error fit stopped before converging: {fit.message}")
    return set(weak) | set(weak_axes)


def _estimates(names: tuple[str, ...], theta: np.ndarray, cov: Any, theta0: np.ndarray,
               at_bound: np.ndarray) -> tuple[ParamEstimate, ...]:
    """One estimate per fitted parameter: value, standard error, t-based 95 % interval, start, bound, dof."""
    return tuple(
        ParamEstimate(name=n, value=float(v), std=float(s), ci95=(float(v - q * s), float(v + q * s)),
                      initial=float(t0), std_iid=float(si), at_bound=bool(b), dof=float(d))
        for n, v, s, q, t0, si, b, d in zip(names, theta, cov.std, cov.t95, theta0, cov.std_iid, at_bound, cov.dof))


def excitation_warnings(seg: Segments, base: VesselParams, limit: float = 0.02) -> tuple[list[str], set[str]]:
    """Warn about axes the thrusters hardly excite, naming the parameters that then rest on indirect evidence.

    The spread of the generalised thrust force of each axis (X = f1 + f2, Y = f3 + f4,
    N = a_d/2 (f1 − f2) + b_d/2 (f3 − f4)) over the fit is compared with its range
    (2 f_max, 2 f_max, (a_d + b_d) f_max); below ``limit`` the axis counts as not excited.
    """
    from fieldkit.model.dynamics import thrust_matrix

    f = seg.F[seg.H > 0]
    tau = f @ thrust_matrix(base).T
    ranges = np.array([2 * base.f_max, 2 * base.f_max, (base.a_d + base.b_d) * base.f_max])
    spread = tau.std(axis=0) if len(tau) else np.zeros(3)
    warnings: list[str] = []
    weak: set[str] = set()
    for axis, thrusters, params, sd, rng in zip(("surge", "sway", "yaw"), ("f1 + f2", "f3 + f4", "the yaw moment"),
                                                (("m11", "d11"), ("m22", "d22"), ("m33", "d33")), spread, ranges):
        if sd < limit * rng:
            weak.update(params)
            warnings.append(f"the {axis} axis is hardly excited by the thrusters (std of {thrusters} = {sd:.3g}, "
                            f"{100 * sd / rng:.1f} % of its range): {params[0]} and {params[1]} rest on indirect "
                            "evidence (coupling, disturbances) and are poorly identifiable from this run; add "
                            f"{axis} steps or chirps to the excitation")
    return warnings, weak

