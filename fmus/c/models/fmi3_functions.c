/*
 * fmi3_functions.c: the FMI 3.0 layer over every C model (plant.c, controller.c, pulse.c), the native
 * FMUs SoftArmPlantNative3.fmu ... Co-simulation for every model; Model Exchange and exact directional
 * derivatives for a model with continuous states (the plant); for a model with a sample clock (the
 * controller) a periodic input clock whose ticks are its samples, in the same binary. The model files
 * and instance.c (number formatting, FMU states and their serialization, the version-neutral part of
 * the calls: variable checks, Model Exchange, FMU state calls) are the FMI 2.0 layer's.
 *
 * The states in which each call is allowed are fmus/fmi3_states.py's table (fmi3_call_states.h, a mask
 * per call and interface). It follows the FMI 2.0 layer (fmi2_functions.c): the same checks, the same
 * messages with the FMI 3.0 names, the same numbers; what FMI 3.0 changes:
 *  - no error state: every call that returns fmi3Error leaves the instance in 'terminated' (FMI 3.0
 *    section 2.3.1); a message says why when the host enabled the category (never otherwise);
 *  - a co-simulation step whose model step fails returns fmi3Discard with the instance as it was before
 *    the call (section 2.2.3): the host may retry a shorter step or terminate;
 *  - the variables time (independent), der(<state>) and the event indicators have value references
 *    after the class's own (softarm_variables.h), the clock after them;
 *  - the controller's samples: without event mode (eventModeUsed = false) fmi3DoStep runs them as the
 *    FMI 2.0 controller does; with event mode each tick of the clock is one sample, computed when the
 *    host reads a clocked output or calls fmi3UpdateDiscreteStates while the clock is active, and
 *    fmi3DoStep only moves time on to the next tick at most.
 */
#define _POSIX_C_SOURCE 200809L /* strdup */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

#ifndef SA_N_CLOCKS
#error "softarm_variables.h of an FMI 3.0 build defines SA_N_CLOCKS and the FMI 3.0 value references"
#endif

const char *const FMI3_STATE_NAMES[FMI3_N_STATES] = {FMI3_STATE_NAME_LIST};

static const char *const TYPE_NAMES[4] = {"Float64", "Int32", "Boolean", "String"};

/* ------------------------------------------------------------------ logging
   The categories of the modelDescription.xml's LogCategories, one bit each; loggingOn enables all of
   them, fmi3SetDebugLogging each. The FMU calls the logger only for an enabled category (FMI 3.0
   section 2.3.1: never when logging is off). */
static const char *const CATEGORIES[] = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
                                         "logAll"};
#define N_CATEGORIES ((int)(sizeof CATEGORIES / sizeof CATEGORIES[0]))
#define ALL_CATEGORIES ((1 << N_CATEGORIES) - 1)

static int category_of(fmi3Status status)
{
    switch (status) {
    case fmi3Warning: return 0;
    case fmi3Discard: return 1;
    case fmi3Error: return 2;
    case fmi3Fatal: return 3;
    default: return 4;
    }
}

static void host_log(const Instance *s, fmi3Status status, const char *msg)
{
    int k = category_of(status);
    if (s->fmi.logger == NULL || !((s->fmi.logging_on >> k) & 1)) return;
    /* '#' starts a value reference in an FMI 3.0 message (#<vr>#): a plain '#' is written '##' */
    if (strchr(msg, '#') == NULL) {
        s->fmi.logger(s->fmi.env, status, CATEGORIES[k], msg);
        return;
    }
    size_t n = strlen(msg), j = 0;
    char *esc = malloc(2 * n + 1);
    if (esc == NULL) return;
    for (size_t i = 0; i < n; i++) {
        esc[j++] = msg[i];
        if (msg[i] == '#') esc[j++] = '#';
    }
    esc[j] = '\0';
    s->fmi.logger(s->fmi.env, status, CATEGORIES[k], esc);
    free(esc);
}

/* a message of a failed call, logged with fmi3Error */
static void log_error(const Instance *s, const char *fmt, va_list ap)
{
    char msg[SA_MESSAGE_SIZE];
    vsnprintf(msg, sizeof msg, fmt, ap);
    host_log(s, fmi3Error, msg);
}

/* a refused call: logged (when enabled), the instance terminated (FMI 3.0 has no error state), fmi3Error */
static fmi3Status refuse(Instance *s, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static fmi3Status refuse(Instance *s, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    log_error(s, fmt, ap);
    va_end(ap);
    s->state = ST_TERMINATED;
    return fmi3Error;
}

void sa_warn(Instance *s, const char *fmt, ...)
{
    if (!((s->fmi.logging_on >> category_of(fmi3Warning)) & 1)) return;
    char msg[SA_MESSAGE_SIZE], line[SA_MESSAGE_SIZE + 64];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    snprintf(line, sizeof line, "t = %.9g s: %s", s->time, msg);
    host_log(s, fmi3Warning, line);
}

#define CHECK_INSTANCE(c)                                                                                    \
    Instance *s = (Instance *)(c);                                                                           \
    if (s == NULL) return fmi3Error;

/* the state check of a call of the table: "<call> is not allowed in state '<state>'" (with the failure
   that terminated the instance, if any), or "<call> is a <interface> call" when the instance's interface
   has no such call */
static fmi3Status refuse_state(Instance *s, const char *call, unsigned cs_mask, unsigned me_mask)
{
    if ((s->model_exchange ? me_mask : cs_mask) == 0u)
        return refuse(s, "%s is not a call of %s: this instance is %s", call,
                      s->model_exchange ? "Model Exchange" : "co-simulation",
                      s->model_exchange ? "Model Exchange (fmi3InstantiateModelExchange)"
                                        : "co-simulation (fmi3InstantiateCoSimulation)");
    if (s->state == ST_TERMINATED && s->has_failure)
        return refuse(s, "%s is not allowed in state '%s' (%s)", call, FMI3_STATE_NAMES[s->state], s->failure);
    return refuse(s, "%s is not allowed in state '%s'", call, FMI3_STATE_NAMES[s->state]);
}

#define ALLOWS(cs_mask, me_mask) ((((s->model_exchange ? (me_mask) : (cs_mask))) >> s->state) & 1u)
#define CHECK_MASKS(cs_mask, me_mask, call)                                                                  \
    if (!ALLOWS(cs_mask, me_mask)) return refuse_state(s, call, cs_mask, me_mask);
#define CHECK_STATE(call) CHECK_MASKS(MASK_CS_##call, MASK_ME_##call, #call)

/* the rest of a call whose work is instance.c's (sa_...: 0, or -1 with the refusal's message in err) */
#define SHARED(work)                                                                                         \
    char err[SA_MESSAGE_SIZE];                                                                               \
    if ((work) != 0) return refuse(s, "%s", err);                                                            \
    return fmi3OK;

/* ------------------------------------------------------------------ the value references
   0 .. SA_NVARS - 1: the class's variables (SA_VARIABLES); then der(<state>), the event indicators, time
   and the clock (softarm_variables.h: SA_FMI3_VR_...) */
enum { VR_CLASS, VR_DERIVATIVE, VR_EVENT_INDICATOR, VR_TIME, VR_CLOCK, VR_NONE };

static int vr_kind(fmi3ValueReference vr)
{
    if (vr < SA_NVARS) return VR_CLASS;
    if (vr < SA_FMI3_VR_EVENT_INDICATORS) return VR_DERIVATIVE;
    if (vr < SA_FMI3_VR_TIME) return VR_EVENT_INDICATOR;
    if (vr == SA_FMI3_VR_TIME) return VR_TIME;
#if SA_N_CLOCKS > 0
    if (vr == SA_FMI3_VR_CLOCK) return VR_CLOCK;
#endif
    return VR_NONE;
}

static const char *vr_name(fmi3ValueReference vr)
{
    return vr < SA_NVARS ? SA_VARIABLES[vr].name : SA_FMI3_EXTRA_NAMES[vr - SA_NVARS];
}

static int clocked(fmi3ValueReference vr)
{
#if SA_N_CLOCKS > 0
    return vr < SA_NVARS && SA_CLOCKED[vr];
#else
    (void)vr;
    return 0;
#endif
}

/* ------------------------------------------------------------------ instantiation */
/* a refusal before there is an instance: logged through a stand-in */
static void refuse_instantiation(const char *name, int logging_on, fmi3InstanceEnvironment env,
                                 fmi3LogMessageCallback logger, const char *fmt, ...)
    __attribute__((format(printf, 5, 6)));
static void refuse_instantiation(const char *name, int logging_on, fmi3InstanceEnvironment env,
                                 fmi3LogMessageCallback logger, const char *fmt, ...)
{
    Instance *probe = calloc(1, sizeof *probe);
    if (probe == NULL) return;
    probe->fmi.env = env;
    probe->fmi.logger = logger;
    probe->fmi.instance_name = (char *)name;
    probe->fmi.logging_on = logging_on ? ALL_CATEGORIES : 0;
    va_list ap;
    va_start(ap, fmt);
    log_error(probe, fmt, ap);
    va_end(ap);
    free(probe);
}

static Instance *instantiate(const char *call, fmi3String name, fmi3String token, fmi3Boolean logging_on,
                             fmi3InstanceEnvironment env, fmi3LogMessageCallback logger, int model_exchange,
                             int event_mode_used)
{
    int blank = 1;
    for (const char *c = name; c != NULL && *c; c++)
        if (*c != ' ' && *c != '\t' && *c != '\n' && *c != '\r') blank = 0;
    if (blank) { /* FMI 3.0 section 2.3.1: at least one character that is not white space */
        refuse_instantiation("", logging_on, env, logger, "%s: instanceName must be a non-empty string", call);
        return NULL;
    }
    if (token == NULL || strcmp(token, SA_GUID) != 0) {
        refuse_instantiation(name, logging_on, env, logger,
                             "%s: instantiationToken '%s' does not match this FMU's modelDescription.xml (%s has "
                             "'%s')",
                             call, token ? token : "(null)", SA_MODEL_IDENTIFIER, SA_GUID);
        return NULL;
    }
    Instance *s = sa_instance_new(name, model_exchange);
    if (s == NULL) return NULL;
    s->fmi.env = env;
    s->fmi.logger = logger;
    s->fmi.logging_on = logging_on ? ALL_CATEGORIES : 0;
    s->fmi.event_mode_used = event_mode_used;
    return s;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resource_path,
                                          fmi3Boolean visible, fmi3Boolean logging_on, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logger)
{
    (void)resource_path, (void)visible;
    if (SA_N_STATES == 0) {
        refuse_instantiation(name ? name : "", logging_on, env, logger,
                             "fmi3InstantiateModelExchange: %s is a co-simulation FMU (no ModelExchange element)",
                             SA_MODEL_IDENTIFIER);
        return NULL;
    }
    return instantiate("fmi3InstantiateModelExchange", name, token, logging_on, env, logger, 1, 0);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resource_path,
                                         fmi3Boolean visible, fmi3Boolean logging_on, fmi3Boolean event_mode_used,
                                         fmi3Boolean early_return_allowed, const fmi3ValueReference required[],
                                         size_t n_required, fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback logger, fmi3IntermediateUpdateCallback update)
{
    (void)resource_path, (void)visible, (void)early_return_allowed, (void)required, (void)update;
    const char *call = "fmi3InstantiateCoSimulation";
    if (event_mode_used && !SA_HAS_EVENT_MODE) {
        refuse_instantiation(name ? name : "", logging_on, env, logger,
                             "%s: eventModeUsed = true, but %s has no event mode (hasEventMode = false)", call,
                             SA_MODEL_IDENTIFIER);
        return NULL;
    }
    if (n_required > 0) {
        refuse_instantiation(name ? name : "", logging_on, env, logger,
                             "%s: %zu requiredIntermediateVariables given, but %s has no intermediate update "
                             "(providesIntermediateUpdate = false)",
                             call, n_required, SA_MODEL_IDENTIFIER);
        return NULL;
    }
    /* early return is never used: every step ends where the host asked */
    return instantiate(call, name, token, logging_on, env, logger, 0, event_mode_used ? 1 : 0);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resource_path,
                                               fmi3Boolean visible, fmi3Boolean logging_on,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback logger,
                                               fmi3ClockUpdateCallback clock_update,
                                               fmi3LockPreemptionCallback lock, fmi3UnlockPreemptionCallback unlock)
{
    (void)token, (void)resource_path, (void)visible, (void)clock_update, (void)lock, (void)unlock;
    refuse_instantiation(name ? name : "", logging_on, env, logger,
                         "fmi3InstantiateScheduledExecution: %s has no scheduled execution (no ScheduledExecution "
                         "element)",
                         SA_MODEL_IDENTIFIER);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) { sa_instance_free((Instance *)c); }

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String categories[])
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3SetDebugLogging)
    if (n == 0) {
        s->fmi.logging_on = on ? ALL_CATEGORIES : 0;
        return fmi3OK;
    }
    if (categories == NULL) return refuse(s, "fmi3SetDebugLogging: NULL array for %zu categories", n);
    int bits = 0;
    for (size_t i = 0; i < n; i++) {
        int k = -1;
        for (int j = 0; j < N_CATEGORIES; j++)
            if (categories[i] != NULL && strcmp(categories[i], CATEGORIES[j]) == 0) k = j;
        if (k < 0)
            return refuse(s,
                          "fmi3SetDebugLogging: category '%s' is not one of the LogCategories (logStatusWarning, "
                          "logStatusDiscard, logStatusError, logStatusFatal, logAll)",
                          categories[i] ? categories[i] : "(null)");
        bits |= 1 << k;
    }
    s->fmi.logging_on = on ? (s->fmi.logging_on | bits) : (s->fmi.logging_on & ~bits);
    return fmi3OK;
}

/* ------------------------------------------------------------------ initialization, termination */
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tol_defined, fmi3Float64 tol, fmi3Float64 start,
                                       fmi3Boolean stop_defined, fmi3Float64 stop)
{
    (void)tol_defined, (void)tol;
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3EnterInitializationMode)
    char err[SA_MESSAGE_SIZE];
    if (sa_check_experiment("fmi3EnterInitializationMode", start, stop_defined, stop, err, sizeof err) != 0)
        return refuse(s, "%s", err);
    s->start_time = s->time = start;
    s->fmi.stop_defined = stop_defined ? 1 : 0;
    s->fmi.stop_time = stop;
    s->state = ST_INITIALIZATION_MODE;
    return fmi3OK;
}

/* with event mode, the controller's samples are the ticks of its clock, whose interval is constant: else
   a failed initialization (sa_initialization_failed) */
static int check_clock_interval(Instance *s)
{
#if SA_N_CLOCKS > 0
    if (s->model_exchange || !s->fmi.event_mode_used) return 0;
    double T = sa_model_sample_period(s);
    if (T != SA_CLOCK_INTERVAL) {
        char a[32], b[32], why[SA_MESSAGE_SIZE];
        snprintf(why, sizeof why,
                 "T = %s s differs from the interval %s s of the clock %s (intervalVariability = constant): with "
                 "event mode each tick is one sample; set T = %s s, or instantiate without event mode (then a "
                 "step of n*T runs n samples)",
                 sa_repr(a, T), sa_repr(b, SA_CLOCK_INTERVAL), SA_FMI3_EXTRA_NAMES[SA_FMI3_VR_CLOCK - SA_NVARS],
                 sa_repr(b, SA_CLOCK_INTERVAL));
        return sa_initialization_failed(s, why);
    }
#else
    (void)s;
#endif
    return 0;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3ExitInitializationMode)
    s->fmi.clock_active = 0;
    if (sa_initialize(s) != 0 || check_clock_interval(s) != 0) {
        s->cache_valid = 0;
        return refuse(s, "%s", s->failure);
    }
    s->state = s->model_exchange || s->fmi.event_mode_used ? ST_EVENT_MODE : ST_STEP_MODE;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3Terminate)
    s->state = ST_TERMINATED;
    s->fmi.clock_active = 0;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c)
{
    CHECK_INSTANCE(c)
    sa_instance_reset(s);
    s->fmi.clock_active = 0;
    s->fmi.interval_reported = 0;
    s->fmi.stop_defined = 0;
    return fmi3OK;
}

/* ------------------------------------------------------------------ variable access */
static int clock_must_be_active(const Instance *s)
{
    /* FMI 3.0 section 2.2.9.3: a clocked variable is read only while its clock is active, except in
       initialization mode; without event mode the clock never ticks and the controller is plain
       co-simulation (its outputs read as discrete ones) */
    return SA_N_CLOCKS > 0 && !s->model_exchange && s->fmi.event_mode_used &&
           (s->state == ST_EVENT_MODE || s->state == ST_STEP_MODE) && !s->fmi.clock_active;
}

static unsigned clock_vr(void)
{
#if SA_N_CLOCKS > 0
    return SA_FMI3_VR_CLOCK;
#else
    return 0u;
#endif
}

static const char *clock_name(void)
{
#if SA_N_CLOCKS > 0
    return SA_FMI3_EXTRA_NAMES[SA_FMI3_VR_CLOCK - SA_NVARS];
#else
    return "";
#endif
}

/* when a parameter or input can be set: the masks of fmus/fmi3_states.py's table per causality and
   variability (fmi3_call_states.h) */
int sa_settable(const Instance *s, const SaVariable *v, char *when, size_t size)
{
    unsigned cs = 0u, me = 0u;
    const char *text = "";
    if (v->causality == SA_PARAMETER && v->variability == SA_FIXED)
        cs = SETTABLE_CS_PARAMETER_FIXED, me = SETTABLE_ME_PARAMETER_FIXED;
    else if (v->causality == SA_PARAMETER && v->variability == SA_TUNABLE)
        cs = SETTABLE_CS_PARAMETER_TUNABLE, me = SETTABLE_ME_PARAMETER_TUNABLE,
        text = s->model_exchange ? SETTABLE_ME_PARAMETER_TUNABLE_TEXT : SETTABLE_CS_PARAMETER_TUNABLE_TEXT;
    else if (v->causality == SA_INPUT && v->variability == SA_CONTINUOUS)
        cs = SETTABLE_CS_INPUT_CONTINUOUS, me = SETTABLE_ME_INPUT_CONTINUOUS,
        text = s->model_exchange ? SETTABLE_ME_INPUT_CONTINUOUS_TEXT : SETTABLE_CS_INPUT_CONTINUOUS_TEXT;
    else if (v->causality == SA_INPUT && v->variability == SA_DISCRETE)
        cs = SETTABLE_CS_INPUT_DISCRETE, me = SETTABLE_ME_INPUT_DISCRETE,
        text = s->model_exchange ? SETTABLE_ME_INPUT_DISCRETE_TEXT : SETTABLE_CS_INPUT_DISCRETE_TEXT;
    if (ALLOWS(cs, me)) return 1;
    if (v->variability == SA_FIXED)
        snprintf(when, size, "only before fmi3ExitInitializationMode");
    else
        snprintf(when, size, "in states %s", text);
    return 0;
}

/* the checks of one get or set (slave_base.SoftArmSlave._check_request in FMI 3.0 terms); fmi3OK or a
   refusal */
static fmi3Status check_request(Instance *s, const char *call, int kind, const fmi3ValueReference vr[], size_t n,
                                int setting)
{
    char err[SA_MESSAGE_SIZE];
    for (size_t i = 0; i < n; i++) {
        int what = vr_kind(vr[i]);
        if (what == VR_NONE)
            return refuse(s, "%s: value reference %u does not exist (this FMU has 0..%d)", call, (unsigned)vr[i],
                          SA_FMI3_N_VRS - 1);
        if (what == VR_CLOCK)
            return refuse(s, "%s: value reference %u is the clock %s: use fmi3%sClock", call, (unsigned)vr[i],
                          vr_name(vr[i]), setting ? "Set" : "Get");
        if (what != VR_CLASS) {
            if (kind != SA_REAL)
                return refuse(s, "%s: value reference %u is %s, a Float64 variable, not %s", call, (unsigned)vr[i],
                              vr_name(vr[i]), TYPE_NAMES[kind]);
            if (setting)
                return refuse(s, "%s: value reference %u is %s, %s: it cannot be set", call, (unsigned)vr[i],
                              vr_name(vr[i]),
                              what == VR_TIME ? "the independent variable (fmi3EnterInitializationMode, fmi3DoStep "
                                                "and fmi3SetTime set it)"
                              : what == VR_DERIVATIVE ? "a state derivative computed from the states and inputs"
                                                      : "an event indicator computed from the states");
            continue;
        }
        if (sa_check_variable(s, call, vr[i], kind, setting, TYPE_NAMES, err, sizeof err) != 0)
            return refuse(s, "%s", err);
        if (!setting && clocked(vr[i]) && clock_must_be_active(s))
            return refuse(s,
                          "%s: %s (value reference %u) is clocked by %s (value reference %u), which is not "
                          "active: a clocked variable can be read in initialization mode, while its clock is "
                          "active (fmi3SetClock until fmi3UpdateDiscreteStates) and after fmi3Terminate",
                          call, vr_name(vr[i]), (unsigned)vr[i], clock_name(), clock_vr());
    }
    return fmi3OK;
}

/* scalars only: one value per value reference */
static fmi3Status check_counts(Instance *s, const char *call, size_t n_vr, size_t n_values, const void *vr,
                               const void *values)
{
    if (n_values != n_vr)
        return refuse(s, "%s: nValues = %zu, but the %zu value references are scalars (nValues must equal "
                         "nValueReferences)",
                      call, n_values, n_vr);
    if (n_vr > 0 && (vr == NULL || values == NULL)) return refuse(s, "%s: NULL array for %zu values", call, n_vr);
    return fmi3OK;
}

static void model_event_indicators(Instance *s, double z[])
{
#if SA_N_STATES > 0
    sa_model_event_indicators(s, z);
#else
    (void)s, (void)z;
#endif
}

/* with the clock active, a clocked output is the tick's: computed from the inputs as they are now */
static int tick_outputs(Instance *s, const fmi3ValueReference vr[], size_t n, char *err, size_t size)
{
#if SA_N_CLOCKS > 0
    if (!s->fmi.clock_active) return 0;
    for (size_t i = 0; i < n; i++)
        if (clocked(vr[i])) return sa_model_sample(s, 0, err, size);
#else
    (void)s, (void)vr, (void)n, (void)err, (void)size;
#endif
    return 0;
}

static const char *const GET_CALLS[4] = {"fmi3GetFloat64", "fmi3GetInt32", "fmi3GetBoolean", "fmi3GetString"};
static const char *const SET_CALLS[4] = {"fmi3SetFloat64", "fmi3SetInt32", "fmi3SetBoolean", "fmi3SetString"};
static const unsigned GET_CS[4] = {MASK_CS_fmi3GetFloat64, MASK_CS_fmi3GetInt32, MASK_CS_fmi3GetBoolean,
                                   MASK_CS_fmi3GetString};
static const unsigned GET_ME[4] = {MASK_ME_fmi3GetFloat64, MASK_ME_fmi3GetInt32, MASK_ME_fmi3GetBoolean,
                                   MASK_ME_fmi3GetString};
static const unsigned SET_CS[4] = {MASK_CS_fmi3SetFloat64, MASK_CS_fmi3SetInt32, MASK_CS_fmi3SetBoolean,
                                   MASK_CS_fmi3SetString};
static const unsigned SET_ME[4] = {MASK_ME_fmi3SetFloat64, MASK_ME_fmi3SetInt32, MASK_ME_fmi3SetBoolean,
                                   MASK_ME_fmi3SetString};

static fmi3Status get_values(fmi3Instance c, int kind, const fmi3ValueReference vr[], size_t n, void *out,
                             size_t n_values)
{
    CHECK_INSTANCE(c)
    const char *call = GET_CALLS[kind];
    if (check_counts(s, call, n, n_values, vr, out) != fmi3OK) return fmi3Error;
    CHECK_MASKS(GET_CS[kind], GET_ME[kind], call)
    if (check_request(s, call, kind, vr, n, 0) != fmi3OK) return fmi3Error;
    sa_preview(s);
    char buf[SA_MESSAGE_SIZE];
    if (tick_outputs(s, vr, n, buf, sizeof buf) != 0) return refuse(s, "%s: %s", call, buf);
    double dx[SA_N_STATES > 0 ? SA_N_STATES : 1], z[SA_N_EVENT_INDICATORS > 0 ? SA_N_EVENT_INDICATORS : 1];
    if (kind == SA_REAL && sa_computed_values(s, call, vr, n, dx, buf, sizeof buf) != 0) return refuse(s, "%s", buf);
    int z_done = 0;
    for (size_t i = 0; i < n; i++) {
        switch (vr_kind(vr[i])) {
        case VR_DERIVATIVE: ((fmi3Float64 *)out)[i] = dx[vr[i] - SA_NVARS]; continue;
        case VR_EVENT_INDICATOR:
            if (!z_done) model_event_indicators(s, z), z_done = 1;
            ((fmi3Float64 *)out)[i] = z[vr[i] - SA_FMI3_VR_EVENT_INDICATORS];
            continue;
        case VR_TIME: ((fmi3Float64 *)out)[i] = s->time; continue;
        default: break;
        }
        switch (kind) {
        case SA_REAL: ((fmi3Float64 *)out)[i] = s->real[vr[i]]; break;
        case SA_INTEGER: ((fmi3Int32 *)out)[i] = s->integer[vr[i]]; break;
        case SA_BOOLEAN: ((fmi3Boolean *)out)[i] = s->integer[vr[i]] ? fmi3True : fmi3False; break;
        default: ((fmi3String *)out)[i] = s->string[vr[i]]; break;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv)
{
    return get_values(c, SA_REAL, vr, n, v, nv);
}
fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Int32 v[], size_t nv)
{
    return get_values(c, SA_INTEGER, vr, n, v, nv);
}
fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Boolean v[], size_t nv)
{
    return get_values(c, SA_BOOLEAN, vr, n, v, nv);
}
fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3String v[], size_t nv)
{
    return get_values(c, SA_STRING, vr, n, v, nv);
}

static fmi3Status set_values(fmi3Instance c, int kind, const fmi3ValueReference vr[], size_t n, const void *in,
                             size_t n_values)
{
    CHECK_INSTANCE(c)
    const char *call = SET_CALLS[kind];
    if (check_counts(s, call, n, n_values, vr, in) != fmi3OK) return fmi3Error;
    if (kind == SA_STRING) {
        const fmi3String *v = in;
        for (size_t i = 0; i < n; i++)
            if (v[i] == NULL) return refuse(s, "fmi3SetString: value %zu (value reference %u) is NULL, not a string", i, (unsigned)vr[i]);
    }
    if (kind == SA_REAL) {
        /* FMI 3.0 floats may be NaN or infinite; the models check their inputs and parameters */
    }
    if (check_request(s, call, kind, vr, n, 1) != fmi3OK) return fmi3Error;
    CHECK_MASKS(SET_CS[kind], SET_ME[kind], call)
    for (size_t i = 0; i < n; i++) {
        switch (kind) {
        case SA_REAL: s->real[vr[i]] = ((const fmi3Float64 *)in)[i]; break;
        case SA_INTEGER: s->integer[vr[i]] = ((const fmi3Int32 *)in)[i]; break;
        case SA_BOOLEAN: s->integer[vr[i]] = ((const fmi3Boolean *)in)[i] ? 1 : 0; break;
        default: {
            char *copy = strdup(((const fmi3String *)in)[i]);
            if (copy == NULL) return refuse(s, "fmi3SetString: out of memory");
            free(s->string[vr[i]]);
            s->string[vr[i]] = copy;
        }
        }
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv)
{
    return set_values(c, SA_REAL, vr, n, v, nv);
}
fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 v[], size_t nv)
{
    return set_values(c, SA_INTEGER, vr, n, v, nv);
}
fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Boolean v[], size_t nv)
{
    return set_values(c, SA_BOOLEAN, vr, n, v, nv);
}
fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3String v[], size_t nv)
{
    return set_values(c, SA_STRING, vr, n, v, nv);
}

/* the types this FMU has no variable of: a value reference names what it is instead */
static fmi3Status other_type(fmi3Instance c, const char *call, const char *type, const fmi3ValueReference vr[],
                             size_t n)
{
    CHECK_INSTANCE(c)
    if (n == 0) return fmi3OK;
    if (vr == NULL) return refuse(s, "%s: NULL array for %zu values", call, n);
    int what = vr_kind(vr[0]);
    if (what == VR_NONE)
        return refuse(s, "%s: value reference %u does not exist (this FMU has 0..%d)", call, (unsigned)vr[0],
                      SA_FMI3_N_VRS - 1);
    return refuse(s, "%s: %s has no %s variables (Float64, Int32, Boolean and String only): value reference %u is %s, "
                     "a %s variable",
                  call, SA_MODEL_IDENTIFIER, type, (unsigned)vr[0], vr_name(vr[0]),
                  what == VR_CLOCK ? "Clock" : what != VR_CLASS ? "Float64" : TYPE_NAMES[SA_VARIABLES[vr[0]].kind]);
}

#define OTHER_GET(T, CT)                                                                                     \
    fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t n, CT v[], size_t nv)        \
    {                                                                                                        \
        (void)v, (void)nv;                                                                                   \
        return other_type(c, "fmi3Get" #T, #T, vr, n);                                                       \
    }                                                                                                        \
    fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const CT v[], size_t nv)  \
    {                                                                                                        \
        (void)v, (void)nv;                                                                                   \
        return other_type(c, "fmi3Set" #T, #T, vr, n);                                                       \
    }
OTHER_GET(Float32, fmi3Float32)
OTHER_GET(Int8, fmi3Int8)
OTHER_GET(UInt8, fmi3UInt8)
OTHER_GET(Int16, fmi3Int16)
OTHER_GET(UInt16, fmi3UInt16)
OTHER_GET(UInt32, fmi3UInt32)
OTHER_GET(Int64, fmi3Int64)
OTHER_GET(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, size_t sizes[], fmi3Binary v[],
                         size_t nv)
{
    (void)sizes, (void)v, (void)nv;
    return other_type(c, "fmi3GetBinary", "Binary", vr, n);
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const size_t sizes[],
                         const fmi3Binary v[], size_t nv)
{
    (void)sizes, (void)v, (void)nv;
    return other_type(c, "fmi3SetBinary", "Binary", vr, n);
}

/* ------------------------------------------------------------------ calls this FMU does not support */
static fmi3Status unsupported(fmi3Instance c, const char *call, const char *why)
{
    CHECK_INSTANCE(c)
    return refuse(s, "%s is not supported by %s (%s)", call, s->fmi.model_identifier, why);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n)
{
    (void)vr, (void)n;
    return unsupported(c, "fmi3GetNumberOfVariableDependencies", "the ModelStructure lists the dependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent, size_t e_dep[],
                                       fmi3ValueReference independents[], size_t e_ind[], fmi3DependencyKind kinds[],
                                       size_t n)
{
    (void)dependent, (void)e_dep, (void)independents, (void)e_ind, (void)kinds, (void)n;
    return unsupported(c, "fmi3GetVariableDependencies", "the ModelStructure lists the dependencies");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[], size_t ns,
                                    fmi3Float64 sens[], size_t nsens)
{
    (void)u, (void)nu, (void)k, (void)nk, (void)seed, (void)ns, (void)sens, (void)nsens;
    return unsupported(c, "fmi3GetAdjointDerivative", "providesAdjointDerivatives = false");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c)
{
    return unsupported(c, "fmi3EnterConfigurationMode", "it has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c)
{
    return unsupported(c, "fmi3ExitConfigurationMode", "it has no structural parameters");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c)
{
    return unsupported(c, "fmi3EvaluateDiscreteStates", "providesEvaluateDiscreteStates = false");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nv)
{
    (void)vr, (void)n, (void)orders, (void)values, (void)nv;
    return unsupported(c, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder = 0");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock, fmi3Float64 t)
{
    (void)clock, (void)t;
    return unsupported(c, "fmi3ActivateModelPartition", "no scheduled execution");
}

/* ------------------------------------------------------------------ clocks */
/* each value reference must be the clock; fmi3OK or a refusal */
static fmi3Status check_clocks(Instance *s, const char *call, const fmi3ValueReference vr[], size_t n,
                               const void *values)
{
    if (n > 0 && (vr == NULL || values == NULL)) return refuse(s, "%s: NULL array for %zu clocks", call, n);
    for (size_t i = 0; i < n; i++) {
#if SA_N_CLOCKS > 0
        if (vr[i] != SA_FMI3_VR_CLOCK)
            return refuse(s, "%s: value reference %u is not a clock (the clock of %s is %s, value reference %u)", call,
                          (unsigned)vr[i], SA_MODEL_IDENTIFIER, clock_name(), (unsigned)SA_FMI3_VR_CLOCK);
#else
        return refuse(s, "%s: value reference %u is not a clock (%s has no clocks)", call, (unsigned)vr[i],
                      SA_MODEL_IDENTIFIER);
#endif
    }
    return fmi3OK;
}

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Clock values[])
{
    CHECK_INSTANCE(c)
    if (check_clocks(s, "fmi3GetClock", vr, n, values) != fmi3OK) return fmi3Error;
    CHECK_STATE(fmi3GetClock)
    for (size_t i = 0; i < n; i++) values[i] = s->fmi.clock_active ? fmi3ClockActive : fmi3ClockInactive;
    return fmi3OK;
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Clock values[])
{
    CHECK_INSTANCE(c)
    const char *call = "fmi3SetClock";
    if (check_clocks(s, call, vr, n, values) != fmi3OK) return fmi3Error;
    CHECK_STATE(fmi3SetClock)
#if SA_N_CLOCKS > 0
    for (size_t i = 0; i < n; i++) {
        if (!values[i])
            return refuse(s, "%s: the clock %s cannot be deactivated (canBeDeactivated = false)", call, clock_name());
        /* a periodic clock ticks at t_k = t_start + k T: the sample due next */
        double next = sa_model_next_sample_time(s);
        char a[32], b[32], d[32];
        if (fabs(s->time - next) > SA_TIME_TOLERANCE * fmax(1.0, fabs(next)))
            return refuse(s,
                          "%s at t = %s s: the clock %s ticks next at t = %s s (every %s s from startTime); a "
                          "periodic clock is activated only at its ticks, once each",
                          call, sa_repr(a, s->time), clock_name(), sa_repr(b, next), sa_repr(d, SA_CLOCK_INTERVAL));
        s->fmi.clock_active = 1;
    }
#endif
    return fmi3OK;
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    CHECK_INSTANCE(c)
    const char *call = "fmi3GetIntervalDecimal";
    if (check_clocks(s, call, vr, n, intervals) != fmi3OK) return fmi3Error;
    if (n > 0 && qualifiers == NULL) return refuse(s, "%s: NULL array for %zu qualifiers", call, n);
    CHECK_STATE(fmi3GetIntervalDecimal)
#if SA_N_CLOCKS > 0
    for (size_t i = 0; i < n; i++) {
        intervals[i] = SA_CLOCK_INTERVAL;
        qualifiers[i] = s->fmi.interval_reported ? fmi3IntervalUnchanged : fmi3IntervalChanged;
    }
    if (n > 0) s->fmi.interval_reported = 1;
#endif
    return fmi3OK;
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 shifts[])
{
    CHECK_INSTANCE(c)
    if (check_clocks(s, "fmi3GetShiftDecimal", vr, n, shifts) != fmi3OK) return fmi3Error;
    CHECK_STATE(fmi3GetShiftDecimal)
    for (size_t i = 0; i < n; i++) shifts[i] = 0.0; /* the first tick at startTime */
    return fmi3OK;
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr, (void)n, (void)counters, (void)resolutions, (void)qualifiers;
    return unsupported(c, "fmi3GetIntervalFraction", "supportsFraction = false");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)vr, (void)n, (void)counters, (void)resolutions;
    return unsupported(c, "fmi3GetShiftFraction", "supportsFraction = false");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 x[])
{
    (void)vr, (void)n, (void)x;
    return unsupported(c, "fmi3SetIntervalDecimal", "the clock's interval is constant");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 a[],
                                   const fmi3UInt64 b[])
{
    (void)vr, (void)n, (void)a, (void)b;
    return unsupported(c, "fmi3SetIntervalFraction", "the clock's interval is constant");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 x[])
{
    (void)vr, (void)n, (void)x;
    return unsupported(c, "fmi3SetShiftDecimal", "the clock's shift is constant");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 a[],
                                const fmi3UInt64 b[])
{
    (void)vr, (void)n, (void)a, (void)b;
    return unsupported(c, "fmi3SetShiftFraction", "the clock's shift is constant");
}

/* ------------------------------------------------------------------ event mode (both interfaces) */
#if SA_N_STATES > 0
/* the end of the simulation when a joint left its range: logged, terminated */
static fmi3Status check_event(Instance *s, const char *call, fmi3Boolean *terminate)
{
    char err[SA_MESSAGE_SIZE];
    if (sa_event(s, call, err, sizeof err) == 0) return fmi3OK;
    if (terminate != NULL) *terminate = fmi3True;
    return refuse(s, "%s", err);
}
#endif

fmi3Status fmi3EnterEventMode(fmi3Instance c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3EnterEventMode)
    if (!s->model_exchange && !s->fmi.event_mode_used)
        return refuse(s, "fmi3EnterEventMode: this co-simulation instance was created with eventModeUsed = false");
    s->state = ST_EVENT_MODE;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *need_update, fmi3Boolean *terminate,
                                    fmi3Boolean *nominals_changed, fmi3Boolean *values_changed,
                                    fmi3Boolean *next_defined, fmi3Float64 *next_time)
{
    CHECK_INSTANCE(c)
    const char *call = "fmi3UpdateDiscreteStates";
    CHECK_STATE(fmi3UpdateDiscreteStates)
    if (need_update == NULL || terminate == NULL || nominals_changed == NULL || values_changed == NULL ||
        next_defined == NULL || next_time == NULL)
        return refuse(s, "%s: NULL pointer among the six return arguments", call);
    *need_update = *terminate = *nominals_changed = *values_changed = *next_defined = fmi3False;
    *next_time = 0.0;
#if SA_N_STATES > 0
    if (s->model_exchange) return check_event(s, call, terminate);
#endif
#if SA_N_CLOCKS > 0
    if (s->fmi.clock_active) {
        /* the tick: one sample on the inputs as they are now, the state moved on */
        char buf[SA_MESSAGE_SIZE];
        s->fmi.clock_active = 0;
        if (sa_model_sample(s, 1, buf, sizeof buf) != 0) {
            snprintf(s->failure, sizeof s->failure, "the sample at t = %.9g s failed: %.4000s", s->time, buf);
            s->has_failure = 1;
            *terminate = fmi3True;
            return refuse(s, "%s: %s", call, s->failure);
        }
        s->step_count += 1;
    }
#endif
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3EnterStepMode)
    if (s->fmi.clock_active)
        return refuse(s, "fmi3EnterStepMode: the clock %s is active: fmi3UpdateDiscreteStates ends its tick first",
                      clock_name());
    s->state = ST_STEP_MODE;
    return fmi3OK;
}

/* ------------------------------------------------------------------ co-simulation: stepping */
/* what a model step may change, restored when it fails (fmi3Discard: the instance as before the call) */
typedef struct {
    double real[SA_NVARS];
    int integer[SA_NVARS];
    double extra[SA_EXTRA_MAX];
} StepBackup;

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_prior, fmi3Boolean *event_needed,
                      fmi3Boolean *terminate, fmi3Boolean *early_return, fmi3Float64 *last_time)
{
    (void)no_prior;
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3DoStep)
    char buf[SA_MESSAGE_SIZE], a[32], b[32];
    if (event_needed == NULL || terminate == NULL || early_return == NULL || last_time == NULL)
        return refuse(s, "fmi3DoStep: NULL pointer among the four return arguments");
    if (sa_check_step(s, "fmi3DoStep", "fmi3SetFMUState", t, h, buf, sizeof buf) != 0) return refuse(s, "%s", buf);
    if (s->fmi.stop_defined && t + h > s->fmi.stop_time + SA_TIME_TOLERANCE * fmax(1.0, fabs(s->fmi.stop_time)))
        return refuse(s, "fmi3DoStep at t = %s s: the step ends past stopTime = %s s (fmi3EnterInitializationMode)",
                      sa_repr(a, t), sa_repr(b, s->fmi.stop_time));
    *event_needed = *terminate = *early_return = fmi3False;
    *last_time = t;
#if SA_N_CLOCKS > 0
    if (s->fmi.event_mode_used) {
        /* the samples are the clock's ticks: a step moves time on to the next tick at most */
        double next = sa_model_next_sample_time(s);
        if (t + h > next + SA_TIME_TOLERANCE * fmax(1.0, fabs(next))) {
            char d[32];
            return refuse(s,
                          "fmi3DoStep at t = %s s: the step to t = %s s passes the tick of the clock %s at t = %s s: "
                          "with event mode the host stops at each tick, activates the clock (fmi3SetClock) and "
                          "calls fmi3UpdateDiscreteStates",
                          sa_repr(a, t), sa_repr(b, t + h), clock_name(), sa_repr(d, next));
        }
        s->step_count += 1;
        s->time = t + h;
        *last_time = t + h;
        return fmi3OK;
    }
#endif
    if (sa_check_model_step(s, "fmi3DoStep", t, h, buf, sizeof buf) != 0) return refuse(s, "%s", buf);
    StepBackup *before = malloc(sizeof *before);
    if (before == NULL) return refuse(s, "fmi3DoStep: out of memory");
    memcpy(before->real, s->real, sizeof before->real);
    memcpy(before->integer, s->integer, sizeof before->integer);
    memcpy(before->extra, s->extra, sizeof before->extra);
    if (sa_model_step(s, t, h, buf, sizeof buf) != 0) {
        memcpy(s->real, before->real, sizeof before->real);
        memcpy(s->integer, before->integer, sizeof before->integer);
        memcpy(s->extra, before->extra, sizeof before->extra);
        free(before);
        char line[SA_MESSAGE_SIZE + 128];
        snprintf(line, sizeof line, "doStep(%.9g s, %.9g s) failed: %s (the step is discarded: the FMU is at t = %.9g s as before it)", t, h, buf, t);
        host_log(s, fmi3Discard, line);
        return fmi3Discard;
    }
    free(before);
    s->step_count += 1;
    s->time = t + h;
    *last_time = t + h;
    return fmi3OK;
}

/* ------------------------------------------------------------------ Model Exchange (models with states) */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3EnterContinuousTimeMode)
    s->state = ST_CONTINUOUS_TIME_MODE;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean no_set_state_prior, fmi3Boolean *enter_event,
                                       fmi3Boolean *terminate)
{
    (void)no_set_state_prior;
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3CompletedIntegratorStep)
    if (enter_event == NULL || terminate == NULL)
        return refuse(s, "fmi3CompletedIntegratorStep: NULL enterEventMode or terminateSimulation pointer");
    *enter_event = fmi3False;
    *terminate = fmi3False;
    s->step_count += 1;
#if SA_N_STATES > 0
    return check_event(s, "fmi3CompletedIntegratorStep", terminate);
#else
    return fmi3OK;
#endif
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3SetTime)
    SHARED(sa_set_time(s, "fmi3SetTime", time, err, sizeof err))
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3SetContinuousStates)
#if SA_N_STATES > 0
    SHARED(sa_set_continuous_states(s, "fmi3SetContinuousStates", x, nx, err, sizeof err))
#else
    (void)x, (void)nx;
    return fmi3OK;
#endif
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3GetContinuousStates)
#if SA_N_STATES > 0
    SHARED(sa_get_continuous_states(s, "fmi3GetContinuousStates", x, nx, err, sizeof err))
#else
    (void)x, (void)nx;
    return fmi3OK;
#endif
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3GetContinuousStateDerivatives)
#if SA_N_STATES > 0
    SHARED(sa_get_derivatives(s, "fmi3GetContinuousStateDerivatives", dx, nx, err, sizeof err))
#else
    (void)dx, (void)nx;
    return fmi3OK;
#endif
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t nz)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3GetEventIndicators)
#if SA_N_STATES > 0
    SHARED(sa_get_event_indicators(s, "fmi3GetEventIndicators", z, nz, err, sizeof err))
#else
    (void)z, (void)nz;
    return fmi3OK;
#endif
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[], size_t nx)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3GetNominalsOfContinuousStates)
#if SA_N_STATES > 0
    SHARED(sa_get_nominals(s, "fmi3GetNominalsOfContinuousStates", nominals, nx, err, sizeof err))
#else
    (void)nominals, (void)nx;
    return fmi3OK;
#endif
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3GetNumberOfEventIndicators)
    if (n == NULL) return refuse(s, "fmi3GetNumberOfEventIndicators: NULL pointer");
    *n = SA_N_EVENT_INDICATORS;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3GetNumberOfContinuousStates)
    if (n == NULL) return refuse(s, "fmi3GetNumberOfContinuousStates: NULL pointer");
    *n = SA_N_STATES;
    return fmi3OK;
}

/* ------------------------------------------------------------------ FMU states (instance.c) */
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3GetFMUState)
    SHARED(sa_get_fmu_state(s, "fmi3GetFMUState", state, err, sizeof err))
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi3SetFMUState)
    char err[SA_MESSAGE_SIZE];
    if (sa_set_fmu_state(s, "fmi3SetFMUState", state, err, sizeof err) != 0) return refuse(s, "%s", err);
    s->fmi.clock_active = 0; /* a clock's activation belongs to the event mode it was set in */
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state)
{
    (void)c;
    sa_state_free(state);
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t *size)
{
    CHECK_INSTANCE(c)
    SHARED(sa_serialized_fmu_state_size("fmi3SerializedFMUStateSize", state, size, err, sizeof err))
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte out[], size_t size)
{
    CHECK_INSTANCE(c)
    SHARED(sa_serialize_fmu_state("fmi3SerializeFMUState", state, out, size, err, sizeof err))
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte in[], size_t size, fmi3FMUState *state)
{
    CHECK_INSTANCE(c)
    SHARED(sa_deserialize_fmu_state("fmi3DeserializeFMUState", in, size, state, err, sizeof err))
}

/* ------------------------------------------------------------------ directional derivatives */
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t n_unknowns,
                                        const fmi3ValueReference knowns[], size_t n_knowns, const fmi3Float64 seed[],
                                        size_t n_seed, fmi3Float64 sensitivity[], size_t n_sensitivity)
{
#if SA_N_STATES > 0
    CHECK_INSTANCE(c)
    const char *call = "fmi3GetDirectionalDerivative";
    if (n_seed != n_knowns || n_sensitivity != n_unknowns)
        return refuse(s, "%s: nSeed = %zu and nSensitivity = %zu must equal nKnowns = %zu and nUnknowns = %zu (the "
                         "variables are scalars)",
                      call, n_seed, n_sensitivity, n_knowns, n_unknowns);
    if (n_unknowns > 0 && (unknowns == NULL || sensitivity == NULL))
        return refuse(s, "%s: NULL array for %zu unknowns (unknowns, sensitivity)", call, n_unknowns);
    if (n_knowns > 0 && (knowns == NULL || seed == NULL))
        return refuse(s, "%s: NULL array for %zu knowns (knowns, seed)", call, n_knowns);
    CHECK_STATE(fmi3GetDirectionalDerivative)
    SHARED(sa_directional_derivative(s, call, knowns, n_knowns, seed, unknowns, n_unknowns, sensitivity, err,
                                     sizeof err))
#else
    (void)unknowns, (void)n_unknowns, (void)knowns, (void)n_knowns, (void)seed, (void)n_seed, (void)sensitivity,
        (void)n_sensitivity;
    return unsupported(c, "fmi3GetDirectionalDerivative", "providesDirectionalDerivatives = false");
#endif
}
