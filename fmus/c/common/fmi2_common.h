/*
 * fmi2_common.h: what both FMI 2.0 layers of the softarm FMUs share (fmi2_common.c): the host logger, the
 * call-state check, the unsupported-call stubs and the status getters.
 *
 * The layers are python_host/fmi2_python_host.c (the pythonfmu FMUs' binary, which hosts Python) and
 * models/fmi2_functions.c (the C models' binary). Each one's instance struct starts with an Fmi2Common,
 * so that the calls defined here read it from any fmi2Component. The states in which each call is
 * allowed come from fmi2_call_states.h, generated at build time from fmus/slave_base.py CALL_STATES.
 */
#ifndef FMI2_COMMON_H
#define FMI2_COMMON_H

#include <stddef.h>

#include "fmi2Functions.h"
#include "fmi2_call_states.h"

/* the helpers below are internal to each binary: never exported, whatever the layer's visibility (a
 * Windows DLL exports only what is declared __declspec(dllexport): the FMI functions) */
#ifdef _WIN32
#define FMI2_INTERNAL
#else
#define FMI2_INTERNAL __attribute__((visibility("hidden")))
#endif

/* the first member of each layer's instance */
typedef struct {
    const fmi2CallbackFunctions *cb;
    char *instance_name;          /* owned by the layer */
    const char *model_identifier; /* for messages ("... is not supported by <model identifier>") */
    int logging_on;               /* fmi2Instantiate's loggingOn, or fmi2SetDebugLogging's */
    fmi2Status last_step_status;  /* of the last fmi2DoStep that ran: fmi2OK or fmi2Discard */
    double last_successful_time;  /* fmi2LastSuccessfulTime */
} Fmi2Common;

/* the state names of fmi2_call_states.h, indexed by ST_... */
extern FMI2_INTERNAL const char *const FMI2_STATE_NAMES[FMI2_N_STATES];

/* whether a call whose mask is `mask` (MASK_fmi2...) is allowed in state `state` (ST_...) */
#define FMI2_ALLOWS(mask, state) ((((unsigned)(mask)) >> (state)) & 1u)

/* the logStatus... category of a status */
FMI2_INTERNAL const char *fmi2_status_category(long status);

/* pass msg to the host's logger (if any); a '%' is doubled, as the message is passed as the format */
FMI2_INTERNAL void fmi2_log(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, const char *category,
                            const char *msg);

/* format a message of at most size - 1 bytes (size <= 8192) and log it with the status's category */
FMI2_INTERNAL void fmi2_logf(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, size_t size,
                             const char *fmt, ...) __attribute__((format(printf, 5, 6)));

/* a call its state forbids: "<call> is not allowed in state '<state>'", with " (<failure>)" in state
   'error' when failure is not NULL (as slave_base.SoftArmSlave._state_refusal says it), cut at size - 1
   bytes; logged with fmi2Error; returns fmi2Error */
FMI2_INTERNAL fmi2Status fmi2_refuse_state(const Fmi2Common *c, const char *call, int state, const char *failure,
                                           size_t size);

/* a call this FMU does not support: "<call> is not supported by <model identifier>", logged with fmi2Error;
   returns fmi2Error */
FMI2_INTERNAL fmi2Status fmi2_unsupported(fmi2Component c, const char *call);

#endif
