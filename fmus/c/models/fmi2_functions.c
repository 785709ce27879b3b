/*
 * fmi2_functions.c: the FMI 2.0 co-simulation layer over every C model (plant.c, controller.c, pulse.c):
 * the native softarm FMUs (model in C, no Python).
 *
 * It mirrors fmus/slave_base.py: the same state machine (the masks of fmi2_call_states.h, generated from
 * its CALL_STATES), the same argument checks and the same messages
 * (numbers formatted as Python formats them), FMU state get/set and a JSON serialization with the
 * Python FMUs' layout (one entry per variable, "__base__", "__extra__", "__model__"). Refused calls are
 * always logged with status fmi2Error; warnings and failed steps only when the host enabled logging
 * (as the Python FMUs' binary does). The model is one of plant.c, controller.c, pulse.c; the variable
 * table is softarm_variables.h, generated from the Python FMU class by `softarm build --native`. Logging,
 * the status getters and the unsupported calls are common/fmi2_common.c, shared with the Python FMUs'
 * binary.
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

/* ------------------------------------------------------------------ Python's number formatting */
char *sa_repr(char *buf, double x)
{
    if (isnan(x)) return strcpy(buf, "nan");
    if (isinf(x)) return strcpy(buf, x > 0 ? "inf" : "-inf");
    if (x == 0.0) return strcpy(buf, signbit(x) ? "-0.0" : "0.0");
    char e[40];
    int p;
    for (p = 1; p <= 17; p++) {
        snprintf(e, sizeof e, "%.*e", p - 1, x);
        if (strtod(e, NULL) == x) break;
    }
    /* e = [-]d.ddde[+-]XX: the digits and the decimal exponent */
    char digits[24];
    int nd = 0, neg = e[0] == '-';
    const char *c = e + neg;
    for (; *c && *c != 'e'; c++)
        if (isdigit((unsigned char)*c)) digits[nd++] = *c;
    while (nd > 1 && digits[nd - 1] == '0') nd--;
    digits[nd] = '\0';
    int exp10 = atoi(c + 1);
    int decpt = exp10 + 1;
    char *o = buf;
    if (neg) *o++ = '-';
    if (decpt <= -4 || decpt > 16) {
        *o++ = digits[0];
        if (nd > 1) {
            *o++ = '.';
            memcpy(o, digits + 1, (size_t)(nd - 1));
            o += nd - 1;
        }
        sprintf(o, "e%c%02d", exp10 < 0 ? '-' : '+', exp10 < 0 ? -exp10 : exp10);
    } else if (decpt <= 0) {
        *o++ = '0', *o++ = '.';
        for (int i = 0; i < -decpt; i++) *o++ = '0';
        memcpy(o, digits, (size_t)nd);
        o[nd] = '\0';
    } else if (decpt >= nd) {
        memcpy(o, digits, (size_t)nd);
        o += nd;
        for (int i = nd; i < decpt; i++) *o++ = '0';
        strcpy(o, ".0");
    } else {
        memcpy(o, digits, (size_t)decpt);
        o += decpt;
        *o++ = '.';
        memcpy(o, digits + decpt, (size_t)(nd - decpt));
        o[nd - decpt] = '\0';
    }
    return buf;
}

char *sa_tuple(char *buf, size_t size, const double *x, int n)
{
    size_t used = 0;
    char r[32];
    used += (size_t)snprintf(buf, size, "(");
    for (int i = 0; i < n && used < size; i++)
        used += (size_t)snprintf(buf + used, size - used, "%s%s", i ? ", " : "", sa_repr(r, x[i]));
    if (used < size) snprintf(buf + used, size - used, ")");
    return buf;
}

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

#define CHECK_INSTANCE(c)                                                                                    \
    Instance *s = (Instance *)(c);                                                                           \
    if (s == NULL) return fmi2Error;

/* the check of a call of CALL_STATES: refused (logged, fmi2Error) unless the state allows it. It is the
   first check of a call, but for a get after the NULL-array check (as the Python FMUs' binary) and for a
   set after the checks of the values and of each variable (slave_base.SoftArmSlave._set: the variable's
   message says when it can be set) */
#define CHECK_MASK(mask, call)                                                                               \
    if (!FMI2_ALLOWS(mask, s->state))                                                                        \
        return fmi2_refuse_state(&s->fmi, call, s->state, s->has_failure ? s->failure : NULL, SA_MESSAGE_SIZE);
#define CHECK_STATE(call) CHECK_MASK(MASK_##call, #call)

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
    if (type != fmi2CoSimulation) {
        refuse(&probe, "fmi2Instantiate: %s is a co-simulation FMU (fmuType %d requested)", SA_MODEL_NAME, (int)type);
        return NULL;
    }
    if (guid == NULL || strcmp(guid, SA_GUID) != 0) {
        refuse(&probe, "fmi2Instantiate: GUID '%s' does not match this FMU's modelDescription.xml (%s has GUID '%s')",
               guid ? guid : "(null)", SA_MODEL_NAME, SA_GUID);
        return NULL;
    }
    Instance *s = calloc(1, sizeof *s);
    if (s == NULL) return NULL;
    s->fmi.instance_name = strdup(name ? name : "");
    s->fmi.cb = cb;
    s->fmi.model_identifier = SA_MODEL_IDENTIFIER;
    s->fmi.logging_on = logging_on;
    s->state = ST_INSTANTIATED;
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

void fmi2FreeInstance(fmi2Component c) { free_instance((Instance *)c); }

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
    s->state = ST_STEP_COMPLETE;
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
    return s->state == ST_STEP_COMPLETE || s->state == ST_STEP_FAILED || s->state == ST_TERMINATED;
}

/* SoftArmSlave._check_request: 0, or a refusal logged (fmi2Error) */
static fmi2Status check_request(const Instance *s, const char *call, int kind, const fmi2ValueReference vr[],
                                size_t n, int setting)
{
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= SA_NVARS)
            return refuse(s, "%s: value reference %u does not exist (this FMU has 0..%d)", call, (unsigned)vr[i],
                          SA_NVARS - 1);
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
        int allowed = v->variability == SA_FIXED
                          ? (s->state == ST_INSTANTIATED || s->state == ST_INITIALIZATION_MODE)
                          : (s->state == ST_INSTANTIATED || s->state == ST_INITIALIZATION_MODE ||
                             s->state == ST_STEP_COMPLETE);
        if (!allowed) {
            const char *when = v->variability == SA_FIXED
                                   ? "only before fmi2ExitInitializationMode"
                                   : "in states 'instantiated', 'initialization mode', 'step complete'";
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
    for (size_t i = 0; i < n; i++) {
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

/* fmi2CancelStep, the status queries (fmi2GetStatus & co) and the unsupported calls: fmi2_common.c */

/* ------------------------------------------------------------------ JSON (the serialized FMU state) */
enum { J_NULL, J_BOOL, J_NUMBER, J_STRING, J_ARRAY, J_OBJECT };
typedef struct JValue {
    int type;
    double number;
    int integral; /* a number written without fraction or exponent (a Python int) */
    int boolean;
    char *string;
    struct JValue *items; /* array items or object values */
    char **keys;
    int n;
} JValue;

static void json_free(JValue *v)
{
    if (v == NULL) return;
    free(v->string);
    for (int i = 0; i < v->n; i++) {
        json_free(&v->items[i]);
        if (v->keys) free(v->keys[i]);
    }
    free(v->items);
    free(v->keys);
    memset(v, 0, sizeof *v);
}

typedef struct {
    const char *p, *end, *start;
    char error[160];
} JParser;

static int json_value(JParser *jp, JValue *out, int depth);

static void skip_ws(JParser *jp)
{
    while (jp->p < jp->end && (*jp->p == ' ' || *jp->p == '\t' || *jp->p == '\n' || *jp->p == '\r')) jp->p++;
}

static int json_error(JParser *jp, const char *what)
{
    if (!jp->error[0]) snprintf(jp->error, sizeof jp->error, "%s at byte %ld", what, (long)(jp->p - jp->start));
    return -1;
}

static int literal(JParser *jp, const char *word)
{
    size_t n = strlen(word);
    if ((size_t)(jp->end - jp->p) >= n && memcmp(jp->p, word, n) == 0) {
        jp->p += n;
        return 1;
    }
    return 0;
}

static int json_string(JParser *jp, char **out)
{
    jp->p++; /* the opening quote */
    size_t cap = 16, len = 0;
    char *buf = malloc(cap);
    if (buf == NULL) return json_error(jp, "out of memory");
    while (jp->p < jp->end && *jp->p != '"') {
        unsigned char ch = (unsigned char)*jp->p++;
        if (ch < 0x20) {
            free(buf);
            return json_error(jp, "invalid control character in a string");
        }
        if (ch == '\\') {
            if (jp->p >= jp->end) break;
            char esc = *jp->p++;
            switch (esc) {
            case 'n': ch = '\n'; break;
            case 't': ch = '\t'; break;
            case 'r': ch = '\r'; break;
            case 'b': ch = '\b'; break;
            case 'f': ch = '\f'; break;
            case 'u': {
                if (jp->end - jp->p < 4) {
                    free(buf);
                    return json_error(jp, "invalid \\u escape");
                }
                char hex[5] = {jp->p[0], jp->p[1], jp->p[2], jp->p[3], 0};
                jp->p += 4;
                long code = strtol(hex, NULL, 16);
                ch = code < 0x80 ? (unsigned char)code : '?';
                break;
            }
            default: ch = (unsigned char)esc; break;
            }
        }
        if (len + 2 > cap) {
            char *grown = realloc(buf, cap *= 2);
            if (grown == NULL) {
                free(buf);
                return json_error(jp, "out of memory");
            }
            buf = grown;
        }
        buf[len++] = (char)ch;
    }
    if (jp->p >= jp->end) {
        free(buf);
        return json_error(jp, "unterminated string");
    }
    jp->p++;
    buf[len] = '\0';
    *out = buf;
    return 0;
}

static int json_items(JParser *jp, JValue *out, int object, int depth)
{
    jp->p++;
    out->type = object ? J_OBJECT : J_ARRAY;
    int cap = 0;
    skip_ws(jp);
    if (jp->p < jp->end && *jp->p == (object ? '}' : ']')) {
        jp->p++;
        return 0;
    }
    for (;;) {
        if (out->n == cap) {
            cap = cap ? 2 * cap : 8;
            JValue *items = realloc(out->items, (size_t)cap * sizeof *items);
            if (items == NULL) return json_error(jp, "out of memory");
            out->items = items;
            if (object) {
                char **keys = realloc(out->keys, (size_t)cap * sizeof *keys);
                if (keys == NULL) return json_error(jp, "out of memory");
                out->keys = keys;
            }
        }
        memset(&out->items[out->n], 0, sizeof out->items[0]);
        if (object) {
            out->keys[out->n] = NULL;
            skip_ws(jp);
            if (jp->p >= jp->end || *jp->p != '"') return json_error(jp, "expected a property name");
            if (json_string(jp, &out->keys[out->n]) != 0) return -1;
            skip_ws(jp);
            if (jp->p >= jp->end || *jp->p != ':') {
                out->n++;
                return json_error(jp, "expected ':'");
            }
            jp->p++;
        }
        int rc = json_value(jp, &out->items[out->n], depth + 1);
        out->n++;
        if (rc != 0) return -1;
        skip_ws(jp);
        if (jp->p < jp->end && *jp->p == ',') {
            jp->p++;
            continue;
        }
        if (jp->p < jp->end && *jp->p == (object ? '}' : ']')) {
            jp->p++;
            return 0;
        }
        return json_error(jp, object ? "expected ',' or '}'" : "expected ',' or ']'");
    }
}

static int json_value(JParser *jp, JValue *out, int depth)
{
    if (depth > 32) return json_error(jp, "nested too deeply");
    skip_ws(jp);
    if (jp->p >= jp->end) return json_error(jp, "expecting a value");
    char ch = *jp->p;
    if (ch == '{' || ch == '[') return json_items(jp, out, ch == '{', depth);
    if (ch == '"') {
        out->type = J_STRING;
        return json_string(jp, &out->string);
    }
    if (literal(jp, "null")) return out->type = J_NULL, 0;
    if (literal(jp, "true")) return out->type = J_BOOL, out->boolean = 1, 0;
    if (literal(jp, "false")) return out->type = J_BOOL, out->boolean = 0, 0;
    out->type = J_NUMBER;
    if (literal(jp, "NaN")) return out->number = NAN, 0;
    if (literal(jp, "Infinity")) return out->number = INFINITY, 0;
    if (literal(jp, "-Infinity")) return out->number = -INFINITY, 0;
    const char *begin = jp->p;
    if (jp->p < jp->end && *jp->p == '-') jp->p++;
    int integral = 1;
    while (jp->p < jp->end && (isdigit((unsigned char)*jp->p) || strchr(".eE+-", *jp->p))) {
        if (!isdigit((unsigned char)*jp->p)) integral = 0;
        jp->p++;
    }
    if (jp->p == begin || (jp->p - begin == 1 && *begin == '-')) return json_error(jp, "expecting a value");
    char text[64];
    size_t n = (size_t)(jp->p - begin);
    if (n >= sizeof text) return json_error(jp, "number too long");
    memcpy(text, begin, n);
    text[n] = '\0';
    char *stop;
    out->number = strtod(text, &stop);
    if (*stop != '\0') return json_error(jp, "invalid number");
    out->integral = integral;
    return 0;
}

static const JValue *json_get(const JValue *object, const char *key)
{
    for (int i = 0; object->type == J_OBJECT && i < object->n; i++)
        if (strcmp(object->keys[i], key) == 0) return &object->items[i];
    return NULL;
}

/* a growing text buffer */
typedef struct {
    char *data;
    size_t len, cap;
    int failed;
} Text;

static void put(Text *t, const char *fmt, ...)
{
    if (t->failed) return;
    for (;;) {
        va_list ap;
        va_start(ap, fmt);
        int n = vsnprintf(t->data ? t->data + t->len : NULL, t->data ? t->cap - t->len : 0, fmt, ap);
        va_end(ap);
        if (n < 0) {
            t->failed = 1;
            return;
        }
        if (t->data && t->len + (size_t)n < t->cap) {
            t->len += (size_t)n;
            return;
        }
        size_t cap = t->cap ? t->cap : 4096;
        while (cap <= t->len + (size_t)n) cap *= 2;
        char *grown = realloc(t->data, cap);
        if (grown == NULL) {
            t->failed = 1;
            return;
        }
        t->data = grown, t->cap = cap;
    }
}

static void put_number(Text *t, double x)
{
    char r[32];
    if (isnan(x))
        put(t, "NaN");
    else if (isinf(x))
        put(t, x > 0 ? "Infinity" : "-Infinity");
    else
        put(t, "%s", sa_repr(r, x));
}

static void put_string(Text *t, const char *str)
{
    put(t, "\"");
    for (const unsigned char *c = (const unsigned char *)str; *c; c++) {
        if (*c == '"' || *c == '\\')
            put(t, "\\%c", *c);
        else if (*c < 0x20)
            put(t, "\\u%04x", *c);
        else
            put(t, "%c", *c);
    }
    put(t, "\"");
}

/* ------------------------------------------------------------------ FMU states */
#define STATE_MAGIC 0x53414e53u /* "SANS" */

typedef struct {
    uint32_t magic;
    char model[64];
    int nvars;
    uint32_t crc;
    int parsed;         /* 1: from fmi2DeSerializeFMUstate (tree), 0: a snapshot of an instance */
    Instance snapshot;  /* values, base record, extra; strings owned */
    JValue tree;
    char *serialized;   /* the JSON text, made on request */
    size_t serialized_len;
} SaState;

static void state_free_contents(SaState *st)
{
    if (!st->parsed)
        for (int vr = 0; vr < SA_NVARS; vr++) free(st->snapshot.string[vr]);
    json_free(&st->tree);
    free(st->serialized);
    st->serialized = NULL;
}

/* the variables, base record and extra of s copied into dest (strings duplicated); -1 out of memory */
static int copy_values(Instance *dest, const Instance *src)
{
    char *strings[SA_NVARS] = {0};
    for (int vr = 0; vr < SA_NVARS; vr++) {
        if (src->string[vr] != NULL && (strings[vr] = strdup(src->string[vr])) == NULL) {
            for (int k = 0; k < vr; k++) free(strings[k]);
            return -1;
        }
    }
    for (int vr = 0; vr < SA_NVARS; vr++) free(dest->string[vr]);
    memcpy(dest->real, src->real, sizeof dest->real);
    memcpy(dest->integer, src->integer, sizeof dest->integer);
    memcpy(dest->string, strings, sizeof dest->string);
    dest->start_time = src->start_time, dest->time = src->time, dest->step_count = src->step_count;
    dest->state = src->state;
    memcpy(dest->failure, src->failure, sizeof dest->failure);
    dest->has_failure = src->has_failure;
    memcpy(dest->extra, src->extra, sizeof dest->extra);
    dest->cache = src->cache;
    dest->cache_valid = src->cache_valid;
    return 0;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2GetFMUstate)
    if (state == NULL) return refuse(s, "fmi2GetFMUstate: the state pointer is NULL");
    SaState *st = *state;
    if (st != NULL && st->magic == STATE_MAGIC) { /* FMI: an earlier state may be overwritten */
        state_free_contents(st);
        st->parsed = 0;
        memset(&st->snapshot, 0, sizeof st->snapshot);
    } else {
        st = calloc(1, sizeof *st);
        if (st == NULL) return refuse(s, "fmi2GetFMUstate: out of memory");
    }
    st->magic = STATE_MAGIC;
    snprintf(st->model, sizeof st->model, "%s", SA_MODEL_NAME);
    st->nvars = SA_NVARS;
    st->crc = SA_MODEL_CRC;
    if (copy_values(&st->snapshot, s) != 0) {
        free(st);
        *state = NULL;
        return refuse(s, "fmi2GetFMUstate: out of memory");
    }
    *state = st;
    return fmi2OK;
}

/* a snapshot checked and built from a deserialized tree (SoftArmSlave._checked_state); fmi2OK or refused */
static fmi2Status snapshot_from_tree(Instance *s, const JValue *tree, Instance *dest)
{
    const char *call = "fmi2SetFMUstate";
    const JValue *tag = json_get(tree, "__model__");
    if (tree->type != J_OBJECT || tag == NULL)
        return refuse(s, "%s: the argument is not an FMU state of a softarm FMU", call);
    int same = tag->type == J_ARRAY && tag->n == 3 && tag->items[0].type == J_STRING &&
               strcmp(tag->items[0].string, SA_MODEL_NAME) == 0 && tag->items[1].type == J_NUMBER &&
               tag->items[1].number == SA_NVARS && tag->items[2].type == J_NUMBER &&
               tag->items[2].number == (double)SA_MODEL_CRC;
    if (!same) {
        const char *owner = tag->type == J_ARRAY && tag->n > 0 && tag->items[0].type == J_STRING
                                ? tag->items[0].string
                                : "another FMU";
        return refuse(s, "%s: the FMU state belongs to %s (a different variable list), not to this %s", call, owner,
                      SA_MODEL_NAME);
    }
    char missing[SA_MESSAGE_SIZE / 2] = "";
    int n_missing = 0;
    for (int vr = 0; vr < SA_NVARS + 2 && n_missing < 5; vr++) {
        const char *name = vr < SA_NVARS ? SA_VARIABLES[vr].name : (vr == SA_NVARS ? "__base__" : "__extra__");
        if (json_get(tree, name) == NULL) {
            size_t used = strlen(missing);
            snprintf(missing + used, sizeof missing - used, "%s%s", n_missing ? ", " : "", name);
            n_missing++;
        }
    }
    if (n_missing) return refuse(s, "%s: the FMU state is partial: %s missing", call, missing);
    const JValue *base = json_get(tree, "__base__");
    int state_index = -1;
    if (base->type == J_ARRAY && base->n == 5 && base->items[3].type == J_STRING)
        for (int k = 0; k < FMI2_N_STATES; k++)
            if (strcmp(base->items[3].string, FMI2_STATE_NAMES[k]) == 0) state_index = k;
    if (state_index < 0) return refuse(s, "%s: the FMU state's time and state record is malformed", call);
    for (int vr = 0; vr < SA_NVARS; vr++) {
        const SaVariable *v = &SA_VARIABLES[vr];
        const JValue *x = json_get(tree, v->name);
        int ok = (v->kind == SA_REAL && x->type == J_NUMBER) || (v->kind == SA_INTEGER && x->type == J_NUMBER && x->integral) ||
                 (v->kind == SA_BOOLEAN && x->type == J_BOOL) || (v->kind == SA_STRING && x->type == J_STRING);
        if (!ok) return refuse(s, "%s: the FMU state's %s is not a %s", call, v->name, TYPE_NAMES[v->kind]);
    }
    const JValue *extra = json_get(tree, "__extra__");
    int extra_ok = extra->type == J_ARRAY && extra->n == SA_N_EXTRA;
    for (int i = 0; extra_ok && i < extra->n; i++) extra_ok = extra->items[i].type == J_NUMBER;
    int base_ok = base->items[0].type == J_NUMBER && base->items[1].type == J_NUMBER &&
                  base->items[2].type == J_NUMBER && (base->items[4].type == J_NULL || base->items[4].type == J_STRING);
    if (!extra_ok || !base_ok)
        return refuse(s, "%s: the FMU state is malformed (%s)", call,
                      !extra_ok ? "its __extra__ is not the model's list of numbers" : "its __base__ entries have wrong types");
    for (int vr = 0; vr < SA_NVARS; vr++) {
        const JValue *x = json_get(tree, SA_VARIABLES[vr].name);
        switch (SA_VARIABLES[vr].kind) {
        case SA_REAL: dest->real[vr] = x->number; break;
        case SA_INTEGER: dest->integer[vr] = (int)x->number; break;
        case SA_BOOLEAN: dest->integer[vr] = x->boolean; break;
        default:
            dest->string[vr] = strdup(x->string);
            if (dest->string[vr] == NULL) return refuse(s, "%s: out of memory", call);
        }
    }
    dest->start_time = base->items[0].number;
    dest->time = base->items[1].number;
    dest->step_count = (long long)base->items[2].number;
    dest->state = state_index;
    dest->has_failure = base->items[4].type == J_STRING;
    snprintf(dest->failure, sizeof dest->failure, "%s", dest->has_failure ? base->items[4].string : "");
    for (int i = 0; i < SA_N_EXTRA; i++) dest->extra[i] = extra->items[i].number;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    CHECK_INSTANCE(c)
    CHECK_STATE(fmi2SetFMUstate)
    const char *call = "fmi2SetFMUstate";
    SaState *st = state;
    if (st == NULL || st->magic != STATE_MAGIC)
        return refuse(s, "%s: the argument is not an FMU state of a softarm FMU", call);
    Instance *incoming = calloc(1, sizeof *incoming);
    Instance *before = calloc(1, sizeof *before);
    fmi2Status status = fmi2OK;
    if (incoming == NULL || before == NULL) {
        status = refuse(s, "%s: out of memory", call);
        goto done;
    }
    if (st->parsed) {
        if ((status = snapshot_from_tree(s, &st->tree, incoming)) != fmi2OK) goto done;
    } else {
        if (strcmp(st->model, SA_MODEL_NAME) != 0 || st->nvars != SA_NVARS || st->crc != SA_MODEL_CRC) {
            status = refuse(s, "%s: the FMU state belongs to %s (a different variable list), not to this %s", call,
                            st->model, SA_MODEL_NAME);
            goto done;
        }
        if (copy_values(incoming, &st->snapshot) != 0) {
            status = refuse(s, "%s: out of memory", call);
            goto done;
        }
    }
    if (copy_values(before, s) != 0 || copy_values(s, incoming) != 0) {
        status = refuse(s, "%s: out of memory", call);
        goto done;
    }
    char why[SA_MESSAGE_SIZE];
    if (sa_model_restore(s, why, sizeof why) != 0) {
        copy_values(s, before); /* all or nothing */
        status = refuse(s, "%s: the FMU state is malformed (%s)", call, why);
    }
done:
    if (incoming) {
        for (int vr = 0; vr < SA_NVARS; vr++) free(incoming->string[vr]);
        free(incoming);
    }
    if (before) {
        for (int vr = 0; vr < SA_NVARS; vr++) free(before->string[vr]);
        free(before);
    }
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    (void)c;
    if (state == NULL || *state == NULL) return fmi2OK;
    SaState *st = *state;
    if (st->magic == STATE_MAGIC) {
        state_free_contents(st);
        st->magic = 0;
        free(st);
    }
    *state = NULL;
    return fmi2OK;
}

static int serialize(SaState *st)
{
    if (st->serialized != NULL) return 0;
    if (st->parsed) return -1; /* a parsed state keeps its text (set at deserialization) */
    const Instance *x = &st->snapshot;
    Text t = {0};
    put(&t, "{");
    for (int vr = 0; vr < SA_NVARS; vr++) {
        put_string(&t, SA_VARIABLES[vr].name);
        put(&t, ": ");
        switch (SA_VARIABLES[vr].kind) {
        case SA_REAL: put_number(&t, x->real[vr]); break;
        case SA_INTEGER: put(&t, "%d", x->integer[vr]); break;
        case SA_BOOLEAN: put(&t, x->integer[vr] ? "true" : "false"); break;
        default: put_string(&t, x->string[vr] ? x->string[vr] : ""); break;
        }
        put(&t, ", ");
    }
    put(&t, "\"__base__\": [");
    put_number(&t, x->start_time);
    put(&t, ", ");
    put_number(&t, x->time);
    put(&t, ", %lld, \"%s\", ", x->step_count, FMI2_STATE_NAMES[x->state]);
    if (x->has_failure)
        put_string(&t, x->failure);
    else
        put(&t, "null");
    put(&t, "], \"__extra__\": [");
    for (int i = 0; i < SA_N_EXTRA; i++) {
        if (i) put(&t, ", ");
        put_number(&t, x->extra[i]);
    }
    put(&t, "], \"__model__\": [");
    put_string(&t, st->model);
    put(&t, ", %d, %u]}", st->nvars, (unsigned)st->crc);
    if (t.failed) {
        free(t.data);
        return -1;
    }
    st->serialized = t.data;
    st->serialized_len = t.len;
    return 0;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    CHECK_INSTANCE(c)
    SaState *st = state;
    if (st == NULL || st->magic != STATE_MAGIC || size == NULL)
        return refuse(s, "fmi2SerializedFMUstateSize: the argument is not an FMU state of a softarm FMU");
    if (serialize(st) != 0) return refuse(s, "fmi2SerializedFMUstateSize: out of memory");
    *size = st->serialized_len;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte out[], size_t size)
{
    CHECK_INSTANCE(c)
    SaState *st = state;
    if (st == NULL || st->magic != STATE_MAGIC)
        return refuse(s, "fmi2SerializeFMUstate: the argument is not an FMU state of a softarm FMU");
    if (serialize(st) != 0) return refuse(s, "fmi2SerializeFMUstate: out of memory");
    if (st->serialized_len > size || (st->serialized_len > 0 && out == NULL))
        return refuse(s, "fmi2SerializeFMUstate: %zu bytes given, %zu needed", size, st->serialized_len);
    memcpy(out, st->serialized, st->serialized_len);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *state)
{
    CHECK_INSTANCE(c)
    const char *call = "fmi2DeSerializeFMUstate";
    if (state == NULL || (size > 0 && in == NULL)) return refuse(s, "%s: NULL argument", call);
    JParser jp = {in, in + size, in, ""};
    JValue tree = {0};
    /* the text must be UTF-8 JSON (as json.loads of bytes.decode('utf-8') requires) */
    for (size_t i = 0; i < size; i++) {
        if ((unsigned char)in[i] >= 0x80 && (unsigned char)in[i] < 0xC2) {
            return refuse(s, "%s: the %zu bytes are not a serialized softarm FMU state (not UTF-8: byte 0x%02x at %zu)",
                          call, size, (unsigned char)in[i], i);
        }
        if ((unsigned char)in[i] >= 0xF5)
            return refuse(s, "%s: the %zu bytes are not a serialized softarm FMU state (not UTF-8: byte 0x%02x at %zu)",
                          call, size, (unsigned char)in[i], i);
    }
    int rc = json_value(&jp, &tree, 0);
    if (rc == 0) {
        skip_ws(&jp);
        if (jp.p != jp.end) rc = json_error(&jp, "extra data");
    }
    if (rc != 0) {
        json_free(&tree);
        return refuse(s, "%s: the %zu bytes are not a serialized softarm FMU state (JSON: %s)", call, size, jp.error);
    }
    if (tree.type != J_OBJECT || json_get(&tree, "__model__") == NULL) {
        json_free(&tree);
        return refuse(s, "%s: the %zu bytes are not a serialized softarm FMU state", call, size);
    }
    SaState *st = calloc(1, sizeof *st);
    char *text = malloc(size + 1);
    if (st == NULL || text == NULL) {
        free(st);
        free(text);
        json_free(&tree);
        return refuse(s, "%s: out of memory", call);
    }
    memcpy(text, in, size);
    text[size] = '\0';
    st->magic = STATE_MAGIC;
    st->parsed = 1;
    st->tree = tree;
    st->serialized = text;
    st->serialized_len = size;
    *state = st;
    return fmi2OK;
}

/* ------------------------------------------------------------------ directional derivatives */
#if SA_N_STATES > 0
/* FMI 2.0 allows fmi2GetDirectionalDerivative in initialization mode and after it (co-simulation: step
   complete, step failed, step canceled, terminated, error; this FMU has no step canceled) */
static int directional_derivative_allowed(int state)
{
    return state == ST_INITIALIZATION_MODE || state == ST_STEP_COMPLETE || state == ST_STEP_FAILED ||
           state == ST_TERMINATED || state == ST_ERROR;
}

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
    if (!directional_derivative_allowed(s->state))
        return fmi2_refuse_state(&s->fmi, call, s->state, s->has_failure ? s->failure : NULL, SA_MESSAGE_SIZE);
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
