/*
 * fmi2_functions.c: the FMI 2.0 layer over every C model (plant.c, controller.c, pulse.c): the native
 * softarm FMUs (model in C, no Python). Co-simulation for every model; Model Exchange and exact
 * directional derivatives for a model with continuous states (the plant), in the same binary.
 *
 * It mirrors fmus/slave_base.py: the same state machine (the masks of fmi2_call_states.h, generated from
 * its CALL_STATES and, for Model Exchange, fmus/model_exchange_states.py), the same argument checks and
 * the same messages (numbers formatted as Python formats them). FMU states and their JSON serialization
 * (the Python FMUs' layout) are instance.c's, which any FMI version's layer shares. Refused calls are
 * always logged with status fmi2Error; warnings and failed steps only when the host enabled logging
 * (as the Python FMUs' binary does). The variable table is softarm_variables.h, generated from the
 * Python FMU class by `softarm build --native`. Logging, the status getters and fmi2_unsupported are
 * common/fmi2_common.c, shared with the Python FMUs' binary.
 */
#define _POSIX_C_SOURCE 200809L /* strdup */
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

static const char *const TYPE_NAMES[4] = {"Real", "Integer", "Boolean", "String"};
static const char *const CAUSALITY_NAMES[4] = {"parameter", "input", "output", "local"};
static const char *const VARIABILITY_NAMES[5] = {"fixed", "tunable", "continuous", "discrete", "constant"};

/* ------------------------------------------------------------------ logging (fmi2_common.c) */
static void host_log(const Instance *s, fmi2Status status, const char *msg)
{
    fmi2_log(s->fmi.cb, s->fmi.instance_name, status, fmi2_status_category(status), msg);
}

/* a refused call: always logged, fmi2Error */
static fmi2Status refuse(const Instance *s, const char *fmt, ...)
{
    char msg[SA_MESSAGE_SIZE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    host_log(s, fmi2Error, msg);
    return fmi2Error;
}

void sa_warn(Instance *s, const char *fmt, ...)
{
    if (!s->fmi.logging_on) return;
    char msg[SA_MESSAGE_SIZE], line[SA_MESSAGE_SIZE + 64];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    snprintf(line, sizeof line, "t = %.9g s: %s", s->time, msg);
    host_log(s, fmi2Warning, line);
}

/* a component this binary made and has not freed (else nothing is read through it: fmi2Error) */
#define CHECK_INSTANCE(c)                                                                                    \
    Instance *s = (Instance *)(c);                                                                           \
    if (!sa_live(s, SA_LIVE_INSTANCE)) return not_an_instance(c, __func__);

/* the check of a call of CALL_STATES: refused (logged, fmi2Error) unless the state allows it. It is the
   first check of a call, but for a get after the NULL-array check (as the Python FMUs' binary) and for a
   set after the checks of the values and of each variable (slave_base.SoftArmSlave._set: the variable's
   message says when it can be set) */
#define CHECK_MASK(mask, call)                                                                               \
    if (!FMI2_ALLOWS(mask, s->state))                                                                        \
        return fmi2_refuse_state(&s->fmi, call, s->state, s->has_failure ? s->failure : NULL, SA_MESSAGE_SIZE);
#define CHECK_STATE(call) CHECK_MASK(MASK_##call, #call)

/* a call with a pointer that is no live instance (NULL, freed already, or another binary's): FMI forbids
   it; nothing of it is read, and without an instance there is no logger: said on stderr */
static fmi2Status not_an_instance(const void *c, const char *call)
{
    if (c != NULL)
        fprintf(stderr, "%s: %s(%p): not an instance of this FMU, or freed already; refused\n", SA_MODEL_IDENTIFIER,
                call, c);
    return fmi2Error;
}

/* ------------------------------------------------------------------ instantiation
   (fmi2GetTypesPlatform, fmi2GetVersion, fmi2SetDebugLogging: fmi2_common.c) */
static void set_start_values(Instance *s)
{
    for (int vr = 0; vr < SA_NVARS; vr++) {
        const SaVariable *v = &SA_VARIABLES[vr];
        s->real[vr] = v->real_start;
        s->integer[vr] = v->int_start;
        if (v->kind == SA_STRING) {
            char *copy = strdup(v->string_start);
            if (copy != NULL) {
                free(s->string[vr]);
                s->string[vr] = copy;
            }
        }
    }
}

static void free_instance(Instance *s)
{
    if (s == NULL) return;
    sa_live_remove(s, SA_LIVE_INSTANCE);
    for (int vr = 0; vr < SA_NVARS; vr++) free(s->string[vr]);
    free(s->fmi.instance_name);
    free(s);
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resource_uri,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging_on)
{
    (void)resource_uri, (void)visible;
    if (cb == NULL) return NULL;
    Instance probe = {0};
    probe.fmi.cb = cb;
    probe.fmi.instance_name = (char *)(name ? name : "");
    if (type != fmi2CoSimulation && !(SA_N_STATES > 0 && type == fmi2ModelExchange)) {
        refuse(&probe, "fmi2Instantiate: %s is a %s FMU (fmuType %d requested)", SA_MODEL_NAME,
               SA_N_STATES > 0 ? "Model Exchange and co-simulation" : "co-simulation", (int)type);
        return NULL;
    }
    if (guid == NULL || strcmp(guid, SA_GUID) != 0) {
        refuse(&probe, "fmi2Instantiate: GUID '%s' does not match this FMU's modelDescription.xml (%s has GUID '%s')",
               guid ? guid : "(null)", SA_MODEL_NAME, SA_GUID);
        return NULL;
    }
    Instance *s = calloc(1, sizeof *s);
    if (s == NULL || sa_live_add(s, SA_LIVE_INSTANCE) != 0) {
        free(s);
        return NULL;
    }
    s->fmi.instance_name = strdup(name ? name : "");
    s->fmi.cb = cb;
    s->fmi.model_identifier = SA_MODEL_IDENTIFIER;
    s->fmi.logging_on = logging_on;
    s->state = ST_INSTANTIATED;
    s->model_exchange = type == fmi2ModelExchange;
    s->fmi.last_step_status = fmi2OK;
    set_start_values(s);
    for (int vr = 0; vr < SA_NVARS; vr++) {
        if (SA_VARIABLES[vr].kind == SA_STRING && s->string[vr] == NULL) {
            free_instance(s);
            return NULL;
        }
    }
    if (s->fmi.instance_name == NULL) {
        free_instance(s);
        return NULL;
    }
    sa_model_reset(s);
    return s;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c == NULL) return;
    if (!sa_live_remove(c, SA_LIVE_INSTANCE)) { /* FMI forbids it (the pointer is dangling): ignored */
        fprintf(stderr, "%s: fmi2FreeInstance(%p): not an instance of this FMU, or freed already; ignored\n",
                SA_MODEL_IDENTIFIER, (void *)c);
        return;
    }
    free_instance((Instance *)c);
}

/* ------------------------------------------------------------------ calls without values */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop)
{
    (void)tol_defined, (void)tol;
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2SetupExperiment)
    char a[32], b[32];
    if (!isfinite(start)) return refuse(s, "fmi2SetupExperiment: startTime = %s s must be finite", sa_repr(a, start));
    if (stop_defined && !(stop >= start))
        return refuse(s, "fmi2SetupExperiment: stopTime = %s s must be >= startTime = %s s", sa_repr(a, stop),
                      sa_repr(b, start));
    s->start_time = s->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2EnterInitializationMode)
    s->state = ST_INITIALIZATION_MODE;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2ExitInitializationMode)
    char buf[SA_MESSAGE_SIZE];
    s->step_count = 0;
    s->time = s->start_time;
    s->has_failure = 0;
    if (sa_model_initialize(s, buf, sizeof buf) != 0) {
        snprintf(s->failure, sizeof s->failure, "exitInitializationMode failed: %.4000s", buf);
        s->has_failure = 1;
        s->state = ST_ERROR;
        return refuse(s, "%s", s->failure);
    }
    s->state = s->model_exchange ? ST_EVENT_MODE : ST_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2Terminate)
    s->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    CHECK_INSTANCE(c)
    set_start_values(s);
    s->start_time = s->time = 0.0;
    s->step_count = 0;
    s->has_failure = 0;
    s->state = ST_INSTANTIATED;
    return fmi2OK;
}

/* ------------------------------------------------------------------ variable access */
static int initialized(const Instance *s)
{
    return s->state == ST_STEP_COMPLETE || s->state == ST_STEP_FAILED || s->state == ST_TERMINATED ||
           s->state == ST_EVENT_MODE || s->state == ST_CONTINUOUS_TIME_MODE;
}

/* a state derivative der(<state>) (value reference SA_VR_DERIVATIVE(i)): computed, never set */
static int is_derivative(fmi2ValueReference vr) { return vr >= SA_NVARS && vr < (fmi2ValueReference)(SA_NVARS + SA_N_STATES); }

/* SoftArmSlave._check_request: 0, or a refusal logged (fmi2Error) */
static fmi2Status check_request(const Instance *s, const char *call, int kind, const fmi2ValueReference vr[],
                                size_t n, int setting)
{
    for (size_t i = 0; i < n; i++) {
        if (is_derivative(vr[i])) {
            if (kind != SA_REAL)
                return refuse(s, "%s: value reference %u is a state derivative, a Real variable, not %s", call,
                              (unsigned)vr[i], TYPE_NAMES[kind]);
            if (setting)
                return refuse(s, "%s: value reference %u is a state derivative: it is computed and cannot be set",
                              call, (unsigned)vr[i]);
            continue;
        }
        if (vr[i] >= SA_NVARS)
            return refuse(s, "%s: value reference %u does not exist (this FMU has 0..%d)", call, (unsigned)vr[i],
                          SA_NVARS + SA_N_STATES - 1);
        const SaVariable *v = &SA_VARIABLES[vr[i]];
        if (v->kind != kind)
            return refuse(s, "%s: value reference %u is %s, a %s variable, not %s", call, (unsigned)vr[i], v->name,
                          TYPE_NAMES[v->kind], TYPE_NAMES[kind]);
        if (!setting) continue;
        int settable = (v->causality == SA_PARAMETER && (v->variability == SA_FIXED || v->variability == SA_TUNABLE)) ||
                       (v->causality == SA_INPUT &&
                        (v->variability == SA_CONTINUOUS || v->variability == SA_DISCRETE));
        if (!settable)
            return refuse(s, "%s: %s (value reference %u) has causality %s: it cannot be set", call, v->name,
                          (unsigned)vr[i], CAUSALITY_NAMES[v->causality]);
        int before = s->state == ST_INSTANTIATED || s->state == ST_INITIALIZATION_MODE;
        int allowed = v->variability == SA_FIXED ? before
                      : s->model_exchange
                          ? before || s->state == ST_EVENT_MODE ||
                                (v->causality == SA_INPUT && s->state == ST_CONTINUOUS_TIME_MODE)
                          : before || s->state == ST_STEP_COMPLETE;
        if (!allowed) {
            const char *when = v->variability == SA_FIXED ? "only before fmi2ExitInitializationMode"
                               : !s->model_exchange
                                   ? "in states 'instantiated', 'initialization mode', 'step complete'"
                               : v->causality == SA_INPUT
                                   ? "in states 'instantiated', 'initialization mode', 'event mode', 'continuous time mode'"
                                   : "in states 'instantiated', 'initialization mode', 'event mode'";
            return refuse(s, "%s: %s (value reference %u) is a %s %s and can be set %s, not in state '%s'", call,
                          v->name, (unsigned)vr[i], VARIABILITY_NAMES[v->variability], CAUSALITY_NAMES[v->causality],
                          when, FMI2_STATE_NAMES[s->state]);
        }
    }
    return fmi2OK;
}

/* hosts read outputs in initialization mode: they follow the parameters and inputs (_preview_outputs) */
static void preview(Instance *s)
{
    if (!initialized(s) && (s->state == ST_INSTANTIATED || s->state == ST_INITIALIZATION_MODE))
        sa_model_initial_outputs(s);
}

/* whether a get needs the model evaluated at the current point: a state derivative, or in Model
   Exchange an output (it follows the states and inputs the host set since the last evaluation) */
static int computed_values_requested(const Instance *s, const fmi2ValueReference vr[], size_t n)
{
    if (SA_N_STATES == 0) return 0;
    int running = s->model_exchange && (s->state == ST_EVENT_MODE || s->state == ST_CONTINUOUS_TIME_MODE);
    for (size_t i = 0; i < n; i++)
        if (is_derivative(vr[i]) || (running && SA_VARIABLES[vr[i]].causality == SA_OUTPUT)) return 1;
    return 0;
}

/* the state derivatives at the current point (models without states: none); 0, or -1 with a message */
static int model_derivatives(Instance *s, double dx[], char *err, size_t size)
{
#if SA_N_STATES > 0
    return sa_model_derivatives(s, dx, err, size);
#else
    (void)s, (void)dx, (void)err, (void)size;
    return 0;
#endif
}

static const char *const GET_CALLS[4] = {"fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString"};
static const char *const SET_CALLS[4] = {"fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString"};
static const unsigned GET_MASKS[4] = {MASK_fmi2GetReal, MASK_fmi2GetInteger, MASK_fmi2GetBoolean, MASK_fmi2GetString};
static const unsigned SET_MASKS[4] = {MASK_fmi2SetReal, MASK_fmi2SetInteger, MASK_fmi2SetBoolean, MASK_fmi2SetString};

static fmi2Status get_values(fmi2Component c, int kind, const fmi2ValueReference vr[], size_t n, void *out)
{
    CHECK_INSTANCE(c)
    if (n > 0 && (vr == NULL || out == NULL)) return refuse(s, "%s: NULL array for %zu values", GET_CALLS[kind], n);
    CHECK_MASK(GET_MASKS[kind], GET_CALLS[kind])
    if (check_request(s, GET_CALLS[kind], kind, vr, n, 0) != fmi2OK) return fmi2Error;
    preview(s);
    double dx[SA_N_STATES > 0 ? SA_N_STATES : 1];
    if (kind == SA_REAL && computed_values_requested(s, vr, n)) {
        char buf[SA_MESSAGE_SIZE];
        if (model_derivatives(s, dx, buf, sizeof buf) != 0) return refuse(s, "%s: %s", GET_CALLS[kind], buf);
    }
    for (size_t i = 0; i < n; i++) {
        if (is_derivative(vr[i])) {
            ((fmi2Real *)out)[i] = dx[vr[i] - SA_NVARS];
            continue;
        }
        switch (kind) {
        case SA_REAL: ((fmi2Real *)out)[i] = s->real[vr[i]]; break;
        case SA_INTEGER: ((fmi2Integer *)out)[i] = s->integer[vr[i]]; break;
        case SA_BOOLEAN: ((fmi2Boolean *)out)[i] = s->integer[vr[i]] ? fmi2True : fmi2False; break;
        default: ((fmi2String *)out)[i] = s->string[vr[i]]; break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    return get_values(c, SA_REAL, vr, n, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[])
{
    return get_values(c, SA_INTEGER, vr, n, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[])
{
    return get_values(c, SA_BOOLEAN, vr, n, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[])
{
    return get_values(c, SA_STRING, vr, n, value);
}

static fmi2Status set_values(fmi2Component c, int kind, const fmi2ValueReference vr[], size_t n, const void *in)
{
    CHECK_INSTANCE(c)
    if (n > 0 && (vr == NULL || in == NULL)) return refuse(s, "%s: NULL array for %zu values", SET_CALLS[kind], n);
    if (kind == SA_STRING) {
        const fmi2String *v = in;
        for (size_t i = 0; i < n; i++) {
            if (v[i] == NULL) {
                char list[SA_MESSAGE_SIZE / 2];
                size_t used = 0;
                used += (size_t)snprintf(list, sizeof list, "[");
                for (size_t j = 0; j < n && used < sizeof list; j++)
                    used += (size_t)(v[j] ? snprintf(list + used, sizeof list - used, "%s'%s'", j ? ", " : "", v[j])
                                          : snprintf(list + used, sizeof list - used, "%sNone", j ? ", " : ""));
                if (used < sizeof list) snprintf(list + used, sizeof list - used, "]");
                return refuse(s, "fmi2SetString: values %s must be strings (not NULL)", list);
            }
        }
    }
    if (check_request(s, SET_CALLS[kind], kind, vr, n, 1) != fmi2OK) return fmi2Error;
    CHECK_MASK(SET_MASKS[kind], SET_CALLS[kind])
    for (size_t i = 0; i < n; i++) {
        switch (kind) {
        case SA_REAL: s->real[vr[i]] = ((const fmi2Real *)in)[i]; break;
        case SA_INTEGER: s->integer[vr[i]] = ((const fmi2Integer *)in)[i]; break;
        case SA_BOOLEAN: s->integer[vr[i]] = ((const fmi2Boolean *)in)[i] != 0; break;
        default: {
            char *copy = strdup(((const fmi2String *)in)[i]);
            if (copy == NULL) return refuse(s, "fmi2SetString: out of memory");
            free(s->string[vr[i]]);
            s->string[vr[i]] = copy;
        }
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[])
{
    return set_values(c, SA_REAL, vr, n, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[])
{
    return set_values(c, SA_INTEGER, vr, n, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[])
{
    return set_values(c, SA_BOOLEAN, vr, n, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[])
{
    return set_values(c, SA_STRING, vr, n, value);
}

/* ------------------------------------------------------------------ stepping */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    (void)no_prior;
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2DoStep)
    char buf[SA_MESSAGE_SIZE], a[32], b[32];
    double expected = s->time;
    if (!(h > 0.0 && isfinite(h)))
        return refuse(s, "fmi2DoStep at t = %s s: communicationStepSize = %s s must be finite and > 0", sa_repr(a, t),
                      sa_repr(b, h));
    if (fabs(t - expected) > SA_TIME_TOLERANCE * fmax(1.0, fabs(expected)))
        return refuse(s,
                      "fmi2DoStep at t = %s s, but this FMU is at t = %s s: communication points must follow each "
                      "other (no rollback without fmi2SetFMUstate)",
                      sa_repr(a, t), sa_repr(b, expected));
    if (sa_model_check_step(s, t, h, buf, sizeof buf)) return refuse(s, "fmi2DoStep at t = %s s: %s", sa_repr(a, t), buf);
    if (sa_model_step(s, t, h, buf, sizeof buf) != 0) {
        s->state = ST_STEP_FAILED;
        if (s->fmi.logging_on) {
            char line[SA_MESSAGE_SIZE + 128];
            snprintf(line, sizeof line, "doStep(%.9g s, %.9g s) failed: %s", t, h, buf);
            host_log(s, fmi2Error, line);
        }
        s->fmi.last_step_status = fmi2Discard;
        return fmi2Discard;
    }
    s->step_count += 1;
    s->time = t + h;
    s->fmi.last_step_status = fmi2OK;
    s->fmi.last_successful_time = t + h;
    return fmi2OK;
}

/* fmi2CancelStep, the status queries (fmi2GetStatus & co) and fmi2_unsupported: fmi2_common.c */

/* ------------------------------------------------------------------ Model Exchange (models with states)
   The host's solver integrates the states; the model gives their derivatives at the states, time and
   inputs the host set. The pressure clipping depends on the inputs only, so that between two changes of
   the inputs the right-hand side is smooth. The outputs S and tau use the pressures sampled at the last
   completed integrator step or event (fmi2CompletedIntegratorStep, fmi2NewDiscreteStates), as
   co-simulation uses those of the last step: no output feeds an input through. The event indicators are the distances of the joint angles to the
   ends of their ranges, and an angle outside its range ends the simulation (as a co-simulation step
   fails there). */
#if SA_N_STATES > 0
/* a state vector of the host: n must be SA_N_STATES, the array not NULL */
static fmi2Status check_vector(const Instance *s, const char *call, const void *x, size_t n, size_t expected,
                               const char *what)
{
    if (n != expected)
        return refuse(s, "%s: %zu %s given, this FMU has %zu", call, n, what, expected);
    if (n > 0 && x == NULL) return refuse(s, "%s: NULL array for %zu values", call, n);
    return fmi2OK;
}

/* the end of the simulation when a joint left its range: logged, state 'error' */
static fmi2Status check_event(Instance *s, const char *call, fmi2Boolean *terminate)
{
    char why[SA_MESSAGE_SIZE];
    if (!sa_model_event(s, why, sizeof why)) return fmi2OK;
    if (terminate != NULL) *terminate = fmi2True;
    snprintf(s->failure, sizeof s->failure, "%s", why);
    s->has_failure = 1;
    s->state = ST_ERROR;
    return refuse(s, "%s: %s", call, why);
}

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2EnterEventMode)
    s->state = ST_EVENT_MODE;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2NewDiscreteStates)
    if (info == NULL) return refuse(s, "fmi2NewDiscreteStates: the fmi2EventInfo pointer is NULL");
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return check_event(s, "fmi2NewDiscreteStates", &info->terminateSimulation);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2EnterContinuousTimeMode)
    s->state = ST_CONTINUOUS_TIME_MODE;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_set_state_prior, fmi2Boolean *enter_event,
                                       fmi2Boolean *terminate)
{
    (void)no_set_state_prior;
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2CompletedIntegratorStep)
    if (enter_event == NULL || terminate == NULL)
        return refuse(s, "fmi2CompletedIntegratorStep: NULL enterEventMode or terminateSimulation pointer");
    *enter_event = fmi2False;
    *terminate = fmi2False;
    s->step_count += 1;
    return check_event(s, "fmi2CompletedIntegratorStep", terminate);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2SetTime)
    char a[32];
    if (!isfinite(time)) return refuse(s, "fmi2SetTime: time = %s s must be finite", sa_repr(a, time));
    s->time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2SetContinuousStates)
    if (check_vector(s, "fmi2SetContinuousStates", x, nx, SA_N_STATES, "states") != fmi2OK) return fmi2Error;
    char a[32], b[32];
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            return refuse(s, "fmi2SetContinuousStates at t = %s s: state %s = %s must be finite", sa_repr(a, s->time),
                          SA_VARIABLES[SA_STATE_VRS[i]].name, sa_repr(b, x[i]));
    for (size_t i = 0; i < nx; i++) s->real[SA_STATE_VRS[i]] = x[i];
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetContinuousStates)
    if (check_vector(s, "fmi2GetContinuousStates", x, nx, SA_N_STATES, "states") != fmi2OK) return fmi2Error;
    preview(s);
    for (size_t i = 0; i < nx; i++) x[i] = s->real[SA_STATE_VRS[i]];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetDerivatives)
    if (check_vector(s, "fmi2GetDerivatives", dx, nx, SA_N_STATES, "derivatives") != fmi2OK) return fmi2Error;
    char buf[SA_MESSAGE_SIZE];
    if (sa_model_derivatives(s, dx, buf, sizeof buf) != 0) return refuse(s, "fmi2GetDerivatives: %s", buf);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t ni)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetEventIndicators)
    if (check_vector(s, "fmi2GetEventIndicators", z, ni, SA_N_EVENT_INDICATORS, "event indicators") != fmi2OK)
        return fmi2Error;
    preview(s);
    sa_model_event_indicators(s, z);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetNominalsOfContinuousStates)
    if (check_vector(s, "fmi2GetNominalsOfContinuousStates", x_nominal, nx, SA_N_STATES, "nominals") != fmi2OK)
        return fmi2Error;
    for (size_t i = 0; i < nx; i++) x_nominal[i] = SA_STATE_NOMINALS[i];
    return fmi2OK;
}
#endif

/* ------------------------------------------------------------------ FMU states (instance.c) */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetFMUstate)
    if (state == NULL) return refuse(s, "fmi2GetFMUstate: the state pointer is NULL");
    char err[SA_MESSAGE_SIZE];
    if (sa_state_capture(s, state, err, sizeof err) != 0) return refuse(s, "fmi2GetFMUstate: %s", err);
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2SetFMUstate)
    char err[SA_MESSAGE_SIZE];
    if (sa_state_restore(s, state, err, sizeof err) != 0) return refuse(s, "fmi2SetFMUstate: %s", err);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    CHECK_INSTANCE(c)
    if (sa_state_free(state) != 0)
        return refuse(s, "fmi2FreeFMUstate: the argument is not a live FMU state of this FMU (freed already?): "
                         "ignored");
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    CHECK_INSTANCE(c)
    const char *text;
    char err[SA_MESSAGE_SIZE];
    if (size == NULL || !sa_is_state(state))
        return refuse(s, "fmi2SerializedFMUstateSize: the argument is not an FMU state of a softarm FMU");
    if (sa_state_serialize(state, &text, size, err, sizeof err) != 0)
        return refuse(s, "fmi2SerializedFMUstateSize: %s", err);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte out[], size_t size)
{
    CHECK_INSTANCE(c)
    const char *text;
    size_t length;
    char err[SA_MESSAGE_SIZE];
    if (sa_state_serialize(state, &text, &length, err, sizeof err) != 0)
        return refuse(s, "fmi2SerializeFMUstate: %s", err);
    if (length > size || (length > 0 && out == NULL))
        return refuse(s, "fmi2SerializeFMUstate: %zu bytes given, %zu needed", size, length);
    memcpy(out, text, length);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *state)
{
    CHECK_INSTANCE(c)
    if (state == NULL || (size > 0 && in == NULL)) return refuse(s, "fmi2DeSerializeFMUstate: NULL argument");
    char err[SA_MESSAGE_SIZE];
    if (sa_state_deserialize(in, size, state, err, sizeof err) != 0)
        return refuse(s, "fmi2DeSerializeFMUstate: %s", err);
    return fmi2OK;
}

/* ------------------------------------------------------------------ directional derivatives */
#if SA_N_STATES > 0
/* the exact derivatives of the model (sa_model_directional_derivative: forward mode, no finite
   differences); dvUnknown is written only when the whole call succeeds (the model checks every value
   reference and seed first) */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    CHECK_INSTANCE(c)
    const char *call = "fmi2GetDirectionalDerivative";
    if (nUnknown > 0 && (vUnknown_ref == NULL || dvUnknown == NULL))
        return refuse(s, "%s: NULL array for %zu unknowns (vUnknown_ref, dvUnknown)", call, nUnknown);
    if (nKnown > 0 && (vKnown_ref == NULL || dvKnown == NULL))
        return refuse(s, "%s: NULL array for %zu knowns (vKnown_ref, dvKnown)", call, nKnown);
    CHECK_STATE(fmi2GetDirectionalDerivative) /* initialization mode and after it, either interface */
    char err[SA_MESSAGE_SIZE];
    if (sa_model_directional_derivative(s, vKnown_ref, nKnown, dvKnown, vUnknown_ref, nUnknown, dvUnknown, err,
                                        sizeof err) != 0)
        return refuse(s, "%s: %s", call, err);
    return fmi2OK;
}
#else
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return fmi2_unsupported(c, "fmi2GetDirectionalDerivative");
}
#endif
