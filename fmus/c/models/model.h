/*
 * model.h: the instance of a native softarm FMU (model in C, no Python) and the hooks each model file
 * (plant.c, controller.c, pulse.c) implements for the FMI layer over them (fmi2_functions.c).
 *
 * The variable table comes from softarm_variables.h, which `softarm build --native` generates from the
 * Python FMU class (names, value references, types, causality, variability, start values) together
 * with the limits the Python code checks, so that the Python classes stay the one source of truth.
 */
#ifndef SOFTARM_NATIVE_H
#define SOFTARM_NATIVE_H

#include <stddef.h>

/* the FMI version's layer (SA_FMI_VERSION: 2 unless the build says 3): its headers, the states ST_... and
   call masks, the host record that starts the instance (SaHost), and what instance.c and the model files
   need to know of the states (below) */
#if defined(SA_FMI_VERSION) && SA_FMI_VERSION == 3
#include "fmi3_layer.h"
#else
#include "fmi2_common.h" /* fmi2Functions.h, the FMI states (ST_...) and the call masks */
typedef Fmi2Common SaHost;
#define SA_N_FMI_STATES FMI2_N_STATES
#define SA_FMI_STATE_NAMES FMI2_STATE_NAMES
/* instantiated or initialization mode: the variables hold what the host set, no cache is built */
#define SA_BEFORE_INITIALIZATION(st) ((st) == ST_INSTANTIATED || (st) == ST_INITIALIZATION_MODE)
/* the states after a successful exitInitializationMode in which a restored FMU state rebuilds the cache
   (a deserialized state has none: Model Exchange's states too) */
#define SA_PARAMETERS_BUILT(s)                                                                              \
    ((s)->state == ST_STEP_COMPLETE || (s)->state == ST_STEP_FAILED || (s)->state == ST_TERMINATED ||         \
     (s)->state == ST_EVENT_MODE || (s)->state == ST_CONTINUOUS_TIME_MODE)
/* the states only a Model Exchange / only a co-simulation instance can be in */
#define SA_ME_ONLY_STATE(st) ((st) == ST_EVENT_MODE || (st) == ST_CONTINUOUS_TIME_MODE)
#define SA_CS_ONLY_STATE(st) ((st) == ST_STEP_COMPLETE || (st) == ST_STEP_FAILED)
#endif

enum { SA_REAL = 0, SA_INTEGER = 1, SA_BOOLEAN = 2, SA_STRING = 3 };
enum { SA_PARAMETER = 0, SA_INPUT = 1, SA_OUTPUT = 2, SA_LOCAL = 3 };
enum { SA_FIXED = 0, SA_TUNABLE = 1, SA_CONTINUOUS = 2, SA_DISCRETE = 3, SA_CONSTANT = 4 };

typedef struct {
    const char *name;
    int kind;
    int causality;
    int variability;
    double real_start;
    int int_start; /* Integer and Boolean */
    const char *string_start;
} SaVariable;

#include "softarm_variables.h"

#define SA_MESSAGE_SIZE 4096
#define SA_EXTRA_MAX 64

/* ------------------------------------------------------------------ the models' cached parameters */
typedef struct {
    double K, lmax, lmin, R, q_off;
} MuscleParameters;

typedef struct {
    double m1, m2, l1, l2, I1, I2, g;
    MuscleParameters joint1, joint2;
    double P_max;
    double base[5]; /* base_tuple a1..a5 */
} ArmParameters;

typedef struct {
    double R, lmin, lmax, q_off;
} JointGeometry;

typedef struct {
    double offset, amplitude, frequency, phase;
} SinusoidReference;

typedef struct {
    double initial;
    int n;
    double t[SA_MAX_SWITCHES];
    double v[SA_MAX_SWITCHES];
} StiffnessSchedule;

enum { SRC_ESTIMATE = 0, SRC_MEASURED = 1, SRC_MEASURED_CORRECTED = 2 };
enum { DELAY_NONE = 0, DELAY_EULER = 1, DELAY_MODEL = 2 };
enum { REF_INTERNAL = 0, REF_INPUT = 1 };

typedef struct {
    JointGeometry joint1, joint2;
    double P_max;
    double k_hat_S[2], Lambda[2], K_d[2], K_s[2], Gamma[8], pihat0[8], S_init[2];
    double T, t_start;
    SinusoidReference q_ref1, q_ref2;
    StiffnessSchedule S_ref1, S_ref2;
    int stiffness_source, delay_compensation, geom_predict, nu_clamp, sd_feedforward, reference_source;
} ControllerParameters;

typedef struct {
    long long k;
    double pihat[8];
    double nu[2];
    double tau_prev[2];
    double p_prev[4];
    double p_prev2[4];
    double sd_prev[2];
    long long n_nu_clamped;
    long long n_saturated;
    int nu_initialised;
} ControllerState;

typedef struct {
    double start, duration, amplitude, period;
} Pulse;

typedef union {
    ArmParameters arm;
    ControllerParameters controller;
    Pulse pulses[2];
} ModelCache;

/* ------------------------------------------------------------------ the instance */
typedef struct Instance {
    SaHost fmi; /* first: what the layer's common code reads (logger, name, logging, status of the last step) */
    double real[SA_NVARS];
    int integer[SA_NVARS]; /* Integer and Boolean variables */
    char *string[SA_NVARS];
    double start_time, time;
    long long step_count;
    int state;
    int model_exchange; /* instantiated as fmi2ModelExchange (the host integrates the states) */
    char failure[SA_MESSAGE_SIZE];
    int has_failure;
    double extra[SA_EXTRA_MAX]; /* the model's own state, part of the FMU state (SA_N_EXTRA entries) */
    ModelCache cache;           /* rebuilt from the variables by sa_model_restore */
    int cache_valid;
} Instance;

/* ------------------------------------------------------------------ instance.c (any FMI version) */
/* Python's repr() of a float (shortest round trip, "1.0", "1e-05", "nan", "inf") into buf (>= 32) */
char *sa_repr(char *buf, double x);
/* "(a, b, ...)" of n floats with repr */
char *sa_tuple(char *buf, size_t size, const double *x, int n);

/* the live instances and FMU states of this binary (made and not freed yet): add (0, or -1 out of
   memory), remove (1 if it was live, else 0: nothing is read through the pointer), whether live */
enum { SA_LIVE_INSTANCE = 0, SA_LIVE_STATE = 1 };
int sa_live_add(const void *p, int kind);
int sa_live_remove(const void *p, int kind);
int sa_live(const void *p, int kind);
/* whether p is one of the last pointers of that kind this binary freed (recognised without reading it) */
int sa_freed(const void *p, int kind);

/* FMU states: each returns 0, or -1 with a message in err (without the call's name) */
int sa_is_state(const void *state);
/* a snapshot of s into *state (a new one, or the earlier one *state points to, overwritten) */
int sa_state_capture(const Instance *s, void **state, char *err, size_t size);
/* s set from a snapshot or a deserialized state, all or nothing (the model's cache rebuilt) */
int sa_state_restore(Instance *s, const void *state, char *err, size_t size);
/* 0, or -1 if *state is no live FMU state (freed already: nothing is touched); *state becomes NULL */
int sa_state_free(void **state);
/* the JSON text of a state (owned by the state) */
int sa_state_serialize(void *state, const char **text, size_t *length, char *err, size_t size);
/* a state parsed from its JSON text; checked against the instance when it is restored */
int sa_state_deserialize(const char *in, size_t size, void **state, char *err, size_t err_size);

/* ------------------------------------------------------------------ the calls' version-neutral part (instance.c)
 * What an FMI call does once the layer has checked the instance and the call's state and translated the
 * FMI types: the same for every FMI version. Each returns 0, or -1 with the whole message of the refusal
 * in err (the call's name first, as the layer passes it), which the layer logs its way. */
/* a new instance in state 'instantiated' (the start values set, the model reset, name copied), NULL out of
   memory; the layer sets the host's part (logger, logging) */
Instance *sa_instance_new(const char *name, int model_exchange);
/* the instance and what it owns (not the live-instance registry's entry: the layer's) */
void sa_instance_free(Instance *s);
/* the variables at their start values */
void sa_set_start_values(Instance *s);
/* reset: the start values, time 0, no steps, no failure, state 'instantiated' (the model's own state and the
   layer's part: the layer's) */
void sa_instance_reset(Instance *s);
/* the experiment's startTime (finite) and stopTime (>= startTime if defined) */
int sa_check_experiment(const char *call, double start, int stop_defined, double stop, char *err, size_t size);
/* exitInitializationMode: time back at the start, no steps, no failure, the model initialized; -1 with the
   failure in s->failure (the message of the refusal) */
int sa_initialize(Instance *s);
/* a failed initialization: s->failure says why (the message of the refusal); returns -1 */
int sa_initialization_failed(Instance *s, const char *why);

/* the checks of a get (setting 0) or a set of type kind of the class's variable vr (vr < SA_NVARS): its type
   (type_names: the layer's names of SA_REAL ...), and for a set its causality and (sa_settable) the state */
int sa_check_variable(const Instance *s, const char *call, unsigned vr, int kind, int setting,
                      const char *const type_names[4], char *err, size_t size);
/* hosts read outputs in instantiated and initialization mode: they follow the parameters and inputs */
void sa_preview(Instance *s);
/* a get's state derivatives (value reference SA_VR_DERIVATIVE(i)) into dx when it needs the model evaluated
   at the current point: a state derivative, or in Model Exchange an output (it follows the states and
   inputs the host set since the last evaluation) */
int sa_computed_values(Instance *s, const char *call, const unsigned vr[], size_t n, double dx[], char *err,
                       size_t size);

/* a communication step from t by h: its size, and its start at the instance's time (no rollback without
   set_state_call) */
int sa_check_step(const Instance *s, const char *call, const char *set_state_call, double t, double h, char *err,
                  size_t size);
/* the model's refusal of the step before any work (sa_model_check_step) */
int sa_check_model_step(Instance *s, const char *call, double t, double h, char *err, size_t size);

/* Model Exchange (SA_N_STATES > 0 but for the time) */
int sa_set_time(Instance *s, const char *call, double time, char *err, size_t size);
int sa_set_continuous_states(Instance *s, const char *call, const double x[], size_t nx, char *err, size_t size);
int sa_get_continuous_states(Instance *s, const char *call, double x[], size_t nx, char *err, size_t size);
int sa_get_derivatives(Instance *s, const char *call, double dx[], size_t nx, char *err, size_t size);
int sa_get_event_indicators(Instance *s, const char *call, double z[], size_t nz, char *err, size_t size);
int sa_get_nominals(const Instance *s, const char *call, double nominals[], size_t nx, char *err, size_t size);
/* in event mode or after an integrator step: 0, or -1 when the simulation must end (the model says why:
   the failure recorded in s, the message in err; the layer terminates the instance) */
int sa_event(Instance *s, const char *call, char *err, size_t size);
/* sa_model_directional_derivative, its refusal prefixed with the call */
int sa_directional_derivative(Instance *s, const char *call, const unsigned known[], size_t nk, const double dv_known[],
                              const unsigned unknown[], size_t nu, double dv_unknown[], char *err, size_t size);

/* the FMU state calls over sa_state_... */
int sa_get_fmu_state(const Instance *s, const char *call, void **state, char *err, size_t size);
int sa_set_fmu_state(Instance *s, const char *call, const void *state, char *err, size_t size);
int sa_serialized_fmu_state_size(const char *call, void *state, size_t *length, char *err, size_t size);
int sa_serialize_fmu_state(const char *call, void *state, void *out, size_t out_size, char *err, size_t size);
int sa_deserialize_fmu_state(const char *call, const void *in, size_t in_size, void **state, char *err, size_t size);

/* ------------------------------------------------------------------ of each FMI layer */
/* log a warning "t = <time> s: <message>" (when the host enabled logging, as the Python FMUs do) */
void sa_warn(Instance *s, const char *fmt, ...);
/* whether v (a parameter or an input) can be set in the instance's state; if not, when it can be, into when
   (the end of "... can be set <when>, not in state ...") */
int sa_settable(const Instance *s, const SaVariable *v, char *when, size_t size);

/* ------------------------------------------------------------------ hooks of each model file */
/* exitInitializationMode: validate, compute the outputs; 0, or -1 with a message in err */
int sa_model_initialize(Instance *s, char *err, size_t size);
/* outputs in instantiated / initialization mode from the current parameters and inputs (no error) */
void sa_model_initial_outputs(Instance *s);
/* why a step is refused before any work (1, message in why), else 0 */
int sa_model_check_step(Instance *s, double t, double h, char *why, size_t size);
/* one communication step; 0, or -1 with a message in err */
int sa_model_step(Instance *s, double t, double h, char *err, size_t size);
/* after the FMU state was set: rebuild the cache from the variables and extra; 0, or -1 with a message */
int sa_model_restore(Instance *s, char *err, size_t size);
/* fmi2Reset and fmi2Instantiate: the model's own state back to its initial value */
void sa_model_reset(Instance *s);

/* ------------------------------------------------------------------ hooks of a model with a sample clock
 * (the controller; the FMI 3.0 layer's input clock, SA_N_CLOCKS > 0 in softarm_variables.h). Its samples are
 * the ones sa_model_step runs: a clock tick is one sample. */
/* the time of the next sample, t_start + k T (k the samples taken so far); after initialization only */
double sa_model_next_sample_time(const Instance *s);
/* the sample period T (s); after initialization only */
double sa_model_sample_period(const Instance *s);
/* one sample on the current inputs: the outputs computed, and with advance the model's state moved on
   (as one of the samples of sa_model_step); 0, or -1 with a message in err */
int sa_model_sample(Instance *s, int advance, char *err, size_t size);

/* ------------------------------------------------------------------ hooks of a model with continuous states
 * (SA_N_STATES > 0: the plant). Its states are output variables (SA_STATE_VRS, in softarm_variables.h);
 * the derivative of state i has the value reference SA_NVARS + i (a variable "der(<state>)" that is no
 * part of the FMU state: it is computed from the states, the inputs and the parameters). */
#define SA_VR_DERIVATIVE(i) ((unsigned)(SA_NVARS + (i)))

/* Model Exchange: the derivatives of the states at the instance's states, time and inputs (the outputs
   are brought up to date as well); 0, or -1 with a message in err */
int sa_model_derivatives(Instance *s, double dx[], char *err, size_t size);
/* Model Exchange: the event indicators (SA_N_EVENT_INDICATORS of them) at the current states */
void sa_model_event_indicators(Instance *s, double z[]);
/* Model Exchange, after an integrator step or in event mode: the model samples the inputs its outputs
   keep until the next such call; why the simulation must end (1, message in why), else 0 */
int sa_model_event(Instance *s, char *why, size_t size);

/* The directional derivative (forward mode): the knowns known[0..nk) (value references of states, inputs
   or parameters) are seeded with dv_known; the derivative of each unknown[0..nu) (an output, or a state
   derivative SA_VR_DERIVATIVE(i)) goes into dv_unknown. Evaluated at the current point: in
   initialization mode the initial unknowns as functions of the parameters, the start values and the
   inputs; after it at the current states (Model Exchange) or communication point (co-simulation) and the
   current inputs. Exact (no finite differences); 0, or -1 with a message in err (a value reference that
   is no known or no unknown of the ModelStructure) */
int sa_model_directional_derivative(Instance *s, const unsigned known[], size_t nk, const double dv_known[],
                                    const unsigned unknown[], size_t nu, double dv_unknown[], char *err,
                                    size_t size);

#endif
