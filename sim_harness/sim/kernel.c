/*
 * Fly Safe TVC bench plant kernel: two EMA axes on one gimbal, integrated
 * with fixed-step RK4, plus the 1 kHz Teensy position loop.
 *
 * Units are SI throughout (rad, rad/s, A, V, N, N m, m).  Parameter, state
 * and output layouts are defined once below with X-macros; the Python side
 * (sim_harness/kernel.py) reads the name lists at load time, so the two can
 * never disagree about an index.
 *
 * Physics per axis k (see docs/simulator.md for the derivation):
 *   spring   F_k  = k_s (L_g th_k - s_k(beta)) + d_s (L_g thd_k - ds_k/dt)
 *   motor    J_a thdd_k = k_t i_k - T_fric_k - L_g F_k eff(P_k) + d_motor_k
 *   nozzle   J_e,k bdd_k = sum_j F_j ds_j/dbeta_k - b_e bd_k + tau_grav,k + d_nozzle_k
 *   winding  L di_k/dt = v_k - R i_k - k_b thd_k
 *   drive    v = PI(i_target - i_f), i_f first-order current-sense filter,
 *            i_target = velocity PI(omega_cmd - thd), limited to +-i_max
 * where s_k(beta) is the exact stroke of actuator k on the two-angle gimbal.
 */
#include <math.h>
#include <stddef.h>

#define AXIS_PARAMS(X) \
  X(R) X(L) X(k_t) X(k_b) X(J_a) X(b_a) X(L_g) X(eta) X(k_s) X(d_s) \
  X(J_e) X(b_e) \
  X(fric_static) X(fric_coulomb) X(fric_stribeck_speed) X(fric_sigma0) X(fric_sigma1) \
  X(attach_x) X(attach_y) X(attach_z) X(anchor_x) X(anchor_y) X(anchor_z) \
  X(cur_kp) X(cur_ki) X(cur_filter_w) X(v_supply) X(i_max) \
  X(vel_kp) X(vel_ki) X(omega_max) \
  X(pos_kp) X(pos_ff) X(omega_cmd_step) X(counts_per_rad) X(count_phase) \
  X(limit_angle) X(limit_action) X(mode)

#define GLOBAL_PARAMS(X) \
  X(gravity_torque) X(eta_power_eps) X(dt) X(substeps_per_row) X(rows_per_tick)

/* continuous states, integrated by RK4 */
#define CONT_STATES(X) \
  X(theta) X(theta_dot) X(beta) X(beta_dot) X(i) X(i_f) X(x_ci) X(x_vi) X(z)

/* discrete (firmware and fault-hold) states, updated once per row or tick */
#define DISC_STATES(X) \
  X(tripped) X(hold_counts) X(hold_isense) X(hold_power) \
  X(held_counts) X(held_isense) X(held_power) X(prev_ref) X(omega_cmd) \
  X(last_i_cmd) X(tick_count)

/* per-row outputs, sampled at the start of each log row */
#define OUTPUTS(X) \
  X(theta) X(theta_dot) X(beta) X(beta_dot) X(i) X(i_f) X(i_cmd) X(i_target) \
  X(omega_cmd) X(voltage) X(force) X(stroke) X(friction) X(counts_loop) \
  X(limit_pos) X(limit_neg) X(tripped)

/* per-row inputs: disturbance torques */
#define DIST_INPUTS(X) X(d_motor) X(d_nozzle)

/* per-row physical-mode fault channels, each (offset, scale, hold) */
#define FAULT_CHANNELS(X) X(counts) X(isense) X(power)

#define ENUM_P(n) P_##n,
#define ENUM_G(n) G_##n,
#define ENUM_S(n) S_##n,
#define ENUM_D(n) D_##n,
#define ENUM_O(n) O_##n,
#define ENUM_I(n) I_##n,
#define ENUM_F(n) F_##n,
#define STR(n) #n ","
enum { AXIS_PARAMS(ENUM_P) NP };
enum { GLOBAL_PARAMS(ENUM_G) NG };
enum { CONT_STATES(ENUM_S) NS };
enum { DISC_STATES(ENUM_D) ND };
enum { OUTPUTS(ENUM_O) NO };
enum { DIST_INPUTS(ENUM_I) NI };
enum { FAULT_CHANNELS(ENUM_F) NF };
#define NFV (3 * NF)   /* fault values per axis and row */
#define NAX 2

const char *sim_axis_param_names(void) { return AXIS_PARAMS(STR); }
const char *sim_global_param_names(void) { return GLOBAL_PARAMS(STR); }
const char *sim_cont_state_names(void) { return CONT_STATES(STR); }
const char *sim_disc_state_names(void) { return DISC_STATES(STR); }
const char *sim_output_names(void) { return OUTPUTS(STR); }
const char *sim_dist_input_names(void) { return DIST_INPUTS(STR); }
const char *sim_fault_channel_names(void) { return FAULT_CHANNELS(STR); }

enum { MODE_POSITION = 0, MODE_CURRENT = 1 };
enum { LIMIT_HOLD = 0, LIMIT_DISABLE = 1 };

/* Inputs held constant over one row of substeps. */
typedef struct {
  double omega_cmd[NAX];     /* velocity set-point from the Teensy, rad/s */
  double i_demand[NAX];      /* current demand in current mode, A */
  double dist[NAX][NI];      /* disturbance torques, N m */
  double fault[NAX][NFV];    /* (offset, scale, hold) per channel */
  double held[NAX][NF];      /* captured values for stuck-at faults */
  int tripped[NAX];
} inputs_t;

/* Auxiliary outputs of one derivative evaluation. */
typedef struct {
  double i_cmd[NAX], i_target[NAX], voltage[NAX], force[NAX], stroke[NAX], friction[NAX];
} aux_t;

/* Constants derived once per call from the parameters (inverses, lengths). */
typedef struct {
  double inv_L[NAX], inv_Ja[NAX], inv_Je[NAX], l0[NAX], inv_vs[NAX], inv_sigma0[NAX];
  double c_drive[NAX], c_back[NAX];   /* 1/eta - 1 and 1 - eta */
  double inv_eps;
} derived_t;

static void derive(const double *P, const double *G, derived_t *D)
{
  for (int k = 0; k < NAX; k++) {
    const double *p = P + k * NP;
    double dx = p[P_attach_x] - p[P_anchor_x], dy = p[P_attach_y] - p[P_anchor_y],
           dz = p[P_attach_z] - p[P_anchor_z];
    D->inv_L[k] = 1.0 / p[P_L];
    D->inv_Ja[k] = 1.0 / p[P_J_a];
    D->inv_Je[k] = 1.0 / p[P_J_e];
    D->l0[k] = sqrt(dx * dx + dy * dy + dz * dz);
    D->inv_vs[k] = 1.0 / p[P_fric_stribeck_speed];
    D->inv_sigma0[k] = p[P_fric_sigma0] > 0.0 ? 1.0 / p[P_fric_sigma0] : 0.0;
    D->c_drive[k] = 1.0 / p[P_eta] - 1.0;
    D->c_back[k] = 1.0 - p[P_eta];
  }
  D->inv_eps = 1.0 / G[G_eta_power_eps];
}

static double clampd(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* A fault channel applied to a clean value x: held value, or (1+scale) x + offset. */
static double faulted(const double *fv, int ch, double held, double x)
{
  if (fv[3 * ch + 2] > 0.5) return held;
  return (1.0 + fv[3 * ch + 1]) * x + fv[3 * ch + 0];
}

/*
 * Exact gimbal kinematics, given sin/cos of beta_pitch (sp, cp) and
 * beta_yaw (sb, cb).  Nozzle attitude R = Ry(beta_pitch) Rx(beta_yaw);
 * actuator k joins the vehicle anchor a_k to the nozzle point R p_k, its
 * stroke is s_k = |R p_k - a_k| - |p_k - a_k| and J[k][j] = ds_k/dbeta_j.
 */
static void geometry(const double *P, const derived_t *D, double sp, double cp, double sb, double cb,
                     double s[NAX], double J[NAX][NAX])
{
  double R[3][3] = {{cp, sp * sb, sp * cb}, {0, cb, -sb}, {-sp, cp * sb, cp * cb}};
  double Rp[3][3] = {{-sp, cp * sb, cp * cb}, {0, 0, 0}, {-cp, -sp * sb, -sp * cb}};
  double Rb[3][3] = {{0, sp * cb, -sp * sb}, {0, -sb, -cb}, {0, cp * cb, -cp * sb}};
  for (int k = 0; k < NAX; k++) {
    const double *p = P + k * NP;
    double p0[3] = {p[P_attach_x], p[P_attach_y], p[P_attach_z]};
    double a[3] = {p[P_anchor_x], p[P_anchor_y], p[P_anchor_z]};
    double dp = 0, db = 0, l = 0;
    for (int r = 0; r < 3; r++) {
      double d = R[r][0] * p0[0] + R[r][1] * p0[1] + R[r][2] * p0[2] - a[r];
      l += d * d;
      dp += d * (Rp[r][0] * p0[0] + Rp[r][1] * p0[1] + Rp[r][2] * p0[2]);
      db += d * (Rb[r][0] * p0[0] + Rb[r][1] * p0[1] + Rb[r][2] * p0[2]);
    }
    l = sqrt(l);
    double il = 1.0 / l;
    s[k] = l - D->l0[k];
    J[k][0] = dp * il;
    J[k][1] = db * il;
  }
}

void sim_geometry(const double *P, const double *G, long n, const double *beta, double *s, double *J)
{
  derived_t D;
  derive(P, G, &D);
  for (long m = 0; m < n; m++) {
    double Jm[NAX][NAX];
    const double *b = beta + NAX * m;
    geometry(P, &D, sin(b[0]), cos(b[0]), sin(b[1]), cos(b[1]), s + NAX * m, Jm);
    for (int k = 0; k < NAX; k++)
      for (int j = 0; j < NAX; j++) J[4 * m + 2 * k + j] = Jm[k][j];
  }
}

/* Boundary of the elasto-plastic friction element: |z| <= g(v)/sigma0,
 * g(v) = T_c + (T_s - T_c) / (1 + (v/v_s)^2)  (Lorentzian Stribeck curve, N m). */
static double friction_zmax(const double *p, const derived_t *D, int k, double v)
{
  double r = v * D->inv_vs[k];
  double g = p[P_fric_coulomb] + (p[P_fric_static] - p[P_fric_coulomb]) / (1.0 + r * r);
  return g * D->inv_sigma0[k];
}

static void deriv(const double *P, const double *G, const derived_t *D, const double *x,
                  const inputs_t *u, double *dx, aux_t *aux)
{
  double s[NAX], J[NAX][NAX], F[NAX];
  double bp = x[S_beta], by = x[NS + S_beta];
  double sp = sin(bp), cp = cos(bp), sb = sin(by), cb = cos(by);
  geometry(P, D, sp, cp, sb, cb, s, J);
  for (int k = 0; k < NAX; k++) {
    const double *p = P + k * NP;
    const double *xk = x + k * NS;
    double sdot = J[k][0] * x[S_beta_dot] + J[k][1] * x[NS + S_beta_dot];
    F[k] = p[P_k_s] * (p[P_L_g] * xk[S_theta] - s[k]) + p[P_d_s] * (p[P_L_g] * xk[S_theta_dot] - sdot);
  }
  double gt = G[G_gravity_torque];
  double tau_g[NAX] = {-gt * sp * cb, -gt * cp * sb};

  for (int k = 0; k < NAX; k++) {
    const double *p = P + k * NP;
    const double *xk = x + k * NS;
    const double *fv = u->fault[k];
    double *dk = dx + k * NS;
    double thd = xk[S_theta_dot];
    double imax = p[P_i_max];

    /* drive velocity loop (or direct current demand), conditional anti-windup */
    double i_cmd, dx_vi = 0.0;
    int current_mode = (int)p[P_mode] == MODE_CURRENT;
    if (u->tripped[k] && (current_mode || (int)p[P_limit_action] == LIMIT_DISABLE)) {
      i_cmd = 0.0;   /* a tripped switch cuts the demand (no speed loop to hold with in current mode) */
    } else if (current_mode) {
      i_cmd = clampd(u->i_demand[k], -imax, imax);
    } else {
      double e = u->omega_cmd[k] - thd;
      double un = p[P_vel_kp] * e + xk[S_x_vi];
      i_cmd = clampd(un, -imax, imax);
      dx_vi = (un != i_cmd && un * e > 0) ? 0.0 : p[P_vel_ki] * e;
    }
    /* power unit: additive/scale/stuck fault on the regulated current (f1_PS) */
    double i_tgt = clampd(faulted(fv, F_power, u->held[k][F_power], i_cmd), -imax, imax);
    /* drive current sensor (sensor 1) and its sensing filter */
    double i_s = faulted(fv, F_isense, u->held[k][F_isense], xk[S_i]);
    double di_f = p[P_cur_filter_w] * (i_s - xk[S_i_f]);
    double e_i = i_tgt - xk[S_i_f];
    double vn = p[P_cur_kp] * e_i + xk[S_x_ci];
    double v = clampd(vn, -p[P_v_supply], p[P_v_supply]);
    double dx_ci = (vn != v && vn * e_i > 0) ? 0.0 : p[P_cur_ki] * e_i;
    double di = (v - p[P_R] * xk[S_i] - p[P_k_b] * thd) * D->inv_L[k];

    /* elasto-plastic friction (Dupont et al. 2002): presliding spring sigma0
     * on the bristle state z, |z| bounded by the Stribeck curve, with
     * speed-dependent presliding damping as in LuGre variants */
    double zdot = 0.0, T_f = p[P_b_a] * thd;
    if (p[P_fric_sigma0] > 0.0) {
      double zmax = friction_zmax(p, D, k, thd);
      double z = clampd(xk[S_z], -zmax, zmax);   /* bounded by the Stribeck curve at this speed */
      double r = thd * D->inv_vs[k];
      zdot = (fabs(z) >= zmax && z * thd > 0) ? 0.0 : thd;
      /* micro-damping acts in presliding only: sigma1 / (1 + (v/v_s)^2) */
      T_f += p[P_fric_sigma0] * z + p[P_fric_sigma1] / (1.0 + r * r) * zdot;
    }
    /* screw efficiency: L_g F / eta when the motor drives the load,
     * L_g F eta when the load back-drives it; blended smoothly by the
     * algebraic sigmoid x / sqrt(1 + x^2) of the screw power x = P / eps. */
    double pw = p[P_L_g] * F[k] * thd;
    double c = pw > 0 ? D->c_drive[k] : D->c_back[k];
    double xr = pw * D->inv_eps;
    double T_load = p[P_L_g] * F[k] * (1.0 + c * xr / sqrt(1.0 + xr * xr));

    double tau_n = F[0] * J[0][k] + F[1] * J[1][k] - p[P_b_e] * xk[S_beta_dot] + tau_g[k]
                   + u->dist[k][I_d_nozzle];

    dk[S_theta] = thd;
    dk[S_theta_dot] = (p[P_k_t] * xk[S_i] - T_f - T_load + u->dist[k][I_d_motor]) * D->inv_Ja[k];
    dk[S_beta] = xk[S_beta_dot];
    dk[S_beta_dot] = tau_n * D->inv_Je[k];
    dk[S_i] = di;
    dk[S_i_f] = di_f;
    dk[S_x_ci] = dx_ci;
    dk[S_x_vi] = dx_vi;
    dk[S_z] = zdot;
    if (aux) {
      aux->i_cmd[k] = i_cmd;
      aux->i_target[k] = i_tgt;
      aux->voltage[k] = v;
      aux->force[k] = F[k];
      aux->stroke[k] = s[k];
      aux->friction[k] = T_f;
    }
  }
}

/* Derivative for linearisation and tests: u_flat = per axis
 * [omega_cmd, i_demand, d_motor, d_nozzle, tripped, fault values (NFV)]. */
int sim_input_width(void) { return 5 + NFV; }

void sim_derivative(const double *P, const double *G, const double *x, const double *u_flat,
                    double *dx, double *aux_flat)
{
  inputs_t u = {0};
  int w = sim_input_width();
  for (int k = 0; k < NAX; k++) {
    const double *uk = u_flat + k * w;
    u.omega_cmd[k] = uk[0];
    u.i_demand[k] = uk[1];
    u.dist[k][I_d_motor] = uk[2];
    u.dist[k][I_d_nozzle] = uk[3];
    u.tripped[k] = uk[4] > 0.5;
    for (int j = 0; j < NFV; j++) u.fault[k][j] = uk[5 + j];
  }
  aux_t a;
  derived_t D;
  derive(P, G, &D);
  deriv(P, G, &D, x, &u, dx, &a);
  if (aux_flat)
    for (int k = 0; k < NAX; k++) {
      double *o = aux_flat + 6 * k;
      o[0] = a.i_cmd[k]; o[1] = a.i_target[k]; o[2] = a.voltage[k];
      o[3] = a.force[k]; o[4] = a.stroke[k]; o[5] = a.friction[k];
    }
}

static void rk4(const double *P, const double *G, const derived_t *D, double *x, const inputs_t *u,
                double h)
{
  double k1[NAX * NS], k2[NAX * NS], k3[NAX * NS], k4[NAX * NS], t[NAX * NS];
  deriv(P, G, D, x, u, k1, NULL);
  for (int j = 0; j < NAX * NS; j++) t[j] = x[j] + 0.5 * h * k1[j];
  deriv(P, G, D, t, u, k2, NULL);
  for (int j = 0; j < NAX * NS; j++) t[j] = x[j] + 0.5 * h * k2[j];
  deriv(P, G, D, t, u, k3, NULL);
  for (int j = 0; j < NAX * NS; j++) t[j] = x[j] + h * k3[j];
  deriv(P, G, D, t, u, k4, NULL);
  for (int j = 0; j < NAX * NS; j++) x[j] += h / 6.0 * (k1[j] + 2 * k2[j] + 2 * k3[j] + k4[j]);
  /* project the friction element back onto its admissible set */
  for (int k = 0; k < NAX; k++) {
    const double *p = P + k * NP;
    double *xk = x + k * NS;
    if (p[P_fric_sigma0] > 0.0) {
      double zmax = friction_zmax(p, D, k, xk[S_theta_dot]);
      xk[S_z] = clampd(xk[S_z], -zmax, zmax);
    } else {
      xk[S_z] = 0.0;
    }
  }
}

/* Encoder count of a motor angle: floor(theta * counts_per_rad + phase). */
static double encoder_counts(const double *p, double theta)
{
  return floor(theta * p[P_counts_per_rad] + p[P_count_phase]);
}

/* Capture a stuck-at value on the rising edge of a hold flag. */
static void capture_hold(double *xd, int hold_state, int held_state, double hold_flag, double value)
{
  if (hold_flag > 0.5) {
    if (xd[hold_state] < 0.5) xd[held_state] = value;
    xd[hold_state] = 1.0;
  } else {
    xd[hold_state] = 0.0;
  }
}

/*
 * Run n_ticks firmware ticks (rows_per_tick log rows each, substeps_per_row
 * RK4 steps per row).  cmd[n_ticks][NAX]: position reference in encoder
 * counts (position mode) or current demand in A (current mode).
 * dist[n_rows][NAX][NI], faults[n_rows][NAX][NFV]; xc[NAX][NS] and
 * xd[NAX][ND] carry the state across calls; outputs go to
 * out[NAX][NO][n_total] at rows row0 .. row0 + n_rows - 1 (column layout).
 * Returns 0, or -1 if the state became non-finite.
 */
int sim_run(const double *P, const double *G, long n_ticks, const double *cmd,
            const double *dist, const double *faults, double *xc, double *xd, double *out,
            long row0, long n_total)
{
#define OUT(row, ax, o) out[((long)(ax) * NO + (o)) * n_total + row0 + (row)]
  int rpt = (int)G[G_rows_per_tick], spr = (int)G[G_substeps_per_row];
  double h = G[G_dt];
  double ts = h * spr * rpt;
  inputs_t u = {0};
  aux_t a;
  derived_t D;
  derive(P, G, &D);
  double dxs[NAX * NS];
  for (long k = 0; k < n_ticks; k++) {
    /* ---- Teensy tick: limit switches, encoder, position loop ---- */
    for (int ax = 0; ax < NAX; ax++) {
      const double *p = P + ax * NP;
      double *d = xd + ax * ND;
      double *x = xc + ax * NS;
      const double *fv = faults + (k * rpt) * NAX * NFV + ax * NFV;
      if (fabs(x[S_beta]) > p[P_limit_angle]) d[D_tripped] = 1.0;
      double counts = encoder_counts(p, x[S_theta]);
      capture_hold(d, D_hold_counts, D_held_counts, fv[3 * F_counts + 2], counts);
      double cl = (d[D_hold_counts] > 0.5) ? d[D_held_counts]
                  : floor((1.0 + fv[3 * F_counts + 1]) * counts + fv[3 * F_counts + 0] + 0.5);
      double c = cmd[k * NAX + ax];
      if ((int)p[P_mode] == MODE_CURRENT) {
        u.i_demand[ax] = c;
        d[D_omega_cmd] = 0.0;
      } else {
        double ff = (d[D_tick_count] > 0.5) ? (c - d[D_prev_ref]) / p[P_counts_per_rad] / ts : 0.0;
        double w = p[P_pos_kp] * (c - cl) / p[P_counts_per_rad] + p[P_pos_ff] * ff;
        w = clampd(w, -p[P_omega_max], p[P_omega_max]);
        if (p[P_omega_cmd_step] > 0) w = p[P_omega_cmd_step] * floor(w / p[P_omega_cmd_step] + 0.5);
        if (d[D_tripped] > 0.5) w = 0.0;
        d[D_omega_cmd] = w;
      }
      d[D_prev_ref] = c;
      d[D_tick_count] += 1.0;
      u.omega_cmd[ax] = d[D_omega_cmd];
      u.tripped[ax] = d[D_tripped] > 0.5;
      OUT(k * rpt, ax, O_counts_loop) = cl;
    }
    /* ---- log rows inside the tick: drive and plant ---- */
    for (int r = 0; r < rpt; r++) {
      long row = k * rpt + r;
      for (int ax = 0; ax < NAX; ax++) {
        double *d = xd + ax * ND;
        const double *fv = faults + row * NAX * NFV + ax * NFV;
        for (int j = 0; j < NFV; j++) u.fault[ax][j] = fv[j];
        for (int j = 0; j < NI; j++) u.dist[ax][j] = dist[row * NAX * NI + ax * NI + j];
        capture_hold(d, D_hold_isense, D_held_isense, fv[3 * F_isense + 2], xc[ax * NS + S_i]);
        capture_hold(d, D_hold_power, D_held_power, fv[3 * F_power + 2], d[D_last_i_cmd]);
        u.held[ax][F_isense] = d[D_held_isense];
        u.held[ax][F_power] = d[D_held_power];
      }
      deriv(P, G, &D, xc, &u, dxs, &a);
      for (int ax = 0; ax < NAX; ax++) {
        const double *p = P + ax * NP;
        const double *x = xc + ax * NS;
        double *d = xd + ax * ND;
        OUT(row, ax, O_theta) = x[S_theta];
        OUT(row, ax, O_theta_dot) = x[S_theta_dot];
        OUT(row, ax, O_beta) = x[S_beta];
        OUT(row, ax, O_beta_dot) = x[S_beta_dot];
        OUT(row, ax, O_i) = x[S_i];
        OUT(row, ax, O_i_f) = x[S_i_f];
        OUT(row, ax, O_i_cmd) = a.i_cmd[ax];
        OUT(row, ax, O_i_target) = a.i_target[ax];
        OUT(row, ax, O_omega_cmd) = d[D_omega_cmd];
        OUT(row, ax, O_voltage) = a.voltage[ax];
        OUT(row, ax, O_force) = a.force[ax];
        OUT(row, ax, O_stroke) = a.stroke[ax];
        OUT(row, ax, O_friction) = a.friction[ax];
        if (r > 0) OUT(row, ax, O_counts_loop) = OUT(k * rpt, ax, O_counts_loop);
        OUT(row, ax, O_limit_pos) = x[S_beta] > p[P_limit_angle];
        OUT(row, ax, O_limit_neg) = x[S_beta] < -p[P_limit_angle];
        OUT(row, ax, O_tripped) = d[D_tripped];
        d[D_last_i_cmd] = a.i_cmd[ax];
      }
      for (int s = 0; s < spr; s++) rk4(P, G, &D, xc, &u, h);
      for (int j = 0; j < NAX * NS; j++)
        if (!isfinite(xc[j])) return -1;
    }
  }
  return 0;
#undef OUT
}
