/*
 * controller.c: SoftArmController in C. Mirrors controller/kernel.py, regressor.py, stiffness.py,
 * references.py, parameters.py, step.py and fmus/controller_fmu.py function by function, with the same
 * order of floating-point operations (compiled with -ffp-contract=off) and the same messages.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "model.h"

#define RV(name) (s->real[SA_VR_##name])
#define IV(name) (s->integer[SA_VR_##name])
#define SV(name) (s->string[SA_VR_##name])

/* extra state layout: [0] state present, [1..26] state_to_vector, [27] clamping, [28] saturating */
#define X_HAS_STATE 0
#define X_VECTOR 1
#define X_CLAMPING 27
#define X_SATURATING 28
#define STATE_VECTOR_LENGTH 26

static const double P_LO = 0.0;

/* a step's error: a message, or Python's ZeroDivisionError */
typedef struct {
    char *text;
    size_t size;
    int failed;
} Error;

static void fail(Error *e, const char *fmt, ...)
{
    if (e->failed) return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(e->text, e->size, fmt, ap);
    va_end(ap);
    e->failed = 1;
}

/* Python's float division: ZeroDivisionError for a zero divisor */
static double py_div(double a, double b, Error *e)
{
    if (b == 0.0) {
        fail(e, "float division by zero");
        return 0.0;
    }
    return a / b;
}

/* ------------------------------------------------------------------ parameters.py (FMU terms) */
/* SlaveCallError(f"{name} = {shown} is not allowed: {reason}") of controller_fmu._in_fmu_terms */
static void param_fail(Error *e, const char *name, double value, const char *unit, const char *allowed)
{
    char r[32];
    int has_unit = unit != NULL && unit[0] != '\0' && strcmp(unit, "1") != 0;
    int must = strncmp(allowed, "must", 4) == 0;
    fail(e, "%s = %s%s%s is not allowed: %s%s", name, sa_repr(r, value), has_unit ? " " : "", has_unit ? unit : "",
         must ? "it " : "", allowed);
}

static int check_finite(Error *e, const char *name, double v, const char *unit)
{
    if (!isfinite(v)) {
        param_fail(e, name, v, unit, "must be finite");
        return -1;
    }
    return 0;
}

static int check_positive(Error *e, const char *name, double v, const char *unit)
{
    if (check_finite(e, name, v, unit) != 0) return -1;
    if (v <= 0.0) {
        param_fail(e, name, v, unit, "must be > 0");
        return -1;
    }
    return 0;
}

static double q_lo(const JointGeometry *g) { return g->q_off; }
static double q_hi(const JointGeometry *g) { return g->q_off + (g->lmax - g->lmin) / g->R; }

static int joint(const Instance *s, int i, JointGeometry *g, Error *e)
{
    char n[4][16];
    snprintf(n[0], 16, "R%d", i), snprintf(n[1], 16, "lmin%d", i), snprintf(n[2], 16, "lmax%d", i);
    snprintf(n[3], 16, "q_off%d", i);
    if (i == 1)
        *g = (JointGeometry){RV(R1), RV(lmin1), RV(lmax1), RV(q_off1)};
    else
        *g = (JointGeometry){RV(R2), RV(lmin2), RV(lmax2), RV(q_off2)};
    if (check_positive(e, n[0], g->R, "m") || check_positive(e, n[1], g->lmin, "m")) return -1;
    if (check_finite(e, n[2], g->lmax, "m")) return -1;
    if (!(g->lmax > g->lmin)) {
        char allowed[80], r[32];
        snprintf(allowed, sizeof allowed, "must be > lmin%d = %s", i, sa_repr(r, g->lmin));
        param_fail(e, n[2], g->lmax, "m", allowed);
        return -1;
    }
    return check_finite(e, n[3], g->q_off, "rad");
}

static int sinusoid(const Instance *s, int i, SinusoidReference *ref, Error *e)
{
    if (i == 1)
        *ref = (SinusoidReference){RV(q1d_offset), RV(q1d_amplitude), RV(q1d_frequency), RV(q1d_phase)};
    else
        *ref = (SinusoidReference){RV(q2d_offset), RV(q2d_amplitude), RV(q2d_frequency), RV(q2d_phase)};
    const char *fields[4] = {"offset", "amplitude", "frequency", "phase"};
    const char *units[4] = {"rad", "rad", "Hz", "rad"};
    const double values[4] = {ref->offset, ref->amplitude, ref->frequency, ref->phase};
    char name[32];
    for (int f = 0; f < 4; f++) {
        snprintf(name, sizeof name, "q%dd_%s", i, fields[f]);
        if (check_finite(e, name, values[f], units[f])) return -1;
    }
    if (ref->frequency < 0.0) {
        snprintf(name, sizeof name, "q%dd_frequency", i);
        param_fail(e, name, ref->frequency, "Hz", "must be >= 0 Hz");
        return -1;
    }
    return 0;
}

static int schedule(const Instance *s, int i, StiffnessSchedule *sched, Error *e)
{
    int n = i == 1 ? IV(Sd1_switches) : IV(Sd2_switches);
    if (!(0 <= n && n <= SA_MAX_SWITCHES)) {
        fail(e, "Sd%d_switches = %d is not allowed: it must be in [0, %d]", i, n, SA_MAX_SWITCHES);
        return -1;
    }
    const double t[2][4] = {{RV(Sd1_t1), RV(Sd1_t2), RV(Sd1_t3), RV(Sd1_t4)},
                            {RV(Sd2_t1), RV(Sd2_t2), RV(Sd2_t3), RV(Sd2_t4)}};
    const double v[2][4] = {{RV(Sd1_v1), RV(Sd1_v2), RV(Sd1_v3), RV(Sd1_v4)},
                            {RV(Sd2_v1), RV(Sd2_v2), RV(Sd2_v3), RV(Sd2_v4)}};
    sched->initial = i == 1 ? RV(Sd1_initial) : RV(Sd2_initial);
    sched->n = n;
    char name[32];
    snprintf(name, sizeof name, "Sd%d_initial", i);
    if (check_positive(e, name, sched->initial, "N.m/rad")) return -1;
    for (int m = 0; m < n; m++) {
        sched->t[m] = t[i - 1][m], sched->v[m] = v[i - 1][m];
        snprintf(name, sizeof name, "Sd%d_t%d", i, m + 1);
        if (check_finite(e, name, sched->t[m], "s")) return -1;
        snprintf(name, sizeof name, "Sd%d_v%d", i, m + 1);
        if (check_positive(e, name, sched->v[m], "N.m/rad")) return -1;
        if (m && sched->t[m] < sched->t[m - 1]) {
            char allowed[96], r[32];
            snprintf(allowed, sizeof allowed, "must be >= the previous switch time %s s", sa_repr(r, sched->t[m - 1]));
            snprintf(name, sizeof name, "Sd%d_t%d", i, m + 1);
            param_fail(e, name, sched->t[m], "s", allowed);
            return -1;
        }
    }
    return 0;
}

static int option(Error *e, const char *name, const char *value, const char *const *allowed, int n, int *out)
{
    for (int i = 0; i < n; i++) {
        if (value != NULL && strcmp(value, allowed[i]) == 0) {
            *out = i;
            return 0;
        }
    }
    char list[160] = "";
    for (int i = 0; i < n; i++) {
        size_t used = strlen(list);
        snprintf(list + used, sizeof list - used, "%s'%s'", i ? ", " : "", allowed[i]);
    }
    fail(e, "%s = '%s' is not allowed: it must be one of %s", name, value ? value : "", list);
    return -1;
}

/* parameters_from_values (fmus/controller_fmu.py) with ControllerParameters.__post_init__ */
static int parameters_from_values(const Instance *s, double t_start, ControllerParameters *p, Error *e)
{
    memset(p, 0, sizeof *p);
    if (joint(s, 1, &p->joint1, e) || joint(s, 2, &p->joint2, e)) return -1;
    if (sinusoid(s, 1, &p->q_ref1, e) || sinusoid(s, 2, &p->q_ref2, e)) return -1;
    if (schedule(s, 1, &p->S_ref1, e) || schedule(s, 2, &p->S_ref2, e)) return -1;
    p->P_max = RV(P_max);
    if (check_positive(e, "P_max", p->P_max, "Pa")) return -1;
    const struct {
        const char *name;
        double *dest;
        double a, b;
        const char *unit;
    } pairs[5] = {
        {"k_hat_S", p->k_hat_S, RV(k_hat_S1), RV(k_hat_S2), "m"},
        {"Lambda", p->Lambda, RV(Lambda1), RV(Lambda2), "1/s"},
        {"K_d", p->K_d, RV(K_d1), RV(K_d2), "N.s/rad"},
        {"K_s", p->K_s, RV(K_s1), RV(K_s2), "1/s"},
        {"S_init", p->S_init, RV(S_init1), RV(S_init2), "N.m/rad"},
    };
    char name[32];
    for (int k = 0; k < 5; k++) {
        pairs[k].dest[0] = pairs[k].a, pairs[k].dest[1] = pairs[k].b;
        for (int j = 0; j < 2; j++) {
            snprintf(name, sizeof name, "%s%d", pairs[k].name, j + 1);
            if (check_positive(e, name, pairs[k].dest[j], pairs[k].unit)) return -1;
        }
    }
    const double gamma[8] = {RV(Gamma1), RV(Gamma2), RV(Gamma3), RV(Gamma4),
                             RV(Gamma5), RV(Gamma6), RV(Gamma7), RV(Gamma8)};
    const double pihat0[8] = {RV(pihat0_1), RV(pihat0_2), RV(pihat0_3), RV(pihat0_4),
                              RV(pihat0_5), RV(pihat0_6), RV(pihat0_7), RV(pihat0_8)};
    for (int j = 0; j < 8; j++) {
        p->Gamma[j] = gamma[j];
        snprintf(name, sizeof name, "Gamma%d", j + 1);
        if (check_positive(e, name, gamma[j], "1")) return -1;
    }
    for (int j = 0; j < 8; j++) {
        p->pihat0[j] = pihat0[j];
        snprintf(name, sizeof name, "pihat0_%d", j + 1);
        if (check_finite(e, name, pihat0[j], (j == 0 || j == 1 || j == 2 || j == 5 || j == 6) ? "kg.m" : "N"))
            return -1;
    }
    p->T = RV(T);
    if (check_positive(e, "T", p->T, "s")) return -1;
    p->t_start = t_start;
    if (check_finite(e, "t_start", t_start, NULL)) return -1;
    static const char *const SOURCES[3] = {"estimate", "measured", "measured_corrected"};
    static const char *const DELAYS[3] = {"none", "euler", "model"};
    static const char *const REFERENCES[2] = {"internal", "input"};
    if (option(e, "stiffness_source", SV(stiffness_source), SOURCES, 3, &p->stiffness_source)) return -1;
    if (option(e, "delay_compensation", SV(delay_compensation), DELAYS, 3, &p->delay_compensation)) return -1;
    if (option(e, "reference_source", SV(reference_source), REFERENCES, 2, &p->reference_source)) return -1;
    p->geom_predict = IV(geom_predict);
    if (p->geom_predict != 0 && p->geom_predict != 1) {
        fail(e, "geom_predict = %d is not allowed: it must be 1 (mid-interval geometry) or 0", p->geom_predict);
        return -1;
    }
    p->nu_clamp = IV(nu_clamp) != 0;
    p->sd_feedforward = IV(sd_feedforward) != 0;
    if (p->reference_source == REF_INTERNAL) {
        const SinusoidReference *refs[2] = {&p->q_ref1, &p->q_ref2};
        const JointGeometry *gs[2] = {&p->joint1, &p->joint2};
        for (int i = 0; i < 2; i++) {
            double lo = refs[i]->offset - fabs(refs[i]->amplitude);
            double hi = refs[i]->offset + fabs(refs[i]->amplitude);
            if (!(q_lo(gs[i]) < lo && hi < q_hi(gs[i]))) {
                char a[32], b[32];
                fail(e,
                     "q%dd_offset \xc2\xb1 q%dd_amplitude = (%s, %s) is not allowed: reference spans [%.6g, %.6g] "
                     "rad, which must lie inside the joint's admissible range (%.6g, %.6g) rad",
                     i + 1, i + 1, sa_repr(a, refs[i]->offset), sa_repr(b, refs[i]->amplitude), lo, hi, q_lo(gs[i]),
                     q_hi(gs[i]));
                return -1;
            }
        }
    }
    return 0;
}

/* ------------------------------------------------------------------ kernel.py */
typedef struct {
    double la, lb, phi_a, phi_b, pinv_a, pinv_b, n_a, n_b, M_a, M_b, A;
    double dpinv_a, dpinv_b, dn_a, dn_b, dM_a, dM_b;
} JointTerms;

static JointTerms joint_terms(double q, const JointGeometry *g, Error *e)
{
    JointTerms t;
    double R = g->R;
    double lmin = g->lmin;
    double lmin2 = lmin * lmin;
    double x = q - g->q_off;
    double la = g->lmax - R * x;
    double lb = lmin + R * x;
    double phi_a = la * la - lmin2;
    double phi_b = lb * lb - lmin2;
    double two_r = 2.0 * R;
    double dphi_a = -two_r * la;
    double dphi_b = two_r * lb;
    double rho2 = phi_a * phi_a + phi_b * phi_b;
    double rho = sqrt(rho2);
    double drho2 = 2.0 * (phi_a * dphi_a + phi_b * dphi_b);
    double drho = py_div(drho2, 2.0 * rho, e);
    double rho4 = rho2 * rho2;
    t.la = la, t.lb = lb, t.phi_a = phi_a, t.phi_b = phi_b;
    t.pinv_a = py_div(phi_a, rho2, e);
    t.pinv_b = py_div(-phi_b, rho2, e);
    t.n_a = py_div(phi_b, rho, e);
    t.n_b = py_div(phi_a, rho, e);
    t.M_a = two_r * la;
    t.M_b = two_r * lb;
    t.A = py_div(two_r * (la * phi_b + lb * phi_a), rho, e);
    t.dpinv_a = py_div(dphi_a * rho2 - phi_a * drho2, rho4, e);
    t.dpinv_b = py_div(phi_b * drho2 - dphi_b * rho2, rho4, e);
    t.dn_a = py_div(dphi_b * rho - phi_b * drho, rho2, e);
    t.dn_b = py_div(dphi_a * rho - phi_a * drho, rho2, e);
    t.dM_a = -two_r * R;
    t.dM_b = two_r * R;
    return t;
}

static double py_max(double a, double b) { return b > a ? b : a; } /* max(a, b): the first on a tie */
static double py_min(double a, double b) { return b < a ? b : a; }

static void nu_bounds(double base_a, double base_b, double n_a, double n_b, double p_lo, double p_hi, double *lo,
                      double *hi, Error *e)
{
    *lo = py_max(py_div(p_lo - base_a, n_a, e), py_div(p_lo - base_b, n_b, e));
    *hi = py_min(py_div(p_hi - base_a, n_a, e), py_div(p_hi - base_b, n_b, e));
}

static double clamp_nu(double nu, double lo, double hi, int *clamped)
{
    *clamped = 0;
    if (lo > hi) return nu;
    if (nu < lo) {
        *clamped = 1;
        return lo;
    }
    if (nu > hi) {
        *clamped = 1;
        return hi;
    }
    return nu;
}

/* ------------------------------------------------------------------ regressor.py */
static void regressor_rows(double q1, double q2, double qd1, double qd2, double vr1, double vr2, double ar1,
                           double ar2, double row1[5], double row2[3])
{
    double c2 = cos(q2);
    double s2 = sin(q2);
    double c12 = cos(q1 + q2);
    row1[0] = ar1;
    row1[1] = ar2;
    row1[2] = c2 * (2.0 * ar1 + ar2) - s2 * qd2 * vr1 - s2 * (qd1 + qd2) * vr2;
    row1[3] = cos(q1);
    row1[4] = c12;
    row2[0] = ar1 + ar2;
    row2[1] = c2 * ar1 + s2 * qd1 * vr1;
    row2[2] = c12;
}

static void model_acceleration(double q1, double q2, double qd1, double qd2, double tau1, double tau2,
                               const double pihat[8], double *acc1, double *acc2, Error *e)
{
    double p1 = pihat[0], p2 = pihat[1], p3 = pihat[2], p4 = pihat[3], p5 = pihat[4], p6 = pihat[5],
           p7 = pihat[6], p8 = pihat[7];
    double c2 = cos(q2);
    double s2 = sin(q2);
    double c12 = cos(q1 + q2);
    double b11 = p1 + 2.0 * p3 * c2;
    double b12 = p2 + p3 * c2;
    double b21 = p6 + p7 * c2;
    double b22 = p6;
    double r1 = tau1 - (-p3 * s2 * (qd2 * qd1 + (qd1 + qd2) * qd2) + p4 * cos(q1) + p5 * c12);
    double r2 = tau2 - (p7 * s2 * qd1 * qd1 + p8 * c12);
    double det = b11 * b22 - b12 * b21;
    *acc1 = py_div(r1 * b22 - b12 * r2, det, e);
    *acc2 = py_div(b11 * r2 - b21 * r1, det, e);
}

/* ------------------------------------------------------------------ stiffness.py */
static double alpha(const JointTerms *jt, double qdot, double pa, double pb, double tau, double tau_dot, double nu,
                    double s_hat, double s_d, double ks, double k_hat, double sd_dot, Error *e)
{
    double r = py_div(-ks * (s_hat - s_d) + sd_dot, k_hat, e);
    double m_dot_p = (jt->dM_a * pa + jt->dM_b * pb) * qdot;
    double m_base_dot = jt->M_a * (jt->dpinv_a * qdot * tau + jt->pinv_a * tau_dot) +
                        jt->M_b * (jt->dpinv_b * qdot * tau + jt->pinv_b * tau_dot);
    double m_ndot_nu = (jt->M_a * jt->dn_a + jt->M_b * jt->dn_b) * qdot * nu;
    return py_div(r - m_dot_p - m_base_dot - m_ndot_nu, jt->A, e);
}

static double stiffness_estimate(int source, const JointTerms *jt, double pa, double pb, double k_hat,
                                 double s_meas, double pa_prev, double pb_prev)
{
    if (source == SRC_ESTIMATE) return k_hat * (jt->M_a * pa + jt->M_b * pb);
    if (source == SRC_MEASURED) return s_meas;
    return s_meas + k_hat * (jt->M_a * (pa - pa_prev) + jt->M_b * (pb - pb_prev));
}

static double initial_nu(const JointTerms *jt, double tau, double s_init, double k_hat, Error *e)
{
    return py_div(py_div(s_init, k_hat, e) - (jt->M_a * jt->pinv_a + jt->M_b * jt->pinv_b) * tau, jt->A, e);
}

/* ------------------------------------------------------------------ references.py */
static void position_reference(const SinusoidReference *ref, double t, double *q, double *v, double *a)
{
    double w = 2.0 * SA_PI * ref->frequency;
    double arg = w * t + ref->phase;
    double s = sin(arg);
    *q = ref->offset + ref->amplitude * s;
    *v = ref->amplitude * w * cos(arg);
    *a = -ref->amplitude * w * w * s;
}

static double stiffness_reference(const StiffnessSchedule *sched, long long j, double T, double t_start)
{
    double value = sched->initial;
    for (int m = 0; m < sched->n; m++) {
        long long j_s = (long long)rint((sched->t[m] - t_start) / T); /* round(): half to even */
        if (j < j_s) break;
        value = sched->v[m];
    }
    return value;
}

/* ------------------------------------------------------------------ step.py */
static int check_inputs(Error *e, const char *const *names, const double *values, int n)
{
    char r[32];
    for (int i = 0; i < n; i++) {
        if (!isfinite(values[i])) {
            fail(e, "controller input %s = %s is not finite", names[i], sa_repr(r, values[i]));
            return -1;
        }
        if (fabs(values[i]) > SA_INPUT_LIMIT) {
            fail(e, "controller input %s = %s is not allowed: its magnitude must be <= %g (SI units)", names[i],
                 sa_repr(r, values[i]), SA_INPUT_LIMIT);
            return -1;
        }
    }
    return 0;
}

static double clip(double p, double p_max) { return p < P_LO ? P_LO : (p > p_max ? p_max : p); }

typedef struct {
    double P[4];
    double q_d[2], S_d[2], pihat[8], nu[2], S_hat[2];
    int nu_clamped, saturated;
    long long n_nu_clamped, n_saturated;
} Diagnostics;

/* controller_step: the pressures of sample k; 0, or -1 with the error in e */
static int controller_step(const ControllerState *state, const double meas[6], const double refs[8],
                           const ControllerParameters *params, Diagnostics *diag, ControllerState *next, Error *e)
{
    static const char *const Q_NAMES[4] = {"q1", "q2", "q1dot", "q2dot"};
    double q1 = meas[0], q2 = meas[1], w1 = meas[2], w2 = meas[3];
    const double checked[4] = {q1, q2, w1, w2};
    if (check_inputs(e, Q_NAMES, checked, 4)) return -1;
    const JointGeometry *g1 = &params->joint1, *g2 = &params->joint2;
    const double qs[2] = {q1, q2};
    const JointGeometry *gs[2] = {g1, g2};
    char r[32];
    for (int i = 0; i < 2; i++) {
        if (!(q_lo(gs[i]) < qs[i] && qs[i] < q_hi(gs[i]))) {
            fail(e,
                 "controller input q%d = %s rad is not inside the joint's admissible range (%.6g, %.6g) rad, where "
                 "the muscle model and its kernel hold",
                 i + 1, sa_repr(r, qs[i]), q_lo(gs[i]), q_hi(gs[i]));
            return -1;
        }
    }
    long long k = state->k;
    double T = params->T;
    const double *pihat = state->pihat;
    int delay = params->delay_compensation;
    int source = params->stiffness_source;

    /* 1. predict the state at t_k + T; references at the same time */
    long long j = k;
    if (delay != DELAY_NONE) {
        double a1 = 0.0, a2 = 0.0;
        if (delay == DELAY_MODEL && k > 0) {
            const double *p = state->p_prev;
            double hm = params->geom_predict ? 0.5 * T : 0.0;
            JointTerms t1 = joint_terms(q1 + hm * w1, g1, e);
            JointTerms t2 = joint_terms(q2 + hm * w2, g2, e);
            model_acceleration(q1, q2, w1, w2, t1.phi_a * p[0] - t1.phi_b * p[1], t2.phi_a * p[2] - t2.phi_b * p[3],
                               pihat, &a1, &a2, e);
            if (e->failed) return -1;
        }
        q1 += T * w1;
        q2 += T * w2;
        w1 += T * a1;
        w2 += T * a2;
        j = k + 1;
    }
    double qd1, qd2, vd1, vd2, ad1, ad2, sd1, sd2;
    if (params->reference_source == REF_INTERNAL) {
        double t = params->t_start + (double)j * params->T;
        position_reference(&params->q_ref1, t, &qd1, &vd1, &ad1);
        position_reference(&params->q_ref2, t, &qd2, &vd2, &ad2);
        sd1 = stiffness_reference(&params->S_ref1, j, params->T, params->t_start);
        sd2 = stiffness_reference(&params->S_ref2, j, params->T, params->t_start);
    } else {
        static const char *const REF_NAMES[8] = {"q1d",      "q2d",      "q1d_dot", "q2d_dot",
                                                 "q1d_ddot", "q2d_ddot", "Sd1",     "Sd2"};
        qd1 = refs[0], qd2 = refs[1], vd1 = refs[2], vd2 = refs[3], ad1 = refs[4], ad2 = refs[5];
        sd1 = refs[6], sd2 = refs[7];
        if (check_inputs(e, REF_NAMES, refs, 8)) return -1;
        const double qds[2] = {qd1, qd2};
        for (int i = 0; i < 2; i++) {
            if (!(q_lo(gs[i]) < qds[i] && qds[i] < q_hi(gs[i]))) {
                fail(e,
                     "controller input reference q%dd = %s rad is outside the joint's admissible range (%.6g, "
                     "%.6g) rad",
                     i + 1, sa_repr(r, qds[i]), q_lo(gs[i]), q_hi(gs[i]));
                return -1;
            }
        }
        const double sds[2] = {sd1, sd2};
        for (int i = 0; i < 2; i++) {
            if (!(sds[i] > 0.0)) {
                fail(e, "controller input reference Sd%d = %s N.m/rad must be > 0", i + 1, sa_repr(r, sds[i]));
                return -1;
            }
        }
    }

    /* 2. errors, reference velocity/acceleration, regressor, normalised torque */
    double lam1 = params->Lambda[0], lam2 = params->Lambda[1];
    double e1 = qd1 - q1, e2 = qd2 - q2;
    double de1 = vd1 - w1, de2 = vd2 - w2;
    double sig1 = de1 + lam1 * e1, sig2 = de2 + lam2 * e2;
    double row1[5], row2[3];
    regressor_rows(q1, q2, w1, w2, vd1 + lam1 * e1, vd2 + lam2 * e2, ad1 + lam1 * de1, ad2 + lam2 * de2, row1, row2);
    double kd1 = params->K_d[0], kd2 = params->K_d[1];
    double tau1 = row1[0] * pihat[0] + row1[1] * pihat[1] + row1[2] * pihat[2] + row1[3] * pihat[3] +
                  row1[4] * pihat[4] + kd1 * sig1;
    double tau2 = row2[0] * pihat[5] + row2[1] * pihat[6] + row2[2] * pihat[7] + kd2 * sig2;

    /* 3. backward difference of tau_new */
    double taud1, taud2;
    if (k > 0) {
        taud1 = (tau1 - state->tau_prev[0]) / T;
        taud2 = (tau2 - state->tau_prev[1]) / T;
    } else {
        taud1 = taud2 = 0.0;
    }

    /* 4. geometry at the predicted mid-interval posture */
    double h = params->geom_predict ? 0.5 * T : 0.0;
    JointTerms jt1 = joint_terms(q1 + h * w1, g1, e);
    JointTerms jt2 = joint_terms(q2 + h * w2, g2, e);
    if (e->failed) return -1;
    double khat1 = params->k_hat_S[0], khat2 = params->k_hat_S[1];

    /* 5. nu(0) */
    double nu1, nu2;
    if (state->nu_initialised) {
        nu1 = state->nu[0], nu2 = state->nu[1];
    } else {
        nu1 = initial_nu(&jt1, tau1, params->S_init[0], khat1, e);
        nu2 = initial_nu(&jt2, tau2, params->S_init[1], khat2, e);
        if (e->failed) return -1;
    }

    /* 6. null-space clamp, pressures, physical clipping */
    double p_max = params->P_max;
    double b1a = jt1.pinv_a * tau1, b1b = jt1.pinv_b * tau1;
    double b2a = jt2.pinv_a * tau2, b2b = jt2.pinv_b * tau2;
    int clamped = 0;
    if (params->nu_clamp) {
        double lo, hi;
        int c1, c2;
        nu_bounds(b1a, b1b, jt1.n_a, jt1.n_b, P_LO, p_max, &lo, &hi, e);
        nu1 = clamp_nu(nu1, lo, hi, &c1);
        nu_bounds(b2a, b2b, jt2.n_a, jt2.n_b, P_LO, p_max, &lo, &hi, e);
        nu2 = clamp_nu(nu2, lo, hi, &c2);
        if (e->failed) return -1;
        clamped = c1 || c2;
    }
    const double raw[4] = {b1a + jt1.n_a * nu1, b1b + jt1.n_b * nu1, b2a + jt2.n_a * nu2, b2b + jt2.n_b * nu2};
    double *P = diag->P;
    for (int i = 0; i < 4; i++) P[i] = clip(raw[i], p_max);
    int saturated = fabs(raw[0] - P[0]) > SA_SATURATION_TOL || fabs(raw[1] - P[1]) > SA_SATURATION_TOL ||
                    fabs(raw[2] - P[2]) > SA_SATURATION_TOL || fabs(raw[3] - P[3]) > SA_SATURATION_TOL;

    /* 7. stiffness estimate and exact alpha */
    double sh1, sh2;
    if (source != SRC_ESTIMATE && k == 0) {
        sh1 = params->S_init[0], sh2 = params->S_init[1];
    } else {
        double sm1 = 0.0, sm2 = 0.0;
        if (source != SRC_ESTIMATE) {
            static const char *const S_NAMES[2] = {"S1", "S2"};
            sm1 = meas[4], sm2 = meas[5];
            if (check_inputs(e, S_NAMES, meas + 4, 2)) return -1;
        }
        const double *pp = delay == DELAY_NONE ? state->p_prev : state->p_prev2;
        sh1 = stiffness_estimate(source, &jt1, P[0], P[1], khat1, sm1, pp[0], pp[1]);
        sh2 = stiffness_estimate(source, &jt2, P[2], P[3], khat2, sm2, pp[2], pp[3]);
    }
    double sdd1, sdd2;
    if (params->sd_feedforward && k > 0) {
        sdd1 = (sd1 - state->sd_prev[0]) / T;
        sdd2 = (sd2 - state->sd_prev[1]) / T;
    } else {
        sdd1 = sdd2 = 0.0;
    }
    double ks1 = params->K_s[0], ks2 = params->K_s[1];
    double al1 = alpha(&jt1, w1, P[0], P[1], tau1, taud1, nu1, sh1, sd1, ks1, khat1, sdd1, e);
    double al2 = alpha(&jt2, w2, P[2], P[3], tau2, taud2, nu2, sh2, sd2, ks2, khat2, sdd2, e);
    if (e->failed) return -1;

    /* 9. forward-Euler state updates */
    const double *G = params->Gamma;
    double ts1 = T * sig1, ts2 = T * sig2;
    double new_pihat[8] = {
        pihat[0] + G[0] * row1[0] * ts1, pihat[1] + G[1] * row1[1] * ts1, pihat[2] + G[2] * row1[2] * ts1,
        pihat[3] + G[3] * row1[3] * ts1, pihat[4] + G[4] * row1[4] * ts1, pihat[5] + G[5] * row2[0] * ts2,
        pihat[6] + G[6] * row2[1] * ts2, pihat[7] + G[7] * row2[2] * ts2,
    };
    /* _check_result: one sum, in Python's order */
    const double result[20] = {P[0], P[1], P[2], P[3], tau1, tau2, nu1, nu2, sh1, sh2, al1, al2,
                               new_pihat[0], new_pihat[1], new_pihat[2], new_pihat[3], new_pihat[4],
                               new_pihat[5], new_pihat[6], new_pihat[7]};
    double sum = 0.0;
    for (int i = 0; i < 20; i++) sum += result[i];
    if (!isfinite(sum)) {
        char m[200];
        fail(e,
             "the control law is not finite at sample %lld (an estimate or the torque overflowed) for the "
             "measurement q1, q2, q1dot, q2dot = %s; the adaptation has diverged",
             k, sa_tuple(m, sizeof m, meas, 4));
        return -1;
    }
    long long n_cl = state->n_nu_clamped + (clamped ? 1 : 0);
    long long n_sat = state->n_saturated + (saturated ? 1 : 0);
    next->k = k + 1;
    memcpy(next->pihat, new_pihat, sizeof new_pihat);
    next->nu[0] = nu1 + T * al1;
    next->nu[1] = nu2 + T * al2;
    next->tau_prev[0] = tau1, next->tau_prev[1] = tau2;
    memcpy(next->p_prev, P, 4 * sizeof(double));
    memcpy(next->p_prev2, k > 0 ? state->p_prev : P, 4 * sizeof(double));
    next->sd_prev[0] = sd1, next->sd_prev[1] = sd2;
    next->n_nu_clamped = n_cl;
    next->n_saturated = n_sat;
    next->nu_initialised = 1;
    diag->q_d[0] = qd1, diag->q_d[1] = qd2;
    diag->S_d[0] = sd1, diag->S_d[1] = sd2;
    memcpy(diag->pihat, pihat, 8 * sizeof(double));
    diag->nu[0] = nu1, diag->nu[1] = nu2;
    diag->S_hat[0] = sh1, diag->S_hat[1] = sh2;
    diag->nu_clamped = clamped, diag->saturated = saturated;
    diag->n_nu_clamped = n_cl, diag->n_saturated = n_sat;
    return 0;
}

static void state_to_vector(const ControllerState *st, double *v)
{
    v[0] = (double)st->k;
    memcpy(v + 1, st->pihat, 8 * sizeof(double));
    v[9] = st->nu[0], v[10] = st->nu[1];
    v[11] = st->tau_prev[0], v[12] = st->tau_prev[1];
    memcpy(v + 13, st->p_prev, 4 * sizeof(double));
    memcpy(v + 17, st->p_prev2, 4 * sizeof(double));
    v[21] = st->sd_prev[0], v[22] = st->sd_prev[1];
    v[23] = (double)st->n_nu_clamped;
    v[24] = (double)st->n_saturated;
    v[25] = st->nu_initialised ? 1.0 : 0.0;
}

static int state_from_vector(const double *v, ControllerState *st, Error *e)
{
    char r[32];
    for (int i = 0; i < STATE_VECTOR_LENGTH; i++) {
        if (!isfinite(v[i])) {
            fail(e, "controller state vector entry %d = %s is not finite", i, sa_repr(r, v[i]));
            return -1;
        }
    }
    const int counters[4] = {0, 23, 24, 25};
    for (int c = 0; c < 4; c++) {
        double x = v[counters[c]];
        if (x != trunc(x) || x < 0) {
            fail(e, "controller state vector entry %d = %s must be a non-negative integer", counters[c],
                 sa_repr(r, x));
            return -1;
        }
    }
    st->k = (long long)v[0];
    memcpy(st->pihat, v + 1, 8 * sizeof(double));
    st->nu[0] = v[9], st->nu[1] = v[10];
    st->tau_prev[0] = v[11], st->tau_prev[1] = v[12];
    memcpy(st->p_prev, v + 13, 4 * sizeof(double));
    memcpy(st->p_prev2, v + 17, 4 * sizeof(double));
    st->sd_prev[0] = v[21], st->sd_prev[1] = v[22];
    st->n_nu_clamped = (long long)v[23];
    st->n_saturated = (long long)v[24];
    st->nu_initialised = v[25] != 0.0;
    return 0;
}

/* ------------------------------------------------------------------ fmus/controller_fmu.py */
static int sample(Instance *s, int advance, const double *held, Error *e)
{
    const ControllerParameters *params = &s->cache.controller;
    double meas[6] = {RV(q1), RV(q2), RV(q1dot), RV(q2dot), RV(S1), RV(S2)};
    if (held) memcpy(meas, held, sizeof meas);
    const double refs[8] = {RV(q1_ref),    RV(q2_ref),    RV(q1dot_ref), RV(q2dot_ref),
                            RV(q1ddot_ref), RV(q2ddot_ref), RV(S1_ref),    RV(S2_ref)};
    ControllerState state, next;
    if (state_from_vector(s->extra + X_VECTOR, &state, e)) return -1;
    if (params->stiffness_source != SRC_ESTIMATE) {
        /* sample 0 uses S_init, not the measured S1, S2: a bad one is refused where it arrives anyway
           (ControllerFmu._sample) */
        static const char *const S_NAMES[2] = {"S1", "S2"};
        if (check_inputs(e, S_NAMES, meas + 4, 2)) return -1;
    }
    Diagnostics diag;
    if (controller_step(&state, meas, refs, params, &diag, &next, e)) return -1;
    RV(P1a) = diag.P[0], RV(P1b) = diag.P[1], RV(P2a) = diag.P[2], RV(P2b) = diag.P[3];
    RV(q1d) = diag.q_d[0], RV(q2d) = diag.q_d[1];
    RV(Sd1) = diag.S_d[0], RV(Sd2) = diag.S_d[1];
    RV(pihat1) = diag.pihat[0], RV(pihat2) = diag.pihat[1], RV(pihat3) = diag.pihat[2];
    RV(pihat4) = diag.pihat[3], RV(pihat5) = diag.pihat[4], RV(pihat6) = diag.pihat[5];
    RV(pihat7) = diag.pihat[6], RV(pihat8) = diag.pihat[7];
    RV(nu1) = diag.nu[0], RV(nu2) = diag.nu[1];
    RV(S1hat) = diag.S_hat[0], RV(S2hat) = diag.S_hat[1];
    IV(n_nu_clamped) = (int)diag.n_nu_clamped;
    IV(n_saturated) = (int)diag.n_saturated;
    if (!advance) return 0;
    state_to_vector(&next, s->extra + X_VECTOR);
    if (diag.nu_clamped && s->extra[X_CLAMPING] == 0.0) {
        char a[80], b[80];
        sa_warn(s,
                "stiffness reference outside the feasible band: nu clamped so that the pressures stay in [0, %g] Pa "
                "(S_d = %s, S_hat = %s); logged once per episode",
                params->P_max, sa_tuple(a, sizeof a, diag.S_d, 2), sa_tuple(b, sizeof b, diag.S_hat, 2));
    }
    if (diag.saturated && s->extra[X_SATURATING] == 0.0) {
        sa_warn(s, "torque infeasible: pressures clipped into [0, %g] Pa, the torque is wrong; logged once per episode",
                params->P_max);
    }
    s->extra[X_CLAMPING] = diag.nu_clamped ? 1.0 : 0.0;
    s->extra[X_SATURATING] = diag.saturated ? 1.0 : 0.0;
    return 0;
}

/* SoftArmController._first_measurement: 1 with the inputs' start values in start[6] if the first step brings
 * finite joint angles outside the joints' ranges (the host passed no plant state before it, as fmpy's
 * simulate_ssp does), else 0 (the sample reads the inputs and refuses bad ones, naming them) */
static int first_measurement(Instance *s, double start[6])
{
    const ControllerParameters *params = &s->cache.controller;
    const double meas[6] = {RV(q1), RV(q2), RV(q1dot), RV(q2dot), RV(S1), RV(S2)};
    const unsigned vrs[6] = {SA_VR_q1, SA_VR_q2, SA_VR_q1dot, SA_VR_q2dot, SA_VR_S1, SA_VR_S2};
    if (q_lo(&params->joint1) < meas[0] && meas[0] < q_hi(&params->joint1) && q_lo(&params->joint2) < meas[1] &&
        meas[1] < q_hi(&params->joint2))
        return 0;
    for (int i = 0; i < 6; i++)
        if (!isfinite(meas[i]) || fabs(meas[i]) > SA_INPUT_LIMIT) return 0;
    for (int i = 0; i < 6; i++) start[i] = SA_VARIABLES[vrs[i]].real_start;
    char a[32], b[32];
    sa_warn(s,
            "no plant state at the first step (q1 = %s rad, q2 = %s rad are outside the joints' ranges: the host "
            "passed no plant output before it, as fmpy's simulate_ssp does): sample 0 uses the inputs' start values "
            "(q1 = %.6g rad, q2 = %.6g rad, q1dot = %.6g rad/s, q2dot = %.6g rad/s)",
            sa_repr(a, meas[0]), sa_repr(b, meas[1]), start[0], start[1], start[2], start[3]);
    return 1;
}

static void initial_state(const ControllerParameters *params, double *extra)
{
    ControllerState st;
    memset(&st, 0, sizeof st);
    memcpy(st.pihat, params->pihat0, sizeof st.pihat);
    extra[X_HAS_STATE] = 1.0;
    state_to_vector(&st, extra + X_VECTOR);
}

int sa_model_initialize(Instance *s, char *err, size_t size)
{
    Error e = {err, size, 0};
    s->cache_valid = 0;
    if (parameters_from_values(s, s->start_time, &s->cache.controller, &e)) return -1;
    s->cache_valid = 1;
    initial_state(&s->cache.controller, s->extra);
    s->extra[X_CLAMPING] = s->extra[X_SATURATING] = 0.0;
    return sample(s, 0, NULL, &e);
}

void sa_model_initial_outputs(Instance *s)
{
    char err[SA_MESSAGE_SIZE];
    sa_model_initialize(s, err, sizeof err);
}

int sa_model_check_step(Instance *s, double t, double h, char *why, size_t size)
{
    (void)t;
    double T = s->cache.controller.T;
    if (h <= SA_MAX_SAMPLES_PER_STEP * T) return 0; /* the usual case (a NaN step is refused before) */
    char a[32], b[32];
    snprintf(why, size,
             "step size h = %s s needs round(h/T) = %.6g samples of T = %s s, more than the limit %d per doStep "
             "(h <= %g s)",
             sa_repr(a, h), h / T, sa_repr(b, T), SA_MAX_SAMPLES_PER_STEP, SA_MAX_SAMPLES_PER_STEP * T);
    return 1;
}

int sa_model_step(Instance *s, double t, double h, char *err, size_t size)
{
    (void)t;
    Error e = {err, size, 0};
    /* a host's own communication step (fmpy doubles the default one) may span n samples: run them all on
     * the inputs of this communication point, exactly as n steps of T with the inputs held */
    double T = s->cache.controller.T;
    double n = nearbyint(h / T); /* Python's round(): to nearest, ties to even */
    if (n < 1.0 || fabs(h - n * T) > SA_TIME_TOLERANCE * n * T) {
        char a[32], b[32];
        fail(&e,
             "step size %s s differs from the sample period T = %s s (a communication step must be a whole "
             "number n >= 1 of samples, n*T)",
             sa_repr(a, h), sa_repr(b, T));
        return -1;
    }
    double start[6];
    const double *held = s->step_count == 0 && first_measurement(s, start) ? start : NULL;
    for (long long i = 0; i < (long long)n; i++) /* n <= SA_MAX_SAMPLES_PER_STEP (sa_model_check_step) */
        if (sample(s, 1, held, &e)) return -1;
    return 0;
}

int sa_model_restore(Instance *s, char *err, size_t size)
{
    Error e = {err, size, 0};
    if (SA_PARAMETERS_BUILT(s)) {
        if (parameters_from_values(s, s->start_time, &s->cache.controller, &e)) return -1;
        s->cache_valid = 1;
        if (s->extra[X_HAS_STATE] == 0.0) {
            fail(&e, "the controller state is missing");
            return -1;
        }
        ControllerState st;
        if (state_from_vector(s->extra + X_VECTOR, &st, &e)) return -1;
    }
    return 0;
}

void sa_model_reset(Instance *s)
{
    memset(s->extra, 0, sizeof s->extra);
    s->cache_valid = 0;
}

/* ------------------------------------------------------------------ the sample clock (FMI 3.0 layer) */
double sa_model_next_sample_time(const Instance *s)
{
    /* t_k = t_start + k T (controller/step.py), k the samples taken so far (the state vector's first entry) */
    const ControllerParameters *p = &s->cache.controller;
    return p->t_start + s->extra[X_VECTOR] * p->T;
}

double sa_model_sample_period(const Instance *s) { return s->cache.controller.T; }

int sa_model_sample(Instance *s, int advance, char *err, size_t size)
{
    Error e = {err, size, 0};
    /* a clock tick reads the inputs set at it: no stand-in for a first step without a plant state */
    return sample(s, advance, NULL, &e);
}
