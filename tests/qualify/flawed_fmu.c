/* A small FMI 2.0 co-simulation FMU with the plant contract's signals, for the qualification kit's
 * negative controls. Built with one of -DFLAW_UNKNOWN_VR (get/set of an unknown value reference answer
 * fmi2OK), -DFLAW_SECOND_FREE (the second fmi2FreeInstance of the process writes through NULL),
 * -DFLAW_HANG (fmi2DoStep never returns; it first appends its process id to the file named by the
 * environment variable FLAWED_FMU_HANG_MARK, if set, so that a test knows a case is hanging) or
 * -DFLAW_NAN_OUTPUT (S2 is NaN after every step, the same NaN each time; this one also gets and sets its
 * FMU state); without a flaw it is a well-behaved FMU (a damped spring). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "fmi2Functions.h"

#define N_VARS 10 /* P1a P1b P2a P2b | q1 q2 q1dot q2dot S1 S2 */
enum { INSTANTIATED, INITIALIZING, STEPPING };
typedef struct { double v[N_VARS]; int mode; } Model;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi2OK; }

static void rest(Model *m) {
    memset(m->v, 0, sizeof m->v);
    m->v[4] = 0.5; m->v[5] = 0.5; m->v[8] = 20.0; m->v[9] = 20.0;
    m->mode = INSTANTIATED;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    (void)name; (void)guid; (void)res; (void)cb; (void)vis; (void)log;
    if (type != fmi2CoSimulation) return NULL;
    Model *m = calloc(1, sizeof *m);
    if (m) rest(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
#ifdef FLAW_SECOND_FREE
    static int frees = 0;
    if (++frees == 2) *(volatile int *)NULL = 1; /* the flaw: a crash in the host's process */
#endif
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real t, fmi2Real t0, fmi2Boolean s,
                               fmi2Real t1) {
    (void)tol; (void)t; (void)t0; (void)s; (void)t1;
    return ((Model *)c)->mode == INSTANTIATED ? fmi2OK : fmi2Error; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Model *m = c; if (m->mode != INSTANTIATED) return fmi2Error; m->mode = INITIALIZING; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = c; if (m->mode != INITIALIZING) return fmi2Error; m->mode = STEPPING; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { rest((Model *)c); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Model *m = c;
    for (size_t i = 0; i < n; i++) {
#ifdef FLAW_UNKNOWN_VR
        if (vr[i] >= N_VARS) { v[i] = 0.0; continue; } /* the flaw: no error */
#else
        if (vr[i] >= N_VARS) return fmi2Error;
#endif
        v[i] = m->v[vr[i]];
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Model *m = c;
    for (size_t i = 0; i < n; i++) {
#ifdef FLAW_UNKNOWN_VR
        if (vr[i] >= N_VARS) continue;
#endif
        if (vr[i] >= 4) return fmi2Error; /* unknown, or an output */
        m->v[vr[i]] = v[i];
    }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Model *m = c; (void)t; (void)noSet;
    if (m->mode != STEPPING) return fmi2Error;
#ifdef FLAW_HANG
    const char *mark = getenv("FLAWED_FMU_HANG_MARK");
    FILE *f = mark ? fopen(mark, "a") : NULL;
    if (f) { fprintf(f, "%ld\n", (long)getpid()); fclose(f); }
    for (;;) sleep(1); /* the flaw: never returns */
#endif
    for (int i = 0; i < 4; i++) if (!isfinite(m->v[i])) return fmi2Discard;
    double torque1 = 1e-5 * (m->v[0] - m->v[1]), torque2 = 1e-5 * (m->v[2] - m->v[3]);
    for (int j = 0; j < 2; j++) { /* a damped spring per joint, explicit Euler */
        double q = m->v[4 + j], w = m->v[6 + j], tau = j ? torque2 : torque1;
        double a = tau - 20.0 * (q - 0.5) - 2.0 * w;
        m->v[4 + j] = q + h * w; m->v[6 + j] = w + h * a;
    }
#ifdef FLAW_NAN_OUTPUT
    m->v[9] = NAN; /* the flaw: a NaN output (repeatable: the same bits after a reset or a restore) */
#endif
    return fmi2OK;
}

#define REFUSE_ALL(name, T) fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v[]) \
    { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
REFUSE_ALL(fmi2GetInteger, fmi2Integer)
REFUSE_ALL(fmi2GetBoolean, fmi2Boolean)
REFUSE_ALL(fmi2GetString, fmi2String)
REFUSE_ALL(fmi2SetInteger, const fmi2Integer)
REFUSE_ALL(fmi2SetBoolean, const fmi2Boolean)
REFUSE_ALL(fmi2SetString, const fmi2String)
#ifdef FLAW_NAN_OUTPUT /* the FMU state: a copy of the model */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Model *copy = malloc(sizeof *copy);
    if (!copy) return fmi2Error;
    *copy = *(Model *)c; *s = copy; return fmi2OK; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { *(Model *)c = *(Model *)s; return fmi2OK; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; free(*s); *s = NULL; return fmi2OK; }
#else
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
#endif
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
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)value; return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)value; return fmi2Error; }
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
