"""The tube filter in one compiled call: barrier, hard QP and relaxed QP solved exactly in C.

The filter's QPs are tiny: four thrusts with box bounds, two barrier rows,
a diagonal weight W. A strictly convex QP has one KKT point, and a KKT point
is fixed by its active set, so both QPs are solved by enumerating active
sets — each a linear system of at most 2 × 2 — and taking the first
candidate that satisfies every KKT condition (the thrust of any two that do
is the same point):

- the hard QP (``min ½‖f − r‖²_W`` s.t. ``g_iᵀf ≥ low_i``, ``|f_j| ≤ f_max``):
  each row inactive or active, each thrust free, at its lower or at its upper
  bound; the unconstrained point first, then one row, then both;
- the relaxed QP (the same rows with slacks δ_i ≥ 0 priced ρ·δ_i + ½ε δ_i²),
  only when the hard QP has no KKT point (it is infeasible): each row
  inactive, active with δ_i = 0 (multiplier in [0, ρ]) or active with
  δ_i > 0 (multiplier ρ + ε δ_i).

The barrier is casadi's generated C for :func:`~fieldkit.control.barriers.build_hocbf`;
the C below is appended to it and compiled into the same library
(:func:`~fieldkit.compile.codecache.compile_function`), so a step is one
ctypes call. Status :data:`NONE` (no candidate passes, e.g. rounding on a
nearly singular pair of rows) makes :class:`~fieldkit.control.cbf_qp.TubeQP`
solve that step with OSQP, the reference and the fallback.

Entry: ``fk_tube_filter(x[6], theta, const[16], qp[7], f_in[4], f[4], out[4])`` (and
``fk_tube_filter_batch``, the same over the runs of a batch),
``qp = [w_1..w_4, f_max, ρ, ε]``, ``out = [status, slack, barrier, correction]``.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.compile.codecache import compile_function

__all__ = ["TubeFilterC", "HARD", "SOFT", "NONE", "N_QP_CONST"]

HARD, SOFT, NONE = 0, 1, 2
N_QP_CONST = 7

_SOURCE = r"""
#include <math.h>
#define FK_TOL 1e-9       /* primal feasibility slack of a candidate [N] */
#define FK_TOL_DUAL 1e-8  /* sign slack of a candidate's multipliers */
#define FK_TINY 1e-12     /* a pivot or determinant below this: a singular candidate */

/* One active set. rows[i]: 0 inactive, 1 active with delta_i = 0, 2 active with delta_i > 0;
   pat[j]: 0 free, -1 at -f_max, +1 at +f_max. 1 and (f, delta) when it is a KKT point. */
static int fk_candidate(const double g[2][4], const double low[2], const double r[4], const double w[4],
                        double fm, double rho, double eps, int soft, const int rows[2], const int pat[4],
                        double f[4], double delta[2]) {
  int act[2], na = 0, i, j, a, b;
  double M[2][2] = {{0.0, 0.0}, {0.0, 0.0}}, rhs[2] = {0.0, 0.0}, lam[2] = {0.0, 0.0};
  for (i = 0; i < 2; ++i) if (rows[i]) act[na++] = i;
  for (a = 0; a < na; ++a) {
    int ia = act[a];
    rhs[a] = low[ia];
    for (j = 0; j < 4; ++j) rhs[a] -= g[ia][j] * (pat[j] ? pat[j] * fm : r[j]);
    for (b = 0; b < na; ++b) {
      double s = 0.0;
      for (j = 0; j < 4; ++j) if (!pat[j]) s += g[ia][j] * g[act[b]][j] / w[j];
      M[a][b] = s;
    }
    if (rows[ia] == 2) { M[a][a] += 1.0 / eps; rhs[a] += rho / eps; }  /* g f + (lambda - rho)/eps = low */
  }
  if (na == 1) {
    if (!(M[0][0] > FK_TINY)) return 0;
    lam[act[0]] = rhs[0] / M[0][0];
  } else if (na == 2) {
    double det = M[0][0] * M[1][1] - M[0][1] * M[1][0];
    if (!(fabs(det) > FK_TINY)) return 0;
    lam[0] = (M[1][1] * rhs[0] - M[0][1] * rhs[1]) / det;
    lam[1] = (M[0][0] * rhs[1] - M[1][0] * rhs[0]) / det;
  }
  for (j = 0; j < 4; ++j) {
    double pull = lam[0] * g[0][j] + lam[1] * g[1][j];
    if (pat[j]) {  /* bound multiplier W(f - r) - sum lambda g: >= 0 at the lower bound, <= 0 at the upper */
      f[j] = pat[j] * fm;
      if (!(pat[j] * (w[j] * (f[j] - r[j]) - pull) <= FK_TOL_DUAL)) return 0;
    } else {
      f[j] = r[j] + pull / w[j];
      if (!(fabs(f[j]) <= fm + FK_TOL)) return 0;
    }
  }
  for (i = 0; i < 2; ++i) {
    delta[i] = 0.0;
    if (!rows[i]) {
      double s = 0.0;
      for (j = 0; j < 4; ++j) s += g[i][j] * f[j];
      if (!(s >= low[i] - FK_TOL)) return 0;
    } else {
      if (!(lam[i] >= -FK_TOL_DUAL)) return 0;
      if (rows[i] == 2) {
        delta[i] = (lam[i] - rho) / eps;
        if (!(delta[i] >= -FK_TOL)) return 0;
      } else if (soft && !(lam[i] <= rho + FK_TOL_DUAL)) {
        return 0;
      }
    }
  }
  return 1;
}

/* The first KKT point of the hard (soft = 0) or relaxed (soft = 1) QP; 0 when there is none. */
static int fk_tube_qp(const double g[2][4], const double low[2], const double r[4], const double w[4],
                      double fm, double rho, double eps, int soft, double f[4], double delta[2]) {
  static const int order[3][2] = {{0, 1}, {1, 0}, {1, 1}};  /* one row active, then both */
  int rows[2] = {0, 0}, pat[4] = {0, 0, 0, 0}, n_states = soft ? 3 : 2, s, k, j, c;
  if (fk_candidate(g, low, r, w, fm, rho, eps, soft, rows, pat, f, delta)) return 1;
  for (s = 0; s < 3; ++s) {
    int s0, s1;
    for (s0 = order[s][0]; s0 < (order[s][0] ? n_states : 1); ++s0)
      for (s1 = order[s][1]; s1 < (order[s][1] ? n_states : 1); ++s1) {
        rows[0] = s0; rows[1] = s1;
        for (k = 0; k < 81; ++k) {
          for (c = k, j = 0; j < 4; ++j, c /= 3) pat[j] = (c % 3 == 0) ? 0 : (c % 3 == 1 ? -1 : 1);
          if (fk_candidate(g, low, r, w, fm, rho, eps, soft, rows, pat, f, delta)) return 1;
        }
      }
  }
  return 0;
}

CASADI_SYMBOL_EXPORT int fk_tube_filter(const double* x, const double* theta, const double* cst,
                                        const double* qp, const double* f_in, double* f_out, double* out) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  double a[2], G[8], margin[2], b[2], g[2][4], low[2], r[4], z[4], delta[2], fm = qp[4], corr = 0.0;
  int i, j, finite = 1, status;
  FK_HOCBF_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  {
    const casadi_real* arg[sz_arg > 3 ? sz_arg : 3];
    casadi_real* res[sz_res > 4 ? sz_res : 4];
    casadi_int iw[sz_iw > 1 ? sz_iw : 1];
    casadi_real w[sz_w > 1 ? sz_w : 1];
    arg[0] = x; arg[1] = theta; arg[2] = cst;
    res[0] = a; res[1] = G; res[2] = margin; res[3] = b;
    if (FK_HOCBF(arg, res, iw, w, 0)) return 1;
  }
  for (i = 0; i < 2; ++i) {  /* rows scaled to unit |G_i| (the slack is in newtons); a zero row keeps its bound */
    double norm = 0.0, inv;
    for (j = 0; j < 4; ++j) norm += G[i + 2 * j] * G[i + 2 * j];
    norm = sqrt(norm);
    inv = norm > 1e-9 ? 1.0 / norm : 0.0;
    for (j = 0; j < 4; ++j) g[i][j] = G[i + 2 * j] * inv;
    low[i] = (margin[i] - a[i]) * (norm > 1e-9 ? inv : 1.0);
  }
  for (j = 0; j < 4; ++j) if (!isfinite(f_in[j])) finite = 0;
  for (j = 0; j < 4; ++j) r[j] = finite ? fmin(fmax(f_in[j], -fm), fm) : 0.0;
  out[1] = 0.0;
  if (fk_tube_qp(g, low, r, qp, fm, qp[5], qp[6], 0, z, delta)) {
    status = 0;
  } else if (fk_tube_qp(g, low, r, qp, fm, qp[5], qp[6], 1, z, delta)) {
    status = 1;
    out[1] = fmax(fmax(delta[0], delta[1]), 0.0);
  } else {
    status = 2;
    for (j = 0; j < 4; ++j) z[j] = r[j];
  }
  for (j = 0; j < 4; ++j) {
    f_out[j] = fmin(fmax(z[j], -fm), fm);
    corr += (f_out[j] - r[j]) * (f_out[j] - r[j]);
  }
  out[0] = status;
  out[2] = fmin(b[0], b[1]);
  out[3] = sqrt(corr);
  return 0;
}

/* The filter of n runs, one after the other (row j of every array is run j); out[4 j] = -1 where the
   barrier of run j failed (1 returned). */
CASADI_SYMBOL_EXPORT int fk_tube_filter_batch(int n, int n_theta, const double* x, const double* theta,
                                              const double* cst, const double* qp, const double* f_in,
                                              double* f_out, double* out) {
  int j, bad = 0;
  for (j = 0; j < n; ++j)
    if (fk_tube_filter(x + 6 * j, theta + n_theta * j, cst + 16 * j, qp + 7 * j, f_in + 4 * j, f_out + 4 * j,
                       out + 4 * j)) {
      out[4 * j] = -1.0;
      bad = 1;
    }
  return bad;
}
"""


class TubeFilterC:
    """The compiled filter for one barrier function, bound to its buffers (one ctypes call per step).

    Raises :class:`~fieldkit.errors.CompileError` (no compiler, compilation failed) like
    :func:`~fieldkit.compile.codecache.compile_function`.
    """

    def __init__(self, hocbf: Any, x: np.ndarray, theta: np.ndarray, const: np.ndarray, qp: np.ndarray,
                 f_in: np.ndarray, f: np.ndarray, out: np.ndarray, cache_dir: Path | None = None) -> None:
        name = hocbf.name()
        source = _SOURCE.replace("FK_HOCBF", name)
        library = compile_function(hocbf, cache_dir, extra_source=source)
        self.library = library
        self._lib = ctypes.CDLL(str(library))
        entry = self._lib.fk_tube_filter
        entry.argtypes = [ctypes.c_void_p] * 7
        entry.restype = ctypes.c_int
        self._entry = entry
        self._buffers = (x, theta, const, qp, f_in, f, out)  # kept alive with the pointers below
        self._ptrs = tuple(b.ctypes.data for b in self._buffers)

    def __call__(self) -> int:
        return int(self._entry(*self._ptrs))

    def batch_entry(self) -> Any:
        """``fk_tube_filter_batch(n, n_theta, x, theta, const, qp, f_in, f, out)``: the filter over ``n`` runs
        (arrays of one row per run), the same code per run; 1 when a run's barrier failed (its status -1)."""
        entry = self._lib.fk_tube_filter_batch
        entry.argtypes = [ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 7
        entry.restype = ctypes.c_int
        return entry
