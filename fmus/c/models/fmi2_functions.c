/*
 * fmi2_functions.c: the FMI 2.0 layer over every C model (plant.c, controller.c, pulse.c): the native
 * softarm FMUs (model in C, no Python). Co-simulation for every model; Model Exchange and exact
 * directional derivatives for a model with continuous states (the plant), in the same binary.
 *
 * It mirrors fmus/slave_base.py: the same state machine (the masks of fmi2_call_states.h, generated from
 * its CALL_STATES and, for Model Exchange, fmus/model_exchange_states.py), the same argument checks and
 * the same messages (numbers formatted as Python formats them). What a call does beyond its FMI 2.0
 * names and types (the variable checks, Model Exchange's calls, FMU states and their JSON serialization
 * in the Python FMUs' layout) is instance.c's, which any FMI version's layer shares. Refused calls are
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

/* the rest of a call whose work is instance.c's (sa_...: 0, or -1 with the refusal's message in err) */
#define SHARED(work)                                                                                         \
    char err[SA_MESSAGE_SIZE];                                                                               \
    if ((work) != 0) return refuse(s, "%s", err);                                                            \
    return fmi2OK;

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
    Instance *s = sa_instance_new(name ? name : "", type == fmi2ModelExchange);
    if (s == NULL) return NULL;
    if (sa_live_add(s, SA_LIVE_INSTANCE) != 0) {
        sa_instance_free(s);
        return NULL;
    }
    s->fmi.cb = cb;
    s->fmi.logging_on = logging_on;
    s->fmi.last_step_status = fmi2OK;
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
    sa_instance_free((Instance *)c);
}

/* ------------------------------------------------------------------ calls without values */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop)
{
    (void)tol_defined, (void)tol;
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2SetupExperiment)
    char err[SA_MESSAGE_SIZE];
    if (sa_check_experiment("fmi2SetupExperiment", start, stop_defined, stop, err, sizeof err) != 0)
        return refuse(s, "%s", err);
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
    if (sa_initialize(s) != 0) {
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
    sa_instance_reset(s);
    return fmi2OK;
}

/* ------------------------------------------------------------------ variable access */
/* a state derivative der(<state>) (value reference SA_VR_DERIVATIVE(i)): computed, never set */
static int is_derivative(fmi2ValueReference vr) { return vr >= SA_NVARS && vr < (fmi2ValueReference)(SA_NVARS + SA_N_STATES); }

/* when a parameter or input can be set: before initialization; a tunable parameter or an input also in
   step complete (co-simulation), in event mode (Model Exchange) and, an input, in continuous time mode */
int sa_settable(const Instance *s, const SaVariable *v, char *when, size_t size)
{
    int before = SA_BEFORE_INITIALIZATION(s->state);
    int allowed = v->variability == SA_FIXED ? before
                  : s->model_exchange
                      ? before || s->state == ST_EVENT_MODE ||
                            (v->causality == SA_INPUT && s->state == ST_CONTINUOUS_TIME_MODE)
                      : before || s->state == ST_STEP_COMPLETE;
    if (allowed) return 1;
    snprintf(when, size, "%s",
             v->variability == SA_FIXED ? "only before fmi2ExitInitializationMode"
             : !s->model_exchange       ? "in states 'instantiated', 'initialization mode', 'step complete'"
             : v->causality == SA_INPUT
                 ? "in states 'instantiated', 'initialization mode', 'event mode', 'continuous time mode'"
                 : "in states 'instantiated', 'initialization mode', 'event mode'");
    return 0;
}

/* SoftArmSlave._check_request: 0, or a refusal logged (fmi2Error) */
static fmi2Status check_request(const Instance *s, const char *call, int kind, const fmi2ValueReference vr[],
                                size_t n, int setting)
{
    char err[SA_MESSAGE_SIZE];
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
        if (sa_check_variable(s, call, vr[i], kind, setting, TYPE_NAMES, err, sizeof err) != 0)
            return refuse(s, "%s", err);
    }
    return fmi2OK;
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
    sa_preview(s);
    double dx[SA_N_STATES > 0 ? SA_N_STATES : 1];
    char err[SA_MESSAGE_SIZE];
    if (kind == SA_REAL && sa_computed_values(s, GET_CALLS[kind], vr, n, dx, err, sizeof err) != 0)
        return refuse(s, "%s", err);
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
    char buf[SA_MESSAGE_SIZE];
    if (sa_check_step(s, "fmi2DoStep", "fmi2SetFMUstate", t, h, buf, sizeof buf) != 0 ||
        sa_check_model_step(s, "fmi2DoStep", t, h, buf, sizeof buf) != 0)
        return refuse(s, "%s", buf);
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
/* the end of the simulation when a joint left its range: logged, state 'error' */
static fmi2Status check_event(Instance *s, const char *call, fmi2Boolean *terminate)
{
    char err[SA_MESSAGE_SIZE];
    if (sa_event(s, call, err, sizeof err) == 0) return fmi2OK;
    if (terminate != NULL) *terminate = fmi2True;
    s->state = ST_ERROR;
    return refuse(s, "%s", err);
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
    SHARED(sa_set_time(s, "fmi2SetTime", time, err, sizeof err))
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2SetContinuousStates)
    SHARED(sa_set_continuous_states(s, "fmi2SetContinuousStates", x, nx, err, sizeof err))
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetContinuousStates)
    SHARED(sa_get_continuous_states(s, "fmi2GetContinuousStates", x, nx, err, sizeof err))
}

/* (allowed after initialization only: the preview of sa_get_derivatives does nothing) */
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetDerivatives)
    SHARED(sa_get_derivatives(s, "fmi2GetDerivatives", dx, nx, err, sizeof err))
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t ni)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetEventIndicators)
    SHARED(sa_get_event_indicators(s, "fmi2GetEventIndicators", z, ni, err, sizeof err))
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetNominalsOfContinuousStates)
    SHARED(sa_get_nominals(s, "fmi2GetNominalsOfContinuousStates", x_nominal, nx, err, sizeof err))
}
#endif

/* ------------------------------------------------------------------ FMU states (instance.c) */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetFMUstate)
    SHARED(sa_get_fmu_state(s, "fmi2GetFMUstate", state, err, sizeof err))
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2SetFMUstate)
    SHARED(sa_set_fmu_state(s, "fmi2SetFMUstate", state, err, sizeof err))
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
    SHARED(sa_serialized_fmu_state_size("fmi2SerializedFMUstateSize", state, size, err, sizeof err))
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte out[], size_t size)
{
    CHECK_INSTANCE(c)
    SHARED(sa_serialize_fmu_state("fmi2SerializeFMUstate", state, out, size, err, sizeof err))
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *state)
{
    CHECK_INSTANCE(c)
    SHARED(sa_deserialize_fmu_state("fmi2DeSerializeFMUstate", in, size, state, err, sizeof err))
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
    SHARED(sa_directional_derivative(s, call, vKnown_ref, nKnown, dvKnown, vUnknown_ref, nUnknown, dvUnknown, err,
                                   sizeof err))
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
