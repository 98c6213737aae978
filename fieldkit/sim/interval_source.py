"""The C of the compiled control intervals (:mod:`fieldkit.sim.interval`), compiled with casadi's plant step.

``FK_STEP`` stands for the name of the generated plant-step function; every
entry loops over the runs, so one library serves every batch size:

- ``FK_STEP_batch``: one plant step of R runs (the numpy path's plant);
- ``FK_STEP_interval``: a control interval in a seeded disturbance process
  (waves, wind, current, the process's noise handed in);
- ``FK_STEP_table``: a control interval in a water given as tables (a
  reconstructed disturbance and current), rotated into the simulated body frame.
"""

SOURCE = r"""
static void fk_wind(const double* c, double s, double psi, double u, double v, double* tau) {
  double rel = c[10] - psi;
  double u_rw = u - c[9] * cos(rel), v_rw = v - c[9] * sin(rel);
  double vrw2 = u_rw * u_rw + v_rw * v_rw;
  double gamma = -atan2(v_rw, u_rw);
  double cdl = fabs(gamma) <= 1.5707963267948966 ? c[15] : c[16];
  double cdl_lateral = cdl * c[12] / c[13];
  double s2 = sin(2.0 * gamma);
  double den = 1.0 - 0.5 * c[18] * (1.0 - cdl_lateral / c[17]) * (s2 * s2);
  double cx = -cdl * cos(gamma) / den, cy = c[17] * sin(gamma) / den;
  double cn = -0.18 * (gamma - copysign(1.5707963267948966, gamma)) * cy;
  double q = 0.5 * c[11] * vrw2;
  tau[0] = tau[0] + s * (q * cx * c[12]);
  tau[1] = tau[1] + s * (q * cy * c[13]);
  tau[2] = tau[2] + s * (q * cn * c[13] * c[14]);
}

static double fk_clip(double x, double lo, double hi) { x = x < lo ? lo : x; return x > hi ? hi : x; }

/* The water of one run and plant step: current nu and force tau at the state, then the process advanced. */
static void fk_water(const double* c, int flags, double dt, double sq, const double* x, double* S,
                     const double* xi, double* nu, double* tau) {
  double psi = x[2], u = x[3], v = x[4], s = S[7];
  nu[0] = nu[1] = nu[2] = 0.0; tau[0] = tau[1] = tau[2] = 0.0;
  if (flags & 4) { double rel = c[23] - psi; nu[0] = S[6] * cos(rel); nu[1] = S[6] * sin(rel); }
  if (flags & 1) {
    double F = S[1] + S[4], Nw = S[3] + S[5], rel = c[8] - psi;
    tau[0] = 0.0 + F * cos(rel); tau[1] = 0.0 + F * sin(rel); tau[2] = 0.0 + Nw;
  }
  if (flags & 2) fk_wind(c, s, psi, u, v, tau);
  if (flags & 1) {
    double speed = hypot(u, v), hot = psi + atan2(v, u);
    double oe = fk_clip(fabs(c[0] - c[25] * speed * cos(c[8] - hot)), 1e-3, INFINITY);
    int k;
    for (k = 0; k < 2; ++k) {
      double* st = S + 2 * k;
      double sigma = k == 0 ? c[3] : c[4];
      double xdd = -(oe * oe) * st[0] - 2.0 * c[1] * oe * st[1];
      double x0 = st[0];
      st[0] = x0 + dt * st[1];
      st[1] = st[1] + dt * xdd + s * c[2] * sigma * sq * xi[k];
    }
    for (k = 0; k < 2; ++k) {
      double scale_k = k == 0 ? 1.0 : c[26];
      double dmax = s * (k == 0 ? c[6] : c[7]);
      S[4 + k] = fk_clip(S[4 + k] + s * c[5] * scale_k * sq * xi[2 + k], -dmax, dmax);
    }
  }
  if (flags & 4) {
    double vc = S[6] + dt * (-c[19] * (S[6] - s * c[20])) + s * c[21] * sq * xi[4];
    S[6] = fk_clip(vc, 0.0, s * c[22]);
  }
}

/* One plant step of R runs (the numpy path's plant): out and xdot (R, 6) from x, f, p, nu, tau. */
CASADI_SYMBOL_EXPORT int FK_STEP_batch(int R, double h, const double* X, const double* Fd, const double* P,
    const double* NU, const double* TAU, double* OUT, double* XDOT) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  int j;
  FK_STEP_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  {
    const casadi_real* arg[sz_arg > 6 ? sz_arg : 6];
    casadi_real* res[sz_res > 2 ? sz_res : 2];
    casadi_int iw[sz_iw > 1 ? sz_iw : 1];
    casadi_real w[sz_w > 1 ? sz_w : 1];
    for (j = 0; j < R; ++j) {
      arg[0] = X + 6 * j; arg[1] = Fd + 4 * j; arg[2] = P + 9 * j; arg[3] = NU + 3 * j; arg[4] = TAU + 3 * j;
      arg[5] = &h; res[0] = OUT + 6 * j; res[1] = XDOT + 6 * j;
      FK_STEP(arg, res, iw, w, 0);
    }
  }
  return 0;
}

/* The water of one run and plant step from tables (inertial X, Y, N and current uc, vc on the plant grid, at
   g and q, n_grid apart; q NULL without a current), turned into the body frame of the simulated heading: the
   numpy path's TableDisturbance, the same expressions in the same order. rec: the inertial current recorded. */
static void fk_table_water(const double* g, const double* q, long n_grid, const double* x, double* nu, double* tau,
                           double* rec) {
  double c = cos(x[2]), sn = sin(x[2]), uc = 0.0, vc = 0.0;
  tau[0] = c * g[0] + sn * g[n_grid]; tau[1] = -sn * g[0] + c * g[n_grid]; tau[2] = g[2 * n_grid];
  nu[0] = nu[1] = nu[2] = 0.0;
  if (q) {
    uc = q[0]; vc = q[n_grid];
    nu[0] = c * uc + sn * vc; nu[1] = -sn * uc + c * vc;
  }
  rec[0] = uc; rec[1] = vc;
}

/* One control interval of R runs in one of two waters: the disturbance process (c, S, noise: fk_water) or, when
   grid is given, the tables (grid, cur, n_grid, from plant step s0 on: fk_table_water). Per plant step and run:
   the water, casadi's plant step, the IMU row when one is due, the check, and the disturbance table's sum
   (divided into the interval's mean at the end). Returns -1, or the plant step that made run *bad's state
   non-finite. */
static int fk_interval(int R, int substeps, double dt, double t0, int imu_every, int imu_stride, int imu_row0,
    int dist_stride, int dist_row, const double* P, const double* Fd, double* X, double* dist, double* imu,
    int* bad, const double* c, double* S, const double* noise, const double* grid, const double* cur,
    long n_grid, long s0) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  int i, j, m, flags = grid ? 0 : (int)c[24];
  double sq = sqrt(dt), h = dt, cd = grid ? 0.0 : cos(c[23]), sd = grid ? 0.0 : sin(c[23]);
  FK_STEP_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  for (j = 0; j < R; ++j) for (m = 0; m < 5; ++m) dist[(j * dist_stride + dist_row) * 5 + m] = 0.0;
  {
    const casadi_real* arg[sz_arg > 6 ? sz_arg : 6];
    casadi_real* res[sz_res > 2 ? sz_res : 2];
    casadi_int iw[sz_iw > 1 ? sz_iw : 1];
    casadi_real w[sz_w > 1 ? sz_w : 1];
    double nu[3], tau[3], out[6], xdot[6], rec[2];
    for (i = 0; i < substeps; ++i) {
      for (j = 0; j < R; ++j) {
        double* x = X + 6 * j;
        double* row = dist + (j * dist_stride + dist_row) * 5;
        if (grid) {
          fk_table_water(grid + (long)j * 3 * n_grid + s0 + i, cur ? cur + (long)j * 2 * n_grid + s0 + i : 0,
                         n_grid, x, nu, tau, rec);
        } else {
          fk_water(c, flags, dt, sq, x, S + 8 * j, noise + (j * substeps + i) * 5, nu, tau);
          rec[0] = (flags & 4) ? S[8 * j + 6] * cd : 0.0;
          rec[1] = (flags & 4) ? S[8 * j + 6] * sd : 0.0;
        }
        arg[0] = x; arg[1] = Fd + 4 * j; arg[2] = P + 9 * j; arg[3] = nu; arg[4] = tau; arg[5] = &h;
        res[0] = out; res[1] = xdot;
        FK_STEP(arg, res, iw, w, 0);
        if (imu_every > 0 && i % imu_every == 0) {
          double* r = imu + (j * imu_stride + imu_row0 + i / imu_every) * 4;
          r[0] = t0 + i * dt; r[1] = -x[5]; r[2] = xdot[3] - x[5] * x[4]; r[3] = xdot[4] + x[5] * x[3];
        }
        for (m = 0; m < 6; ++m) if (!isfinite(out[m])) { *bad = j; return i; }
        for (m = 0; m < 6; ++m) x[m] = out[m];
        row[0] = row[0] + tau[0]; row[1] = row[1] + tau[1]; row[2] = row[2] + tau[2];
        row[3] = row[3] + rec[0]; row[4] = row[4] + rec[1];
      }
    }
  }
  for (j = 0; j < R; ++j) for (m = 0; m < 5; ++m) dist[(j * dist_stride + dist_row) * 5 + m] /= substeps;
  return -1;
}

/* One control interval of R runs in the disturbance process (see fk_interval). */
CASADI_SYMBOL_EXPORT int FK_STEP_interval(int R, int substeps, double dt, double t0, int imu_every,
    int imu_stride, int imu_row0, int dist_stride, int dist_row, const double* c, const double* P,
    const double* Fd, double* X, double* S, const double* noise, double* dist, double* imu, int* bad) {
  return fk_interval(R, substeps, dt, t0, imu_every, imu_stride, imu_row0, dist_stride, dist_row, P, Fd, X, dist,
                     imu, bad, c, S, noise, 0, 0, 0, 0);
}

/* One control interval of R runs in a water given as tables ((R, 3, n_grid) forces and (R, 2, n_grid) currents
   or NULL, from plant step s0 on; see fk_interval). */
CASADI_SYMBOL_EXPORT int FK_STEP_table(int R, int substeps, double dt, double t0, int imu_every, int imu_stride,
    int imu_row0, int dist_stride, int dist_row, int n_grid, int s0, const double* P, const double* Fd, double* X,
    const double* grid, const double* cur, double* dist, double* imu, int* bad) {
  return fk_interval(R, substeps, dt, t0, imu_every, imu_stride, imu_row0, dist_stride, dist_row, P, Fd, X, dist,
                     imu, bad, 0, 0, 0, grid, cur, n_grid, s0);
}
"""
