/*
 * fmi2_common.c: the part of the FMI 2.0 co-simulation interface that both softarm layers share (see
 * fmi2_common.h): the host logger, the call-state refusal, fmi2GetTypesPlatform, fmi2GetVersion,
 * fmi2SetDebugLogging, the status getters (fmi2GetStatus & co: doStep is synchronous) and the calls the
 * FMUs do not support (fmi2CancelStep, the input and output derivatives; fmi2GetDirectionalDerivative is
 * each layer's own: the native plant answers it). Compiled into each binary beside its layer.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_common.h"

#define LOG_SIZE 8192

const char *const FMI2_STATE_NAMES[FMI2_N_STATES] = {FMI2_STATE_NAME_LIST};

const char *fmi2_status_category(long status)
{
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

void fmi2_log(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, const char *category,
              const char *msg)
{
    if (cb == NULL || cb->logger == NULL) return;
    /* the message is passed as the format, as pythonfmu does; a '%' is doubled so that printf-style
       loggers print it and never read a missing argument */
    if (strchr(msg, '%') == NULL) {
        cb->logger(cb->componentEnvironment, name, status, category, msg);
        return;
    }
    size_t n = strlen(msg), k = 0;
    char *esc = malloc(2 * n + 1);
    if (esc == NULL) return;
    for (size_t i = 0; i < n; i++) {
        esc[k++] = msg[i];
        if (msg[i] == '%') esc[k++] = '%';
    }
    esc[k] = '\0';
    cb->logger(cb->componentEnvironment, name, status, category, esc);
    free(esc);
}

void fmi2_logf(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, size_t size, const char *fmt,
               ...)
{
    char buf[LOG_SIZE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, size < sizeof buf ? size : sizeof buf, fmt, ap);
    va_end(ap);
    fmi2_log(cb, name, status, fmi2_status_category(status), buf);
}

fmi2Status fmi2_refuse_state(const Fmi2Common *c, const char *call, int state, const char *failure, size_t size)
{
    if (state == ST_ERROR && failure != NULL)
        fmi2_logf(c->cb, c->instance_name, fmi2Error, size, "%s is not allowed in state '%s' (%s)", call,
                  FMI2_STATE_NAMES[state], failure);
    else
        fmi2_logf(c->cb, c->instance_name, fmi2Error, size, "%s is not allowed in state '%s'", call,
                  FMI2_STATE_NAMES[state]);
    return fmi2Error;
}

/* ------------------------------------------------------------------ FMI: general */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[])
{
    (void)n, (void)cats;
    if (c == NULL) return fmi2Error;
    ((Fmi2Common *)c)->logging_on = on;
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMI: status queries
   doStep is synchronous; after a discarded step the slave asks to terminate, at the end of its last
   successful step (what fmpy's simulate_fmu reads) */
static fmi2Status no_status(fmi2Component c, const char *call)
{
    const Fmi2Common *s = c;
    if (s) fmi2_logf(s->cb, s->instance_name, fmi2Discard, LOG_SIZE, "%s: no asynchronous step is running", call);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    const Fmi2Common *s = c;
    if (s == NULL || v == NULL) return fmi2Error;
    if (k != fmi2DoStepStatus) return no_status(c, "fmi2GetStatus");
    *v = s->last_step_status;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    const Fmi2Common *s = c;
    if (s == NULL || v == NULL) return fmi2Error;
    if (k != fmi2LastSuccessfulTime) return no_status(c, "fmi2GetRealStatus");
    *v = s->last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{
    (void)k, (void)v;
    return no_status(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    const Fmi2Common *s = c;
    if (s == NULL || v == NULL) return fmi2Error;
    if (k != fmi2Terminated) return no_status(c, "fmi2GetBooleanStatus");
    *v = s->last_step_status == fmi2Discard ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    (void)k, (void)v;
    return no_status(c, "fmi2GetStringStatus");
}

/* ------------------------------------------------------------------ FMI: not supported */
fmi2Status fmi2CancelStep(fmi2Component c)
{
    const Fmi2Common *s = c;
    if (s) fmi2_logf(s->cb, s->instance_name, fmi2Error, LOG_SIZE, "fmi2CancelStep: doStep is synchronous in this FMU");
    return fmi2Error;
}

fmi2Status fmi2_unsupported(fmi2Component c, const char *call)
{
    const Fmi2Common *s = c;
    if (s) fmi2_logf(s->cb, s->instance_name, fmi2Error, LOG_SIZE, "%s is not supported by %s", call, s->model_identifier);
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)n, (void)order, (void)value;
    return fmi2_unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)n, (void)order, (void)value;
    return fmi2_unsupported(c, "fmi2GetRealOutputDerivatives");
}
