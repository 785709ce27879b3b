/* A small FMI 3.0 co-simulation FMU for the master's tests: a sampler on a periodic input clock.
 *
 * Clock `tick` (vr 9, input, constant interval SAMPLER_INTERVAL, shift SAMPLER_SHIFT) clocks the input
 * u (vr 1) and the outputs y (vr 2) and n (vr 4): at activation j, y_j = y_(j-1) + gain * u and
 * n_j = n_(j-1) + 1. Not clocked: the inputs w (vr 11, unused) and gain (vr 16, an Enumeration: Int64
 * 1, 2 or 3), the outputs x (vr 10, the time reached), hits (vr 12, the time events handled), events
 * (vr 14, the Event Modes entered) and odd (vr 15, Boolean: the last activation's n is odd); the
 * parameter t_event (vr 13, < 0: none) is a time event the FMU announces through nextEventTime.
 *
 * With eventModeUsed = true the importer must activate `tick` at each activation and handle the time
 * event; fmi3DoStep refuses to step over either (fmi3Error, logged). With eventModeUsed = false
 * fmi3DoStep makes the activations and the event that fall in [t, t + h) itself, with the inputs held:
 * the same numbers. Clocked variables are refused in Step Mode (with Event Mode) and while their clock is
 * inactive, as FMI 3.0 has it. Compiled by tests/orchestrator/test_fmi3_master.py. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

#ifndef SAMPLER_INTERVAL
#define SAMPLER_INTERVAL 0.001
#endif
#ifndef SAMPLER_SHIFT
#define SAMPLER_SHIFT 0.0
#endif
#define EXPORT __attribute__((visibility("default")))

enum { INSTANTIATED, INITIALIZATION, EVENT, STEP, TERMINATED };

typedef struct {
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
    int event_mode_used, mode, clock_active, computed, hit;
    double start, t, u, w, y, y_prev, t_event;
    int n, n_prev, hits, events;
    long long gain;
    long long next; /* the next activation to make */
} Sampler;

static double tick(const Sampler *s, long long j) { return s->start + SAMPLER_SHIFT + (double)j * SAMPLER_INTERVAL; }
static double tol(double t) { return 1e-9 * fmax(1.0, fabs(t)); }

static fmi3Status fail(Sampler *s, const char *message, double t)
{
    char text[256];
    snprintf(text, sizeof text, "%s (t = %.17g s)", message, t);
    if (s->log) s->log(s->env, fmi3Error, "logStatusError", text);
    return fmi3Error;
}

/* the activation's values, once per activation */
static void compute(Sampler *s)
{
    if (s->computed) return;
    s->y = s->y_prev + (double)s->gain * s->u;
    s->n = s->n_prev + 1;
    s->computed = 1;
}

/* a clocked variable may be read or written here */
static int clocked_ok(const Sampler *s)
{
    return s->mode == INITIALIZATION || !s->event_mode_used || (s->mode == EVENT && s->clock_active);
}

EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                                fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean event_mode,
                                                fmi3Boolean early, const fmi3ValueReference required[],
                                                size_t n_required, fmi3InstanceEnvironment env,
                                                fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback update)
{
    (void)name, (void)resources, (void)visible, (void)logging, (void)early, (void)required, (void)n_required,
        (void)update;
    if (token == NULL || strcmp(token, "{sampler-fmi3-test}") != 0) return NULL;
    Sampler *s = calloc(1, sizeof *s);
    if (s == NULL) return NULL;
    s->log = log, s->env = env, s->event_mode_used = event_mode, s->t_event = -1.0, s->gain = 1;
    return s;
}

EXPORT void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean tol_defined, fmi3Float64 tolerance,
                                              fmi3Float64 start, fmi3Boolean stop_defined, fmi3Float64 stop)
{
    (void)tol_defined, (void)tolerance, (void)stop_defined, (void)stop;
    Sampler *s = instance;
    if (s->mode != INSTANTIATED) return fail(s, "fmi3EnterInitializationMode: not instantiated", s->t);
    s->mode = INITIALIZATION, s->start = s->t = start;
    return fmi3OK;
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    Sampler *s = instance;
    if (s->mode != INITIALIZATION) return fail(s, "fmi3ExitInitializationMode: not in Initialization Mode", s->t);
    s->mode = s->event_mode_used ? EVENT : STEP;
    s->events += s->event_mode_used;
    return fmi3OK;
}

EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    Sampler *s = instance;
    if (!s->event_mode_used || s->mode != STEP) return fail(s, "fmi3EnterEventMode: not allowed here", s->t);
    s->mode = EVENT, s->events += 1;
    return fmi3OK;
}

EXPORT fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    Sampler *s = instance;
    if (s->mode != EVENT) return fail(s, "fmi3EnterStepMode: not in Event Mode", s->t);
    if (s->clock_active) return fail(s, "fmi3EnterStepMode: the clock is still active", s->t);
    s->mode = STEP;
    return fmi3OK;
}

EXPORT fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Clock values[])
{
    Sampler *s = instance;
    if (s->mode != EVENT || n != 1 || vr[0] != 9) return fail(s, "fmi3SetClock: only tick, in Event Mode", s->t);
    if (!values[0]) return fail(s, "fmi3SetClock: tick cannot be deactivated", s->t);
    if (fabs(tick(s, s->next) - s->t) > tol(s->t)) return fail(s, "fmi3SetClock: no activation of tick now", s->t);
    s->clock_active = 1, s->computed = 0;
    return fmi3OK;
}

EXPORT fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *update, fmi3Boolean *terminate,
                                           fmi3Boolean *nominals, fmi3Boolean *values, fmi3Boolean *defined,
                                           fmi3Float64 *next)
{
    Sampler *s = instance;
    if (s->mode != EVENT) return fail(s, "fmi3UpdateDiscreteStates: not in Event Mode", s->t);
    if (s->clock_active) {
        compute(s);
        s->y_prev = s->y, s->n_prev = s->n, s->next += 1, s->clock_active = 0;
    }
    if (s->t_event >= 0.0 && !s->hit && fabs(s->t - s->t_event) <= tol(s->t)) s->hits += 1, s->hit = 1;
    *update = fmi3False, *terminate = fmi3False, *nominals = fmi3False, *values = fmi3False;
    *defined = s->t_event >= 0.0 && !s->hit;
    *next = *defined ? s->t_event : 0.0;
    return fmi3OK;
}

EXPORT fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_prior,
                             fmi3Boolean *handling, fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last)
{
    (void)no_prior;
    Sampler *s = instance;
    if (s->mode != STEP) return fail(s, "fmi3DoStep: not in Step Mode", t);
    if (fabs(t - s->t) > tol(t) || !(h > 0.0)) return fail(s, "fmi3DoStep: not at the FMU's time", t);
    double end = t + h;
    if (s->event_mode_used) {
        if (tick(s, s->next) < end - tol(end)) return fail(s, "fmi3DoStep: steps over an activation of tick", t);
        if (s->t_event >= 0.0 && !s->hit && s->t_event < end - tol(end))
            return fail(s, "fmi3DoStep: steps over the time event", t);
    } else {
        for (; tick(s, s->next) < end - tol(end); s->next += 1) {
            s->computed = 0;
            compute(s);
            s->y_prev = s->y, s->n_prev = s->n;
        }
        if (s->t_event >= 0.0 && !s->hit && s->t_event < end - tol(end)) s->hits += 1, s->hit = 1;
    }
    s->t = end;
    *handling = fmi3False, *terminate = fmi3False, *early = fmi3False, *last = end;
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[],
                                 size_t nv)
{
    Sampler *s = instance;
    if (n != nv) return fail(s, "fmi3GetFloat64: nValues differs", s->t);
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
        case 0: v[i] = s->t; break;
        case 10: v[i] = s->t; break;
        case 11: v[i] = s->w; break;
        case 13: v[i] = s->t_event; break;
        case 1:
        case 2:
            if (!clocked_ok(s)) return fail(s, "fmi3GetFloat64: a clocked variable while tick is inactive", s->t);
            if (s->mode == EVENT && vr[i] == 2) compute(s);
            v[i] = vr[i] == 1 ? s->u : s->y;
            break;
        default: return fail(s, "fmi3GetFloat64: no such Float64", s->t);
        }
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                 const fmi3Float64 v[], size_t nv)
{
    Sampler *s = instance;
    if (n != nv) return fail(s, "fmi3SetFloat64: nValues differs", s->t);
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
        case 1:
            if (!clocked_ok(s)) return fail(s, "fmi3SetFloat64: u while tick is inactive", s->t);
            s->u = v[i], s->computed = 0;
            break;
        case 11: s->w = v[i]; break;
        case 13:
            if (s->mode > INITIALIZATION) return fail(s, "fmi3SetFloat64: t_event is a fixed parameter", s->t);
            s->t_event = v[i];
            break;
        default: return fail(s, "fmi3SetFloat64: no such input or parameter", s->t);
        }
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Int32 v[],
                               size_t nv)
{
    Sampler *s = instance;
    if (n != nv) return fail(s, "fmi3GetInt32: nValues differs", s->t);
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
        case 4:
            if (!clocked_ok(s)) return fail(s, "fmi3GetInt32: n while tick is inactive", s->t);
            if (s->mode == EVENT) compute(s);
            v[i] = s->n;
            break;
        case 12: v[i] = s->hits; break;
        case 14: v[i] = s->events; break;
        default: return fail(s, "fmi3GetInt32: no such Int32", s->t);
        }
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Boolean v[],
                                 size_t nv)
{
    Sampler *s = instance;
    if (n != nv) return fail(s, "fmi3GetBoolean: nValues differs", s->t);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 15) return fail(s, "fmi3GetBoolean: no such Boolean", s->t);
        v[i] = s->n_prev % 2 == 1;
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Int64 v[],
                               size_t nv)
{
    Sampler *s = instance;
    if (n != nv) return fail(s, "fmi3GetInt64: nValues differs", s->t);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 16) return fail(s, "fmi3GetInt64: no such Int64 or Enumeration", s->t);
        v[i] = s->gain;
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Int64 v[],
                               size_t nv)
{
    Sampler *s = instance;
    if (n != nv) return fail(s, "fmi3SetInt64: nValues differs", s->t);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 16) return fail(s, "fmi3SetInt64: no such input", s->t);
        if (v[i] < 1 || v[i] > 3) return fail(s, "fmi3SetInt64: gain is 1, 2 or 3", s->t);
        s->gain = v[i], s->computed = 0;
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance instance)
{
    Sampler *s = instance;
    s->mode = TERMINATED;
    return fmi3OK;
}

EXPORT fmi3Status fmi3Reset(fmi3Instance instance)
{
    Sampler *s = instance;
    fmi3LogMessageCallback log = s->log;
    fmi3InstanceEnvironment env = s->env;
    int event_mode = s->event_mode_used;
    memset(s, 0, sizeof *s);
    s->log = log, s->env = env, s->event_mode_used = event_mode, s->t_event = -1.0, s->gain = 1;
    return fmi3OK;
}

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean on, size_t n, const fmi3String c[])
{
    (void)instance, (void)on, (void)n, (void)c;
    return fmi3OK;
}

/* the rest of FMI 3.0's functions: present (an importer looks them all up), refused */
#define REFUSED(name)                                                                                              \
    EXPORT fmi3Status name() { return fmi3Error; }
REFUSED(fmi3GetFloat32) REFUSED(fmi3GetInt8) REFUSED(fmi3GetUInt8) REFUSED(fmi3GetInt16) REFUSED(fmi3GetUInt16)
REFUSED(fmi3GetUInt32) REFUSED(fmi3GetUInt64) REFUSED(fmi3GetString)
REFUSED(fmi3GetBinary) REFUSED(fmi3GetClock) REFUSED(fmi3SetFloat32) REFUSED(fmi3SetInt8) REFUSED(fmi3SetUInt8)
REFUSED(fmi3SetInt16) REFUSED(fmi3SetUInt16) REFUSED(fmi3SetInt32) REFUSED(fmi3SetUInt32)
REFUSED(fmi3SetUInt64) REFUSED(fmi3SetBoolean) REFUSED(fmi3SetString) REFUSED(fmi3SetBinary)
REFUSED(fmi3GetNumberOfVariableDependencies) REFUSED(fmi3GetVariableDependencies) REFUSED(fmi3GetFMUState)
REFUSED(fmi3SetFMUState) REFUSED(fmi3FreeFMUState) REFUSED(fmi3SerializedFMUStateSize)
REFUSED(fmi3SerializeFMUState) REFUSED(fmi3DeserializeFMUState) REFUSED(fmi3GetDirectionalDerivative)
REFUSED(fmi3GetAdjointDerivative) REFUSED(fmi3EnterConfigurationMode) REFUSED(fmi3ExitConfigurationMode)
REFUSED(fmi3GetIntervalDecimal) REFUSED(fmi3GetIntervalFraction) REFUSED(fmi3GetShiftDecimal)
REFUSED(fmi3GetShiftFraction) REFUSED(fmi3SetIntervalDecimal) REFUSED(fmi3SetIntervalFraction)
REFUSED(fmi3SetShiftDecimal) REFUSED(fmi3SetShiftFraction) REFUSED(fmi3EvaluateDiscreteStates)
REFUSED(fmi3EnterContinuousTimeMode) REFUSED(fmi3CompletedIntegratorStep) REFUSED(fmi3SetTime)
REFUSED(fmi3SetContinuousStates) REFUSED(fmi3GetContinuousStateDerivatives) REFUSED(fmi3GetEventIndicators)
REFUSED(fmi3GetContinuousStates) REFUSED(fmi3GetNominalsOfContinuousStates) REFUSED(fmi3GetNumberOfEventIndicators)
REFUSED(fmi3GetNumberOfContinuousStates) REFUSED(fmi3GetOutputDerivatives) REFUSED(fmi3ActivateModelPartition)

EXPORT fmi3Instance fmi3InstantiateModelExchange() { return NULL; }
EXPORT fmi3Instance fmi3InstantiateScheduledExecution() { return NULL; }
