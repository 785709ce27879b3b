/*
 * pulse.c: TorquePulse in C, mirroring stimuli/pulse.py and fmus/pulse_fmu.py (same numbers and messages).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "model.h"

#define RV(name) (s->real[SA_VR_##name])

/* Pulse.__post_init__ */
static int make_pulse(double start, double duration, double amplitude, double period, Pulse *p, char *err,
                      size_t size)
{
    const char *names[4] = {"start", "duration", "amplitude", "period"};
    const double values[4] = {start, duration, amplitude, period};
    char r[32];
    for (int i = 0; i < 4; i++) {
        if (!isfinite(values[i])) {
            snprintf(err, size, "%s = %s is not allowed: it must be finite", names[i], sa_repr(r, values[i]));
            return -1;
        }
    }
    if (duration < 0.0) {
        snprintf(err, size, "duration = %s s is not allowed: it must be >= 0", sa_repr(r, duration));
        return -1;
    }
    if (period != 0.0 && !(period > duration)) {
        snprintf(err, size, "period = %s s is not allowed: it must be 0 (one pulse) or > duration", sa_repr(r, period));
        return -1;
    }
    *p = (Pulse){start, duration, amplitude, period};
    return 0;
}

/* Pulse.value */
static double pulse_value(const Pulse *p, double t)
{
    if (t < p->start) return 0.0;
    double since = t - p->start;
    if (p->period > 0.0) since -= p->period * floor(since / p->period);
    return since < p->duration ? p->amplitude : 0.0;
}

static int build(Instance *s, char *err, size_t size)
{
    if (make_pulse(RV(start), RV(duration), RV(amplitude1), RV(period), &s->cache.pulses[0], err, size) != 0)
        return -1;
    if (make_pulse(RV(start), RV(duration), RV(amplitude2), RV(period), &s->cache.pulses[1], err, size) != 0)
        return -1;
    s->cache_valid = 1;
    return 0;
}

static void publish(Instance *s, double t)
{
    RV(tau1) = pulse_value(&s->cache.pulses[0], t);
    RV(tau2) = pulse_value(&s->cache.pulses[1], t);
}

int sa_model_initialize(Instance *s, char *err, size_t size)
{
    if (build(s, err, size) != 0) return -1;
    publish(s, s->start_time);
    return 0;
}

void sa_model_initial_outputs(Instance *s) { (void)s; }

int sa_model_check_step(Instance *s, double t, double h, char *why, size_t size)
{
    (void)s, (void)t, (void)h, (void)why, (void)size;
    return 0;
}

int sa_model_step(Instance *s, double t, double h, char *err, size_t size)
{
    (void)err, (void)size;
    publish(s, t + h);
    return 0;
}

int sa_model_restore(Instance *s, char *err, size_t size)
{
    if (SA_PARAMETERS_BUILT(s))
        return build(s, err, size);
    return 0;
}

void sa_model_reset(Instance *s)
{
    memset(s->extra, 0, sizeof s->extra);
    s->cache_valid = 0;
}
