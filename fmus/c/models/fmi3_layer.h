/*
 * fmi3_layer.h: what model.h takes from the FMI 3.0 layer (fmi3_functions.c) when a native FMU is built
 * for FMI 3.0 (SA_FMI_VERSION = 3): the FMI 3.0 headers, the states and call masks generated from
 * fmus/fmi3_states.py (fmi3_call_states.h), the host record that starts each instance, and what instance.c
 * and the model files need to know of the states.
 */
#ifndef FMI3_LAYER_H
#define FMI3_LAYER_H

#include <stddef.h>

#include "fmi3Functions.h"
#include "fmi3_call_states.h"

/* the first member of the instance: the host's logger and what the layer keeps of the instantiation */
typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    char *instance_name;          /* owned by the layer */
    const char *model_identifier; /* for messages ("... is not supported by <model identifier>") */
    int logging_on;               /* the enabled log categories, one bit each (fmi3_functions.c) */
    int stop_defined;             /* fmi3EnterInitializationMode's stopTime, checked by fmi3DoStep */
    double stop_time;
    int event_mode_used;          /* co-simulation: the host handles event mode (and the clocks) */
    int clock_active;             /* the input clock was activated in this event mode (fmi3SetClock) */
    int interval_reported;        /* fmi3GetIntervalDecimal answered once (then: fmi3IntervalUnchanged) */
} SaHost;

/* the state names, indexed by ST_... (fmi3_functions.c) */
extern __attribute__((visibility("hidden"))) const char *const FMI3_STATE_NAMES[FMI3_N_STATES];

#define SA_N_FMI_STATES FMI3_N_STATES
#define SA_FMI_STATE_NAMES FMI3_STATE_NAMES
/* instantiated or initialization mode: the variables hold what the host set, no cache is built */
#define SA_BEFORE_INITIALIZATION(st) ((st) == ST_INSTANTIATED || (st) == ST_INITIALIZATION_MODE)
/* the states after fmi3ExitInitializationMode in which a restored FMU state rebuilds the cache (FMI 3.0
   has no error state: 'terminated' with a failure, after a failed initialization or a joint beyond its
   range, keeps the values for debugging only and builds no cache) */
#define SA_PARAMETERS_BUILT(s)                                                                              \
    ((s)->state == ST_EVENT_MODE || (s)->state == ST_STEP_MODE || (s)->state == ST_CONTINUOUS_TIME_MODE ||     \
     ((s)->state == ST_TERMINATED && !(s)->has_failure))
/* the states only a Model Exchange / only a co-simulation instance can be in (both have event mode) */
#define SA_ME_ONLY_STATE(st) ((st) == ST_CONTINUOUS_TIME_MODE)
#define SA_CS_ONLY_STATE(st) ((st) == ST_STEP_MODE)

#endif
