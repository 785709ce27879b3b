/*
 * plant.c: SoftArmPlant in C. Mirrors plant/actuator.py, plant/dynamics.py, plant/simulate.py and
 * fmus/plant_fmu.py function by function, with the same order of floating-point operations (compiled
 * with -ffp-contract=off), so that it gives the Python FMU's numbers bit for bit, and the same messages.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "plant.h"

#define RV(name) (s->real[SA_VR_##name])


/* ------------------------------------------------------------------ plant/parameters.py */
static int require_positive(const char *name, double value, char *err, size_t size)
{
    if (!(isfinite(value) && value > 0.0)) {
        char r[32];
        snprintf(err, size, "%s = %s is not allowed: it must be finite and > 0", name, sa_repr(r, value));
        return -1;
    }
    return 0;
}

static int muscle_validate(const MuscleParameters *m, const char *joint, char *err, size_t size)
{
    const char *names[4] = {"K", "lmax", "lmin", "R"};
    const double values[4] = {m->K, m->lmax, m->lmin, m->R};
    char name[32], a[32], b[32];
    for (int i = 0; i < 4; i++) {
        snprintf(name, sizeof name, "%s%s", names[i], joint);
        if (require_positive(name, values[i], err, size) != 0) return -1;
    }
    if (!isfinite(m->q_off)) {
        snprintf(err, size, "q_off%s = %s is not allowed: it must be finite", joint, sa_repr(a, m->q_off));
        return -1;
    }
    if (m->lmin >= m->lmax) {
        snprintf(err, size, "lmin%s = %s m is not allowed: it must be < lmax%s = %s m", joint,
                 sa_repr(a, m->lmin), joint, sa_repr(b, m->lmax));
        return -1;
    }
    return 0;
}

static double muscle_k(const MuscleParameters *m) { return m->K * m->R; }
double muscle_q_lo(const MuscleParameters *m) { return m->q_off; }
double muscle_q_hi(const MuscleParameters *m) { return m->q_off + (m->lmax - m->lmin) / m->R; }

/* arm_from_values (fmus/plant_fmu.py) with ArmParameters.validate and base_tuple */
int arm_from_values(const Instance *s, ArmParameters *p, char *err, size_t size)
{
    p->m1 = RV(m1), p->m2 = RV(m2), p->l1 = RV(l1), p->l2 = RV(l2), p->I1 = RV(I1), p->I2 = RV(I2);
    p->g = RV(g), p->P_max = RV(P_max);
    p->joint1 = (MuscleParameters){RV(K1), RV(lmax1), RV(lmin1), RV(R1), RV(q_off1)};
    p->joint2 = (MuscleParameters){RV(K2), RV(lmax2), RV(lmin2), RV(R2), RV(q_off2)};
    const char *names[7] = {"m1", "m2", "l1", "l2", "I1", "I2", "P_max"};
    const double values[7] = {p->m1, p->m2, p->l1, p->l2, p->I1, p->I2, p->P_max};
    for (int i = 0; i < 7; i++)
        if (require_positive(names[i], values[i], err, size) != 0) return -1;
    if (!(isfinite(p->g) && p->g >= 0.0)) {
        char r[32];
        snprintf(err, size, "g = %s is not allowed: it must be finite and >= 0", sa_repr(r, p->g));
        return -1;
    }
    if (muscle_validate(&p->joint1, "1", err, size) != 0) return -1;
    if (muscle_validate(&p->joint2, "2", err, size) != 0) return -1;
    double lc1 = p->l1 / 2.0, lc2 = p->l2 / 2.0;
    p->base[0] = p->I1 + p->m1 * (lc1 * lc1) + p->I2 + p->m2 * (p->l1 * p->l1 + lc2 * lc2);
    p->base[1] = p->I2 + p->m2 * (lc2 * lc2);
    p->base[2] = p->m2 * p->l1 * lc2;
    p->base[3] = (p->m1 * lc1 + p->m2 * p->l1) * p->g;
    p->base[4] = p->m2 * lc2 * p->g;
    return 0;
}

/* ------------------------------------------------------------------ plant/actuator.py */
static void muscle_lengths(double q, const MuscleParameters *m, double *la, double *lb)
{
    double x = q - m->q_off;
    *la = m->lmax - m->R * x;
    *lb = m->lmin + m->R * x;
}

static double pair_torque(double q, double pa, double pb, const MuscleParameters *m)
{
    double x = q - m->q_off;
    double la = m->lmax - m->R * x;
    double lb = m->lmin + m->R * x;
    double lmin2 = m->lmin * m->lmin;
    return muscle_k(m) * ((la * la - lmin2) * pa - (lb * lb - lmin2) * pb);
}

static double pair_stiffness(double q, double pa, double pb, const MuscleParameters *m)
{
    double la, lb;
    muscle_lengths(q, m, &la, &lb);
    return 2.0 * muscle_k(m) * m->R * (la * pa + lb * pb);
}

static double clip_pressure(double value, double p_max)
{
    return value < 0.0 ? 0.0 : (value > p_max ? p_max : value);
}

/* ------------------------------------------------------------------ plant/dynamics.py */
/* math.cos/math.sin raise "math domain error" for an infinite argument (NaN passes through) */
static double py_cos(double x, int *domain_error)
{
    if (isinf(x)) *domain_error = 1;
    return cos(x);
}
static double py_sin(double x, int *domain_error)
{
    if (isinf(x)) *domain_error = 1;
    return sin(x);
}

static void joint_acceleration(double q1, double q2, double v1, double v2, double tau1, double tau2,
                               const ArmParameters *p, double *acc1, double *acc2, int *domain_error)
{
    double a1 = p->base[0], a2 = p->base[1], a3 = p->base[2], a4 = p->base[3], a5 = p->base[4];
    double c2 = py_cos(q2, domain_error), s2 = py_sin(q2, domain_error);
    double c12 = py_cos(q1 + q2, domain_error);
    double b11 = a1 + 2.0 * a3 * c2;
    double b12 = a2 + a3 * c2;
    double h = -a3 * s2;
    double r1 = tau1 - (h * v2 * v1 + h * (v1 + v2) * v2) - (a4 * py_cos(q1, domain_error) + a5 * c12);
    double r2 = tau2 + h * v1 * v1 - a5 * c12;
    double det = b11 * a2 - b12 * b12;
    *acc1 = (a2 * r1 - b12 * r2) / det;
    *acc2 = (b11 * r2 - b12 * r1) / det;
}

/* ------------------------------------------------------------------ plant/simulate.py */
static void derivative(const double x[4], const double P[4], const double tau_ext[2], const ArmParameters *p,
                       double out[4], int *domain_error)
{
    double q1 = x[0], q2 = x[1], v1 = x[2], v2 = x[3];
    double tau1 = pair_torque(q1, P[0], P[1], &p->joint1) + tau_ext[0];
    double tau2 = pair_torque(q2, P[2], P[3], &p->joint2) + tau_ext[1];
    double acc1, acc2;
    joint_acceleration(q1, q2, v1, v2, tau1, tau2, p, &acc1, &acc2, domain_error);
    out[0] = v1, out[1] = v2, out[2] = acc1, out[3] = acc2;
}

static void rk4(double x[4], const double P[4], const double tau_ext[2], double h, const ArmParameters *p,
                int *domain_error)
{
    double q1 = x[0], q2 = x[1], v1 = x[2], v2 = x[3];
    double hh = 0.5 * h;
    double a[4], b[4], c[4], d[4], y[4];
    derivative(x, P, tau_ext, p, a, domain_error);
    y[0] = q1 + hh * a[0], y[1] = q2 + hh * a[1], y[2] = v1 + hh * a[2], y[3] = v2 + hh * a[3];
    derivative(y, P, tau_ext, p, b, domain_error);
    y[0] = q1 + hh * b[0], y[1] = q2 + hh * b[1], y[2] = v1 + hh * b[2], y[3] = v2 + hh * b[3];
    derivative(y, P, tau_ext, p, c, domain_error);
    y[0] = q1 + h * c[0], y[1] = q2 + h * c[1], y[2] = v1 + h * c[2], y[3] = v2 + h * c[3];
    derivative(y, P, tau_ext, p, d, domain_error);
    double h6 = h / 6.0;
    x[0] = q1 + h6 * (a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0]);
    x[1] = q2 + h6 * (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1]);
    x[2] = v1 + h6 * (a[2] + 2.0 * b[2] + 2.0 * c[2] + d[2]);
    x[3] = v2 + h6 * (a[3] + 2.0 * b[3] + 2.0 * c[3] + d[3]);
}

static long long substep_count(double dt, double h_max)
{
    double n = ceil(dt / h_max * (1.0 - 1e-9));
    return n < 1.0 ? 1 : (long long)n;
}

/* advance_state; 0, or -1 on a math domain error (math.cos of an infinite angle) */
static int advance_state(double x[4], const double P[4], const double tau_ext[2], double dt, double h_max,
                         const ArmParameters *p)
{
    long long n = substep_count(dt, h_max);
    double h = dt / (double)n;
    int domain_error = 0;
    for (long long i = 0; i < n; i++) {
        rk4(x, P, tau_ext, h, p, &domain_error);
        if (domain_error) return -1;
    }
    return 0;
}

/* gravity (plant/dynamics.py): G(q) = (a4 cos q1 + a5 cos(q1 + q2), a5 cos(q1 + q2)) */
static void gravity(const double q[2], const ArmParameters *p, double G[2])
{
    double a4 = p->base[3], a5 = p->base[4];
    double c12 = cos(q[0] + q[1]);
    G[0] = a4 * cos(q[0]) + a5 * c12;
    G[1] = a5 * c12;
}

/* ------------------------------------------------------------------ plant/equilibrium.py */
static void muscle_phi(double q, const MuscleParameters *m, double *phi_a, double *phi_b)
{
    double la, lb;
    muscle_lengths(q, m, &la, &lb);
    double lmin2 = m->lmin * m->lmin;
    *phi_a = la * la - lmin2;
    *phi_b = lb * lb - lmin2;
}

/* solve_holding_pair: [[phi_a, -phi_b], [c_a, c_b]] P = [tau, s] by Cramer's rule, each operation in the
 * order of plant/equilibrium.py (one rounding per operation; -ffp-contract=off forbids fused multiply-adds) */
static void solve_holding_pair(double phi_a, double phi_b, double c_a, double c_b, double tau, double s,
                               double x[2])
{
    double det = phi_a * c_b + phi_b * c_a;
    x[0] = (tau * c_b + phi_b * s) / det;
    x[1] = (phi_a * s - c_a * tau) / det;
}

/* holding_pressures: [P1a, P1b, P2a, P2b] that hold the arm at rest at the angles q (inside the range,
 * checked by the caller) with the passive stiffness SA_HOLD_STIFFNESS_1, _2; not clipped */
static void holding_pressures(const double q[2], const ArmParameters *p, double pressures[4])
{
    const double wanted[2] = {SA_HOLD_STIFFNESS_1, SA_HOLD_STIFFNESS_2};
    const MuscleParameters *muscles[2] = {&p->joint1, &p->joint2};
    double torque[2];
    gravity(q, p, torque);
    for (int i = 0; i < 2; i++) {
        const MuscleParameters *m = muscles[i];
        double phi_a, phi_b, l_a, l_b;
        muscle_phi(q[i], m, &phi_a, &phi_b);
        muscle_lengths(q[i], m, &l_a, &l_b);
        double k = muscle_k(m);
        solve_holding_pair(phi_a, phi_b, 2.0 * m->R * l_a, 2.0 * m->R * l_b, torque[i] / k, wanted[i] / k,
                           pressures + 2 * i);
    }
}

/* ------------------------------------------------------------------ fmus/plant_fmu.py */
static const int PRESSURE_VRS[4] = {SA_VR_P1a, SA_VR_P1b, SA_VR_P2a, SA_VR_P2b};
static const char *const PRESSURE_NAMES[4] = {"P1a", "P1b", "P2a", "P2b"};

/* SoftArmSlave.finite_inputs */
static int finite_inputs(const Instance *s, const int *vrs, int n, double *out, char *err, size_t size)
{
    for (int i = 0; i < n; i++) out[i] = s->real[vrs[i]];
    for (int i = 0; i < n; i++) {
        if (!isfinite(out[i])) {
            char r[32];
            snprintf(err, size, "input %s = %s at t = %.9g s: inputs must be finite", SA_VARIABLES[vrs[i]].name,
                     sa_repr(r, out[i]), s->time);
            return -1;
        }
    }
    return 0;
}

static int applied_pressures(Instance *s, double applied[4], char *err, size_t size)
{
    double raw[4];
    if (finite_inputs(s, PRESSURE_VRS, 4, raw, err, size) != 0) return -1;
    double p_max = s->cache.arm.P_max;
    double *clipping = s->extra + X_CLIPPING;
    int any_clipping = clipping[0] != 0.0 || clipping[1] != 0.0 || clipping[2] != 0.0 || clipping[3] != 0.0;
    if (0.0 <= raw[0] && raw[0] <= p_max && 0.0 <= raw[1] && raw[1] <= p_max && 0.0 <= raw[2] &&
        raw[2] <= p_max && 0.0 <= raw[3] && raw[3] <= p_max && !any_clipping) {
        memcpy(applied, raw, sizeof raw);
        return 0;
    }
    for (int j = 0; j < 4; j++) {
        applied[j] = clip_pressure(raw[j], p_max);
        int clipped = applied[j] != raw[j];
        if (clipped && clipping[j] == 0.0) {
            char r[32];
            sa_warn(s, "input %s = %s Pa is outside [0, %g] Pa; applied clipped (logged once until it is back in range)",
                    PRESSURE_NAMES[j], sa_repr(r, raw[j]), p_max);
        }
        clipping[j] = clipped ? 1.0 : 0.0;
    }
    return 0;
}

static void publish(Instance *s, const double x[4])
{
    const ArmParameters *arm = &s->cache.arm;
    const double *P = s->extra + X_APPLIED;
    RV(q1) = x[0], RV(q2) = x[1], RV(q1dot) = x[2], RV(q2dot) = x[3];
    RV(S1) = pair_stiffness(x[0], P[0], P[1], &arm->joint1);
    RV(S2) = pair_stiffness(x[1], P[2], P[3], &arm->joint2);
    RV(tau1) = pair_torque(x[0], P[0], P[1], &arm->joint1);
    RV(tau2) = pair_torque(x[1], P[2], P[3], &arm->joint2);
}

static int check_h_max(double h_max, char *err, size_t size)
{
    if (!(SA_H_MAX_LO <= h_max && h_max <= SA_H_MAX_HI)) {
        char r[32];
        snprintf(err, size, "h_max = %s s is not allowed: it must lie in [%g, %g] s", sa_repr(r, h_max),
                 SA_H_MAX_LO, SA_H_MAX_HI);
        return -1;
    }
    return 0;
}

/* SoftArmPlant._held_pressures: the holding pressures at the angles q (1) if all four pressure inputs
 * still hold their start values (a host that set them, even one to another value, is obeyed: 0) */
static int held_pressures(Instance *s, const double q[2], int quiet, double held[4])
{
    for (int j = 0; j < 4; j++)
        if (!(s->real[PRESSURE_VRS[j]] == SA_VARIABLES[PRESSURE_VRS[j]].real_start)) return 0;
    const ArmParameters *arm = &s->cache.arm;
    holding_pressures(q, arm, held);
    double p_max = arm->P_max;
    char outside[400] = "";
    size_t used = 0;
    for (int j = 0; j < 4; j++) {
        if (!(0.0 <= held[j] && held[j] <= p_max))
            used += (size_t)snprintf(outside + used, sizeof outside - used, "%s%s = %.6g Pa", used ? ", " : "",
                                     PRESSURE_NAMES[j], held[j]);
    }
    if (used && !quiet) {
        char a[80], b[80];
        const double stiffness[2] = {SA_HOLD_STIFFNESS_1, SA_HOLD_STIFFNESS_2};
        sa_warn(s,
                "the posture q1_0, q2_0 = %s rad cannot be held with stiffness %s N.m/rad: %s outside [0, %g] Pa; "
                "applied clipped (set the pressure inputs to choose others)",
                sa_tuple(a, sizeof a, q, 2), sa_tuple(b, sizeof b, stiffness, 2), outside, p_max);
    }
    return 1;
}

static const int INITIAL_STATE_VRS[4] = {SA_VR_q1_0, SA_VR_q2_0, SA_VR_q1dot_0, SA_VR_q2dot_0};

int sa_model_initialize(Instance *s, char *err, size_t size)
{
    s->cache_valid = 0;
    if (arm_from_values(s, &s->cache.arm, err, size) != 0) return -1;
    s->cache_valid = 1;
    if (check_h_max(RV(h_max), err, size) != 0) return -1;
    double state[4];
    if (finite_inputs(s, INITIAL_STATE_VRS, 4, state, err, size) != 0) return -1;
    const MuscleParameters *m[2] = {&s->cache.arm.joint1, &s->cache.arm.joint2};
    for (int i = 0; i < 2; i++) {
        double lo = muscle_q_lo(m[i]), hi = muscle_q_hi(m[i]);
        if (!(lo <= state[i] && state[i] <= hi)) {
            char r[32];
            snprintf(err, size,
                     "initial state q%d_0 = %s rad is not allowed: it must lie in the joint's range [%.6g, %.6g] "
                     "rad (muscle lengths in [lmin, lmax])",
                     i + 1, sa_repr(r, state[i]), lo, hi);
            return -1;
        }
    }
    for (int j = 0; j < 4; j++) s->extra[X_CLIPPING + j] = 0.0;
    double held[4];
    if (held_pressures(s, state, 0, held)) /* the host set no pressures: hold the posture the parameters give */
        for (int j = 0; j < 4; j++) s->real[PRESSURE_VRS[j]] = held[j];
    double applied[4];
    if (applied_pressures(s, applied, err, size) != 0) return -1;
    memcpy(s->extra + X_APPLIED, applied, sizeof applied);
    publish(s, state);
    return 0;
}

void sa_model_initial_outputs(Instance *s)
{
    char err[SA_MESSAGE_SIZE];
    ArmParameters arm;
    if (arm_from_values(s, &arm, err, sizeof err) != 0) return;
    s->cache.arm = arm;
    s->cache_valid = 1;
    double p_max = arm.P_max;
    double state[4], given[4];
    if (finite_inputs(s, INITIAL_STATE_VRS, 4, state, err, sizeof err) != 0) return;
    const MuscleParameters *m[2] = {&arm.joint1, &arm.joint2};
    int in_range = muscle_q_lo(m[0]) <= state[0] && state[0] <= muscle_q_hi(m[0]) && muscle_q_lo(m[1]) <= state[1] &&
                   state[1] <= muscle_q_hi(m[1]);
    /* out of range: refused at exitInitializationMode; the preview shows the inputs as they are */
    int held = in_range && held_pressures(s, state, 1, given);
    if (!held && finite_inputs(s, PRESSURE_VRS, 4, given, err, sizeof err) != 0) return;
    for (int j = 0; j < 4; j++) s->extra[X_APPLIED + j] = clip_pressure(given[j], p_max);
    publish(s, state);
}

int sa_model_check_step(Instance *s, double t, double h, char *why, size_t size)
{
    (void)t;
    double h_max = RV(h_max);
    if (h <= SA_MAX_SUBSTEPS * h_max) return 0;
    if (h > SA_MAX_SUBSTEPS * h_max) {
        char a[32], b[32];
        snprintf(why, size,
                 "step size h = %s s needs ceil(h/h_max) = %.6g sub-steps of h_max = %s s, more than the limit "
                 "%d per doStep (h <= %g s)",
                 sa_repr(a, h), h / h_max, sa_repr(b, h_max), SA_MAX_SUBSTEPS, SA_MAX_SUBSTEPS * h_max);
        return 1;
    }
    return 0;
}

int sa_model_step(Instance *s, double t, double h, char *err, size_t size)
{
    double applied[4], tau_ext[2], x0[4], x[4];
    static const int TAU_VRS[2] = {SA_VR_tau_ext1, SA_VR_tau_ext2};
    if (applied_pressures(s, applied, err, size) != 0) return -1;
    memcpy(s->extra + X_APPLIED, applied, sizeof applied);
    if (finite_inputs(s, TAU_VRS, 2, tau_ext, err, size) != 0) return -1;
    x0[0] = RV(q1), x0[1] = RV(q2), x0[2] = RV(q1dot), x0[3] = RV(q2dot);
    memcpy(x, x0, sizeof x);
    const ArmParameters *arm = &s->cache.arm;
    if (advance_state(x, applied, tau_ext, h, RV(h_max), arm) != 0) {
        char a[200], b[100], c[200];
        snprintf(err, size,
                 "the arm cannot be integrated over [%.9g, %.9g] s (math domain error): state (q1, q2, q1dot, "
                 "q2dot) = %s rad, rad/s, inputs tau_ext1, tau_ext2 = %s N.m, pressures %s Pa; the torques must "
                 "keep the state finite",
                 t, t + h, sa_tuple(a, sizeof a, x0, 4), sa_tuple(b, sizeof b, tau_ext, 2),
                 sa_tuple(c, sizeof c, applied, 4));
        return -1;
    }
    const MuscleParameters *m[2] = {&arm->joint1, &arm->joint2};
    if (!(muscle_q_lo(m[0]) <= x[0] && x[0] <= muscle_q_hi(m[0]) && muscle_q_lo(m[1]) <= x[1] &&
          x[1] <= muscle_q_hi(m[1]))) {
        for (int i = 0; i < 2; i++) {
            double lo = muscle_q_lo(m[i]), hi = muscle_q_hi(m[i]);
            if (!(lo <= x[i] && x[i] <= hi)) {
                snprintf(err, size,
                         "at t = %.9g s joint %d angle q%d = %.6g rad left its admissible range [%.6g, %.6g] rad "
                         "(muscle lengths outside [lmin, lmax])",
                         t + h, i + 1, i + 1, x[i], lo, hi);
                return -1;
            }
        }
    }
    if (!(isfinite(x[0]) && isfinite(x[1]) && isfinite(x[2]) && isfinite(x[3]))) {
        char a[200];
        snprintf(err, size, "the state became non-finite at t = %.9g s: %s", t + h, sa_tuple(a, sizeof a, x, 4));
        return -1;
    }
    publish(s, x);
    return 0;
}

int sa_model_restore(Instance *s, char *err, size_t size)
{
    if (SA_PARAMETERS_BUILT(s)) {
        if (arm_from_values(s, &s->cache.arm, err, size) != 0) return -1;
        s->cache_valid = 1;
    }
    return 0;
}

void sa_model_reset(Instance *s)
{
    memset(s->extra, 0, sizeof s->extra);
    s->cache_valid = 0;
}

/* ------------------------------------------------------------------ Model Exchange */
static void current_state(const Instance *s, double x[4])
{
    x[0] = RV(q1), x[1] = RV(q2), x[2] = RV(q1dot), x[3] = RV(q2dot);
}

int sa_model_derivatives(Instance *s, double dx[], char *err, size_t size)
{
    static const int TAU_VRS[2] = {SA_VR_tau_ext1, SA_VR_tau_ext2};
    double x[4], tau_ext[2];
    if (!s->cache_valid) {
        snprintf(err, size, "the parameters are not valid: %s", s->has_failure ? s->failure : "see the log");
        return -1;
    }
    /* the derivatives follow the pressure inputs as they are now (clipped); before exitInitializationMode
       the applied pressures are the preview's (the holding pressures while the host set none). The
       outputs S and tau keep the pressures latched when the host last left event mode (extra) */
    int running = !SA_BEFORE_INITIALIZATION(s->state);
    double applied[4];
    if (running) {
        if (applied_pressures(s, applied, err, size) != 0) return -1;
    } else {
        memcpy(applied, s->extra + X_APPLIED, sizeof applied);
    }
    if (finite_inputs(s, TAU_VRS, 2, tau_ext, err, size) != 0) return -1;
    current_state(s, x);
    int domain_error = 0;
    derivative(x, applied, tau_ext, &s->cache.arm, dx, &domain_error);
    if (domain_error) {
        char a[200];
        snprintf(err, size, "the derivatives are not defined at the state (q1, q2, q1dot, q2dot) = %s (math domain error)",
                 sa_tuple(a, sizeof a, x, 4));
        return -1;
    }
    if (running) publish(s, x);
    return 0;
}

void sa_model_event_indicators(Instance *s, double z[])
{
    const ArmParameters *arm = &s->cache.arm;
    const MuscleParameters *m[2] = {&arm->joint1, &arm->joint2};
    const double q[2] = {RV(q1), RV(q2)};
    for (int i = 0; i < 2; i++) {
        z[2 * i] = q[i] - muscle_q_lo(m[i]);
        z[2 * i + 1] = muscle_q_hi(m[i]) - q[i];
    }
}

int sa_model_event(Instance *s, char *why, size_t size)
{
    /* the pressures the outputs S and tau use from now on (a sample of the inputs) */
    double applied[4];
    if (applied_pressures(s, applied, why, size) != 0) return 1;
    memcpy(s->extra + X_APPLIED, applied, sizeof applied);
    const ArmParameters *arm = &s->cache.arm;
    const MuscleParameters *m[2] = {&arm->joint1, &arm->joint2};
    const double q[2] = {RV(q1), RV(q2)};
    for (int i = 0; i < 2; i++) {
        double lo = muscle_q_lo(m[i]), hi = muscle_q_hi(m[i]);
        if (!(lo <= q[i] && q[i] <= hi)) {
            snprintf(why, size,
                     "at t = %.9g s joint %d angle q%d = %.6g rad left its admissible range [%.6g, %.6g] rad "
                     "(muscle lengths outside [lmin, lmax])",
                     s->time, i + 1, i + 1, q[i], lo, hi);
            return 1;
        }
    }
    return 0;
}
