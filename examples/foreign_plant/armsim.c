/*
 * ArmSim: a 2-DoF planar arm driven by antagonistic McKibben muscle pairs, written from docs/model.md
 * as another tool would ship it: its own names, pressures in bar, angles and rates in
 * degrees, stiffness in N.m/deg, and the elbow counted clockwise. FMI 2.0 co-simulation, plain C,
 * compiled against fmpy's FMI 2.0 headers (examples/foreign_plant/build.py). It shares no code with
 * plant/.
 *
 * State x = (q1, q2, q1dot, q2dot) in SI, counter-clockwise (docs/model.md: the arm's conventions); the outputs convert on the
 * way out. The pressures are latched at the start of every doStep and held over the step (docs/model.md: pressures held over each step);
 * before the first step they follow the inputs (the stiffness at t0 is that of the initial pressures).
 * They are clipped into [0, 6 bar]. RK4 with ceil(h / 1 ms) sub-steps.
 */
#define _POSIX_C_SOURCE 200809L /* strdup */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define GUID "{5b0f7d0e-2c1a-4a7e-9a51-armsim-000013}"
#define N_IN 4
#define N_OUT 6
#define N_VARS (N_IN + N_OUT)

/* the default arm and muscle parameters (docs/model.md, true values) */
static const double M1 = 1.2, M2 = 0.8, L1 = 0.30, L2 = 0.25, GRAV = 9.81;
static const double KCH = 0.04, LMAX = 0.300, LMIN = 0.225, RAD = 0.04, QOFF = 0.0, PMAX = 6.0e5;
static const double H_MAX = 1e-3;
static const double BAR = 1.0e5;
static const double DEG = 0.017453292519943295; /* pi / 180 */

typedef struct {
    fmi2CallbackFunctions cb;
    fmi2String name;
    double x[4];         /* q1, q2, q1dot, q2dot [rad, rad/s], counter-clockwise */
    double bar_in[N_IN]; /* inputs as set [bar] */
    double p_held[N_IN]; /* applied pressures [Pa], clipped */
    int failed;
    int stepped; /* until the first doStep the held pressures follow the inputs (initial values) */
} Arm;

static void logf_(Arm *a, fmi2Status st, const char *cat, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (a->cb.logger) a->cb.logger(a->cb.componentEnvironment, a->name, st, cat, "%s", buf);
}

static double a_[5]; /* base parameters a1..a5 (docs/model.md: the base parameters) */

static void base_parameters(void) {
    double lc1 = L1 / 2, lc2 = L2 / 2, i1 = M1 * L1 * L1 / 12, i2 = M2 * L2 * L2 / 12;
    a_[0] = i1 + M1 * lc1 * lc1 + i2 + M2 * (L1 * L1 + lc2 * lc2);
    a_[1] = i2 + M2 * lc2 * lc2;
    a_[2] = M2 * L1 * lc2;
    a_[3] = (M1 * lc1 + M2 * L1) * GRAV;
    a_[4] = M2 * lc2 * GRAV;
}

static double torque(double q, double pa, double pb) {
    double la = LMAX - RAD * (q - QOFF), lb = LMIN + RAD * (q - QOFF);
    return KCH * RAD * ((la * la - LMIN * LMIN) * pa - (lb * lb - LMIN * LMIN) * pb);
}

static double stiffness(double q, double pa, double pb) {
    double la = LMAX - RAD * (q - QOFF), lb = LMIN + RAD * (q - QOFF);
    return 2 * KCH * RAD * RAD * (la * pa + lb * pb);
}

static void deriv(const double *x, const double *p, double *dx) {
    double c1 = cos(x[0]), c2 = cos(x[1]), s2 = sin(x[1]), c12 = cos(x[0] + x[1]);
    double b11 = a_[0] + 2 * a_[2] * c2, b12 = a_[1] + a_[2] * c2, b22 = a_[1], h = -a_[2] * s2;
    double cq1 = h * x[3] * x[2] + h * (x[2] + x[3]) * x[3], cq2 = -h * x[2] * x[2];
    double g1 = a_[3] * c1 + a_[4] * c12, g2 = a_[4] * c12;
    double r1 = torque(x[0], p[0], p[1]) - cq1 - g1, r2 = torque(x[1], p[2], p[3]) - cq2 - g2;
    double det = b11 * b22 - b12 * b12;
    dx[0] = x[2];
    dx[1] = x[3];
    dx[2] = (b22 * r1 - b12 * r2) / det;
    dx[3] = (b11 * r2 - b12 * r1) / det;
}

static void rk4(double *x, const double *p, double h) {
    double k1[4], k2[4], k3[4], k4[4], t[4];
    int i;
    deriv(x, p, k1);
    for (i = 0; i < 4; i++) t[i] = x[i] + 0.5 * h * k1[i];
    deriv(t, p, k2);
    for (i = 0; i < 4; i++) t[i] = x[i] + 0.5 * h * k2[i];
    deriv(t, p, k3);
    for (i = 0; i < 4; i++) t[i] = x[i] + h * k3[i];
    deriv(t, p, k4);
    for (i = 0; i < 4; i++) x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
}

static void reset_state(Arm *a) {
    const double pi = 3.14159265358979323846;
    /* q(0) = q_d(0), q'(0) = q_d'(0) (docs/model.md: the default references) */
    a->x[0] = 0.85;
    a->x[1] = 0.95 + 0.45 * sin(pi / 3);
    a->x[2] = 0.40 * pi;
    a->x[3] = 0.45 * 1.4 * pi * cos(pi / 3);
    memset(a->bar_in, 0, sizeof a->bar_in);
    memset(a->p_held, 0, sizeof a->p_held);
    a->failed = 0;
    a->stepped = 0;
}

static void latch(Arm *a) {
    for (int j = 0; j < N_IN; j++) {
        double p = a->bar_in[j] * BAR;
        a->p_held[j] = p < 0 ? 0 : (p > PMAX ? PMAX : p);
    }
}

static double output(const Arm *a, int vr) {
    const double *x = a->x, *p = a->p_held;
    switch (vr) {
    case 4: return x[0] / DEG;  /* shoulder_angle [deg], counter-clockwise */
    case 5: return -x[1] / DEG; /* elbow_angle_cw [deg], clockwise */
    case 6: return x[2] / DEG;  /* shoulder_speed [deg/s] */
    case 7: return -x[3] / DEG; /* elbow_speed_cw [deg/s], clockwise */
    case 8: return stiffness(x[0], p[0], p[1]) * DEG; /* [N.m/deg] */
    case 9: return stiffness(x[1], p[2], p[3]) * DEG;
    default: return 0.0;
    }
}

/* ---------------------------------------------------------------- FMI 2.0 common functions */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible; (void)logging;
    if (type != fmi2CoSimulation || !cb || strcmp(guid, GUID) != 0) {
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "error",
                                         "ArmSim: co-simulation only, GUID %s", GUID);
        return NULL;
    }
    Arm *a = calloc(1, sizeof(Arm));
    if (!a) return NULL;
    a->cb = *cb;
    a->name = strdup(name ? name : "ArmSim");
    base_parameters();
    reset_state(a);
    return a;
}

void fmi2FreeInstance(fmi2Component c) {
    Arm *a = c;
    if (!a) return;
    free((void *)a->name);
    free(a);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)c; (void)on; (void)n; (void)cats;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real t1) {
    (void)c; (void)tolDef; (void)tol; (void)t0; (void)stopDef; (void)t1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { latch((Arm *)c); return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { reset_state((Arm *)c); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Arm *a = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS) return fmi2Error;
        value[i] = vr[i] < N_IN ? a->bar_in[vr[i]] : output(a, (int)vr[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Arm *a = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_IN) {
            logf_(a, fmi2Error, "error", "value reference %u is not an input", vr[i]);
            return fmi2Error;
        }
        a->bar_in[vr[i]] = value[i];
    }
    if (!a->stepped) latch(a); /* S at t0: the stiffness with the initial pressures */
    return fmi2OK;
}

#define UNSUPPORTED_GET(name, T) \
    fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v[]) { \
        (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
#define UNSUPPORTED_SET(name, T) \
    fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, const T v[]) { \
        (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
UNSUPPORTED_GET(fmi2GetInteger, fmi2Integer)
UNSUPPORTED_GET(fmi2GetBoolean, fmi2Boolean)
UNSUPPORTED_GET(fmi2GetString, fmi2String)
UNSUPPORTED_SET(fmi2SetInteger, fmi2Integer)
UNSUPPORTED_SET(fmi2SetBoolean, fmi2Boolean)
UNSUPPORTED_SET(fmi2SetString, fmi2String)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n; return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n; return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s; return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error; }

/* ---------------------------------------------------------------- co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)value; return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)value; return fmi2Error; }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Arm *a = c;
    (void)noSetPrior;
    if (a->failed) return fmi2Error;
    for (int j = 0; j < N_IN; j++) {
        if (!isfinite(a->bar_in[j])) {
            logf_(a, fmi2Error, "error", "input %d is %g bar at t = %g s", j, a->bar_in[j], t);
            a->failed = 1;
            return fmi2Error;
        }
    }
    latch(a);
    a->stepped = 1;
    int n = (int)ceil(h / H_MAX - 1e-9);
    if (n < 1) n = 1;
    for (int i = 0; i < n; i++) rk4(a->x, a->p_held, h / n);
    const double q_hi = QOFF + (LMAX - LMIN) / RAD;
    for (int j = 0; j < 2; j++) {
        if (!(a->x[j] >= QOFF && a->x[j] <= q_hi)) {
            logf_(a, fmi2Error, "error", "joint %d at %g rad left its range [%g, %g] at t = %g s", j + 1,
                  a->x[j], QOFF, q_hi, t + h);
            a->failed = 1;
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v; return fmi2Discard; }
