/*
 * plant_derivatives.c: the plant's exact partial derivatives (forward-mode automatic differentiation),
 * for fmi2GetDirectionalDerivative.
 *
 * Every quantity of plant.c becomes a dual number (value, derivative along the seeded direction) and
 * the plant's functions are written again over dual numbers, one for one with plant.c (pair_torque,
 * pair_stiffness, clip_pressure, joint_acceleration, derivative, gravity, holding_pressures,
 * solve_holding_pair, base_tuple), with the same order of floating-point operations. Compiled as plant.c
 * is (-ffp-contract=off), the value parts are plant.c's doubles bit for bit, and one forward pass with
 * the seeds on the knowns gives the derivative of every unknown: exact, up to the rounding of the
 * derivative's own operations (no finite differences).
 *
 * The derivative rules are written so that a derivative operation repeats the value operation when one
 * operand has derivative 0 and the other's derivative equals its value ((a, 0) * (b, b) = (ab, ab),
 * (a, a) / (b, 0) = (a/b, a/b)). Torques, stiffnesses and (at rest) accelerations are linear in the
 * pressures, the external torques and g: their derivative along the direction of those values is then
 * the model's value to the bit, which is how the tests check the value parts through the FMI.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "plant.h"

/* ------------------------------------------------------------------ dual numbers */
typedef struct {
    double v, d; /* value, derivative along the seeded direction */
} Dual;

static Dual dconst(double v) { return (Dual){v, 0.0}; }
static Dual dadd(Dual a, Dual b) { return (Dual){a.v + b.v, a.d + b.d}; }
static Dual dsub(Dual a, Dual b) { return (Dual){a.v - b.v, a.d - b.d}; }
static Dual dneg(Dual a) { return (Dual){-a.v, -a.d}; }
static Dual dmul(Dual a, Dual b) { return (Dual){a.v * b.v, a.d * b.v + a.v * b.d}; }
/* (a/b)' = (a' - (a/b) b') / b: the quotient's value is reused, as it is exact where b' = 0 */
static Dual ddiv(Dual a, Dual b)
{
    double q = a.v / b.v;
    return (Dual){q, (a.d - q * b.d) / b.v};
}
static Dual dcos(Dual a) { return (Dual){cos(a.v), -sin(a.v) * a.d}; }
static Dual dsin(Dual a) { return (Dual){sin(a.v), cos(a.v) * a.d}; }

/* ------------------------------------------------------------------ the parameters as dual numbers */
typedef struct {
    Dual K, lmax, lmin, R, q_off;
} DualMuscle;

typedef struct {
    Dual m1, m2, l1, l2, I1, I2, g;
    DualMuscle joint1, joint2;
    Dual P_max;
    Dual base[5]; /* a1..a5 */
} DualArm;

static DualMuscle dual_muscle(const MuscleParameters *m, const double seed[SA_NVARS], int vr_K, int vr_lmax,
                              int vr_lmin, int vr_R, int vr_q_off)
{
    return (DualMuscle){{m->K, seed[vr_K]},
                        {m->lmax, seed[vr_lmax]},
                        {m->lmin, seed[vr_lmin]},
                        {m->R, seed[vr_R]},
                        {m->q_off, seed[vr_q_off]}};
}

/* the validated parameters p with the seeds of their value references, and base_tuple as arm_from_values
   computes it (plant.c) */
static void dual_arm(const ArmParameters *p, const double seed[SA_NVARS], DualArm *a)
{
    a->m1 = (Dual){p->m1, seed[SA_VR_m1]}, a->m2 = (Dual){p->m2, seed[SA_VR_m2]};
    a->l1 = (Dual){p->l1, seed[SA_VR_l1]}, a->l2 = (Dual){p->l2, seed[SA_VR_l2]};
    a->I1 = (Dual){p->I1, seed[SA_VR_I1]}, a->I2 = (Dual){p->I2, seed[SA_VR_I2]};
    a->g = (Dual){p->g, seed[SA_VR_g]}, a->P_max = (Dual){p->P_max, seed[SA_VR_P_max]};
    a->joint1 = dual_muscle(&p->joint1, seed, SA_VR_K1, SA_VR_lmax1, SA_VR_lmin1, SA_VR_R1, SA_VR_q_off1);
    a->joint2 = dual_muscle(&p->joint2, seed, SA_VR_K2, SA_VR_lmax2, SA_VR_lmin2, SA_VR_R2, SA_VR_q_off2);
    Dual two = dconst(2.0);
    Dual lc1 = ddiv(a->l1, two), lc2 = ddiv(a->l2, two);
    a->base[0] = dadd(dadd(dadd(a->I1, dmul(a->m1, dmul(lc1, lc1))), a->I2),
                      dmul(a->m2, dadd(dmul(a->l1, a->l1), dmul(lc2, lc2))));
    a->base[1] = dadd(a->I2, dmul(a->m2, dmul(lc2, lc2)));
    a->base[2] = dmul(dmul(a->m2, a->l1), lc2);
    a->base[3] = dmul(dadd(dmul(a->m1, lc1), dmul(a->m2, a->l1)), a->g);
    a->base[4] = dmul(dmul(a->m2, lc2), a->g);
}

/* ------------------------------------------------------------------ plant/actuator.py */
static Dual muscle_k(const DualMuscle *m) { return dmul(m->K, m->R); }

static void muscle_lengths(Dual q, const DualMuscle *m, Dual *la, Dual *lb)
{
    Dual x = dsub(q, m->q_off);
    *la = dsub(m->lmax, dmul(m->R, x));
    *lb = dadd(m->lmin, dmul(m->R, x));
}

static Dual pair_torque(Dual q, Dual pa, Dual pb, const DualMuscle *m)
{
    Dual la, lb;
    muscle_lengths(q, m, &la, &lb);
    Dual lmin2 = dmul(m->lmin, m->lmin);
    return dmul(muscle_k(m), dsub(dmul(dsub(dmul(la, la), lmin2), pa), dmul(dsub(dmul(lb, lb), lmin2), pb)));
}

static Dual pair_stiffness(Dual q, Dual pa, Dual pb, const DualMuscle *m)
{
    Dual la, lb;
    muscle_lengths(q, m, &la, &lb);
    return dmul(dmul(dmul(dconst(2.0), muscle_k(m)), m->R), dadd(dmul(la, pa), dmul(lb, pb)));
}

/* clip_pressure: the branch plant.c takes, with its derivative. Below 0 the constant 0 (derivative 0),
   above P_max the parameter P_max (derivative: P_max's seed, the input's is 0), else the input itself
   (derivative 1 along the input). At either end of the range (value == 0 or value == P_max) plant.c
   returns the input, so the derivative taken there is the one-sided derivative from inside the range: 1
   along the input, 0 along P_max. */
static Dual clip_pressure(Dual value, Dual p_max)
{
    return value.v < 0.0 ? dconst(0.0) : (value.v > p_max.v ? p_max : value);
}

/* ------------------------------------------------------------------ plant/dynamics.py */
static void joint_acceleration(Dual q1, Dual q2, Dual v1, Dual v2, Dual tau1, Dual tau2, const DualArm *p,
                               Dual *acc1, Dual *acc2)
{
    Dual a1 = p->base[0], a2 = p->base[1], a3 = p->base[2], a4 = p->base[3], a5 = p->base[4];
    Dual c2 = dcos(q2), s2 = dsin(q2);
    Dual c12 = dcos(dadd(q1, q2));
    Dual b11 = dadd(a1, dmul(dmul(dconst(2.0), a3), c2));
    Dual b12 = dadd(a2, dmul(a3, c2));
    Dual h = dmul(dneg(a3), s2);
    Dual coriolis = dadd(dmul(dmul(h, v2), v1), dmul(dmul(h, dadd(v1, v2)), v2));
    Dual r1 = dsub(dsub(tau1, coriolis), dadd(dmul(a4, dcos(q1)), dmul(a5, c12)));
    Dual r2 = dsub(dadd(tau2, dmul(dmul(h, v1), v1)), dmul(a5, c12));
    Dual det = dsub(dmul(b11, a2), dmul(b12, b12));
    *acc1 = ddiv(dsub(dmul(a2, r1), dmul(b12, r2)), det);
    *acc2 = ddiv(dsub(dmul(b11, r2), dmul(b12, r1)), det);
}

/* gravity: G(q) = (a4 cos q1 + a5 cos(q1 + q2), a5 cos(q1 + q2)) */
static void gravity(const Dual q[2], const DualArm *p, Dual G[2])
{
    Dual a4 = p->base[3], a5 = p->base[4];
    Dual c12 = dcos(dadd(q[0], q[1]));
    G[0] = dadd(dmul(a4, dcos(q[0])), dmul(a5, c12));
    G[1] = dmul(a5, c12);
}

/* ------------------------------------------------------------------ plant/simulate.py */
static void derivative(const Dual x[4], const Dual P[4], const Dual tau_ext[2], const DualArm *p, Dual out[4])
{
    Dual tau1 = dadd(pair_torque(x[0], P[0], P[1], &p->joint1), tau_ext[0]);
    Dual tau2 = dadd(pair_torque(x[1], P[2], P[3], &p->joint2), tau_ext[1]);
    Dual acc1, acc2;
    joint_acceleration(x[0], x[1], x[2], x[3], tau1, tau2, p, &acc1, &acc2);
    out[0] = x[2], out[1] = x[3], out[2] = acc1, out[3] = acc2;
}

/* ------------------------------------------------------------------ plant/equilibrium.py */
static void muscle_phi(Dual q, const DualMuscle *m, Dual *phi_a, Dual *phi_b)
{
    Dual la, lb;
    muscle_lengths(q, m, &la, &lb);
    Dual lmin2 = dmul(m->lmin, m->lmin);
    *phi_a = dsub(dmul(la, la), lmin2);
    *phi_b = dsub(dmul(lb, lb), lmin2);
}

static void solve_holding_pair(Dual phi_a, Dual phi_b, Dual c_a, Dual c_b, Dual tau, Dual s, Dual x[2])
{
    Dual det = dadd(dmul(phi_a, c_b), dmul(phi_b, c_a));
    x[0] = ddiv(dadd(dmul(tau, c_b), dmul(phi_b, s)), det);
    x[1] = ddiv(dsub(dmul(phi_a, s), dmul(c_a, tau)), det);
}

/* holding_pressures at the angles q (not clipped) */
static void holding_pressures(const Dual q[2], const DualArm *p, Dual pressures[4])
{
    const double wanted[2] = {SA_HOLD_STIFFNESS_1, SA_HOLD_STIFFNESS_2};
    const DualMuscle *muscles[2] = {&p->joint1, &p->joint2};
    Dual torque[2];
    gravity(q, p, torque);
    for (int i = 0; i < 2; i++) {
        const DualMuscle *m = muscles[i];
        Dual phi_a, phi_b, l_a, l_b;
        muscle_phi(q[i], m, &phi_a, &phi_b);
        muscle_lengths(q[i], m, &l_a, &l_b);
        Dual k = muscle_k(m);
        Dual two_r = dmul(dconst(2.0), m->R);
        solve_holding_pair(phi_a, phi_b, dmul(two_r, l_a), dmul(two_r, l_b), ddiv(torque[i], k),
                           ddiv(dconst(wanted[i]), k), pressures + 2 * i);
    }
}

/* ------------------------------------------------------------------ knowns and unknowns */
static const unsigned PRESSURE_VRS[4] = {SA_VR_P1a, SA_VR_P1b, SA_VR_P2a, SA_VR_P2b};
static const unsigned TAU_EXT_VRS[2] = {SA_VR_tau_ext1, SA_VR_tau_ext2};
static const unsigned INITIAL_STATE_VRS[SA_N_STATES] = {SA_VR_q1_0, SA_VR_q2_0, SA_VR_q1dot_0, SA_VR_q2dot_0};
/* the unknowns: the outputs (the four states among them), then the state derivatives */
#define N_OUTPUTS 8
#define N_UNKNOWNS (N_OUTPUTS + SA_N_STATES)
static const unsigned UNKNOWN_VRS[N_UNKNOWNS] = {
    SA_VR_q1, SA_VR_q2, SA_VR_q1dot, SA_VR_q2dot, SA_VR_S1, SA_VR_S2, SA_VR_tau1, SA_VR_tau2,
    SA_VR_DERIVATIVE(0), SA_VR_DERIVATIVE(1), SA_VR_DERIVATIVE(2), SA_VR_DERIVATIVE(3)};

static int state_index(unsigned vr)
{
    for (int i = 0; i < SA_N_STATES; i++)
        if (SA_STATE_VRS[i] == vr) return i;
    return -1;
}

static int unknown_index(unsigned vr)
{
    for (int i = 0; i < N_UNKNOWNS; i++)
        if (UNKNOWN_VRS[i] == vr) return i;
    return -1;
}

/* the name of a variable or state derivative, or "no variable" */
static const char *name_of(unsigned vr, char *buf, size_t size)
{
    if (vr < SA_NVARS) return SA_VARIABLES[vr].name;
    if (vr < SA_NVARS + SA_N_STATES) {
        snprintf(buf, size, "der(%s)", SA_VARIABLES[SA_STATE_VRS[vr - SA_NVARS]].name);
        return buf;
    }
    return "no variable";
}

static int is_state(unsigned vr) { return vr < SA_NVARS && state_index(vr) >= 0; }
static int is_input(unsigned vr)
{
    return vr < SA_NVARS && SA_VARIABLES[vr].causality == SA_INPUT && SA_VARIABLES[vr].kind == SA_REAL;
}
static int is_parameter(unsigned vr)
{
    return vr < SA_NVARS && SA_VARIABLES[vr].causality == SA_PARAMETER && SA_VARIABLES[vr].kind == SA_REAL;
}
static int is_output(unsigned vr) { return vr < SA_NVARS && unknown_index(vr) >= 0; }
static int is_derivative(unsigned vr) { return vr >= SA_NVARS && unknown_index(vr) >= 0; }

/* appends the value references of variables and state derivatives with property `has` as ranges
   ("23..28"); returns the length used (at most size) */
static size_t put_ranges(char *buf, size_t size, size_t used, int (*has)(unsigned))
{
    int first = 1;
    for (unsigned vr = 0; vr < SA_NVARS + SA_N_STATES && used < size; vr++) {
        if (!has(vr) || (vr > 0 && has(vr - 1))) continue;
        unsigned last = vr;
        while (has(last + 1)) last++;
        used += (size_t)(last == vr ? snprintf(buf + used, size - used, "%s%u", first ? "" : ", ", vr)
                                    : snprintf(buf + used, size - used, "%s%u..%u", first ? "" : ", ", vr, last));
        first = 0;
    }
    return used < size ? used : size;
}

/* appends "<name>, <name> (<ranges>)" of the variables with property `has` */
static size_t put_names(char *buf, size_t size, size_t used, int (*has)(unsigned), const char *ranges_prefix)
{
    char name[64];
    int first = 1;
    for (unsigned vr = 0; vr < SA_NVARS + SA_N_STATES && used < size; vr++) {
        if (!has(vr)) continue;
        used += (size_t)snprintf(buf + used, size - used, "%s%s", first ? "" : ", ", name_of(vr, name, sizeof name));
        first = 0;
    }
    if (used < size) used += (size_t)snprintf(buf + used, size - used, " (%s", ranges_prefix);
    if (used < size) used = put_ranges(buf, size, used, has);
    if (used < size) used += (size_t)snprintf(buf + used, size - used, ")");
    return used < size ? used : size;
}

/* "the states q1, q2, q1dot, q2dot (value references 29..32), the inputs (23..28) and the Real
   parameters (0..22)" (no states in initialization mode) */
static void describe_knowns(char *buf, size_t size, int initializing)
{
    size_t used = 0;
    if (!initializing) {
        used += (size_t)snprintf(buf, size, "the states ");
        used = put_names(buf, size, used, is_state, "value references ");
        if (used < size) used += (size_t)snprintf(buf + used, size - used, ", ");
    }
    if (used < size) used += (size_t)snprintf(buf + used, size - used, "the inputs (%s", initializing ? "value references " : "");
    if (used < size) used = put_ranges(buf, size, used, is_input);
    if (used < size) used += (size_t)snprintf(buf + used, size - used, ") and the Real parameters (");
    if (used < size) used = put_ranges(buf, size, used, is_parameter);
    if (used < size) snprintf(buf + used, size - used, ")");
}

/* "the outputs q1, ..., tau2 (value references 29..36) and the state derivatives der(q1), ..., der(q2dot)
   (37..40)" */
static void describe_unknowns(char *buf, size_t size)
{
    size_t used = (size_t)snprintf(buf, size, "the outputs ");
    used = put_names(buf, size, used, is_output, "value references ");
    if (used < size) used += (size_t)snprintf(buf + used, size - used, " and the state derivatives ");
    if (used < size) put_names(buf, size, used, is_derivative, "");
}

/* the value references and seeds; 0, or -1 with a message */
static int check_request(const unsigned known[], size_t nk, const double dv_known[], const unsigned unknown[],
                         size_t nu, int initializing, char *err, size_t size)
{
    char name[64], what[SA_MESSAGE_SIZE / 2], r[32];
    for (size_t i = 0; i < nu; i++) {
        if (unknown_index(unknown[i]) < 0) {
            describe_unknowns(what, sizeof what);
            snprintf(err, size, "unknown value reference %u (%s) is not allowed: the unknowns are %s", unknown[i],
                     name_of(unknown[i], name, sizeof name), what);
            return -1;
        }
    }
    for (size_t k = 0; k < nk; k++) {
        unsigned vr = known[k];
        if (initializing && state_index(vr) >= 0) {
            int i = state_index(vr);
            snprintf(err, size,
                     "known value reference %u (%s) is a state: in initialization mode the states are initial "
                     "unknowns, %s = %s; seed the start values %s, %s, %s, %s (value references %u..%u) instead",
                     vr, SA_VARIABLES[vr].name, SA_VARIABLES[vr].name, SA_VARIABLES[INITIAL_STATE_VRS[i]].name,
                     SA_VARIABLES[INITIAL_STATE_VRS[0]].name, SA_VARIABLES[INITIAL_STATE_VRS[1]].name,
                     SA_VARIABLES[INITIAL_STATE_VRS[2]].name, SA_VARIABLES[INITIAL_STATE_VRS[3]].name,
                     INITIAL_STATE_VRS[0], INITIAL_STATE_VRS[SA_N_STATES - 1]);
            return -1;
        }
        if (!is_state(vr) && !is_input(vr) && !is_parameter(vr)) {
            describe_knowns(what, sizeof what, initializing);
            snprintf(err, size, "known value reference %u (%s) is not allowed: the knowns are %s", vr,
                     name_of(vr, name, sizeof name), what);
            return -1;
        }
        if (!isfinite(dv_known[k])) {
            snprintf(err, size, "dvKnown[%zu] = %s (the seed of %s) is not allowed: the seeds must be finite", k,
                     sa_repr(r, dv_known[k]), SA_VARIABLES[vr].name);
            return -1;
        }
    }
    return 0;
}

/* the variable vr as a dual number: its value and its seed; -1 with a message if the value is not finite */
static int variable(const Instance *s, unsigned vr, const double seed[SA_NVARS], Dual *out, char *err, size_t size)
{
    double value = s->real[vr];
    if (!isfinite(value)) {
        char r[32];
        snprintf(err, size, "%s = %s is not finite: the derivatives are evaluated at finite states and inputs",
                 SA_VARIABLES[vr].name, sa_repr(r, value));
        return -1;
    }
    *out = (Dual){value, seed[vr]};
    return 0;
}

/* SoftArmPlant._held_pressures's condition: all four pressure inputs still hold their start values */
static int pressures_at_start(const Instance *s)
{
    for (int j = 0; j < 4; j++)
        if (!(s->real[PRESSURE_VRS[j]] == SA_VARIABLES[PRESSURE_VRS[j]].real_start)) return 0;
    return 1;
}

int sa_model_directional_derivative(Instance *s, const unsigned known[], size_t nk, const double dv_known[],
                                    const unsigned unknown[], size_t nu, double dv_unknown[], char *err,
                                    size_t size)
{
    int initializing = SA_BEFORE_INITIALIZATION(s->state);
    if (check_request(known, nk, dv_known, unknown, nu, initializing, err, size) != 0) return -1;
    double seed[SA_NVARS] = {0};
    for (size_t k = 0; k < nk; k++) seed[known[k]] += dv_known[k]; /* a known given twice: its seeds add up */

    /* the parameters: after initialization the cache exitInitializationMode (or fmi2SetFMUstate) built;
       else, or when there is none (state 'error'), validated from the variables as it would be */
    ArmParameters arm;
    if (!initializing && s->cache_valid) {
        arm = s->cache.arm;
    } else {
        char why[SA_MESSAGE_SIZE / 2];
        if (arm_from_values(s, &arm, why, sizeof why) != 0) {
            snprintf(err, size, "the parameters are not valid: %s", why);
            return -1;
        }
    }
    DualArm p;
    dual_arm(&arm, seed, &p);

    /* the point: in initialization mode the initial unknowns as functions of the parameters, the start
       values and the inputs (sa_model_initialize, sa_model_initial_outputs); after it the current states
       and inputs, the pressures applied clipped (sa_model_step) */
    Dual x[SA_N_STATES], given[4], P[4], tau_ext[2];
    for (int i = 0; i < SA_N_STATES; i++)
        if (variable(s, initializing ? INITIAL_STATE_VRS[i] : SA_STATE_VRS[i], seed, &x[i], err, size) != 0) return -1;
    for (int i = 0; i < 2; i++)
        if (variable(s, TAU_EXT_VRS[i], seed, &tau_ext[i], err, size) != 0) return -1;
    int held = 0;
    if (initializing) {
        const MuscleParameters *m[2] = {&arm.joint1, &arm.joint2};
        int in_range = muscle_q_lo(m[0]) <= x[0].v && x[0].v <= muscle_q_hi(m[0]) && muscle_q_lo(m[1]) <= x[1].v &&
                       x[1].v <= muscle_q_hi(m[1]);
        held = in_range && pressures_at_start(s);
    }
    if (held) /* the holding pressures at q1_0, q2_0: the pressure inputs have no effect (derivative 0) */
        holding_pressures(x, &p, given);
    else
        for (int j = 0; j < 4; j++)
            if (variable(s, PRESSURE_VRS[j], seed, &given[j], err, size) != 0) return -1;
    for (int j = 0; j < 4; j++) P[j] = clip_pressure(given[j], p.P_max);

    /* the unknowns, in the order of UNKNOWN_VRS. After initialization S and tau hold the pressures applied
       (co-simulation: over the last step; Model Exchange: sampled in the last event mode), constants here:
       no output feeds an input through (the ModelStructure's dependencies). The derivatives follow the
       inputs as they are now */
    Dual value[N_UNKNOWNS], held_P[4];
    for (int j = 0; j < 4; j++) held_P[j] = initializing ? P[j] : (Dual){s->extra[X_APPLIED + j], 0.0};
    for (int i = 0; i < SA_N_STATES; i++) value[i] = x[i];
    value[4] = pair_stiffness(x[0], held_P[0], held_P[1], &p.joint1);
    value[5] = pair_stiffness(x[1], held_P[2], held_P[3], &p.joint2);
    value[6] = pair_torque(x[0], held_P[0], held_P[1], &p.joint1);
    value[7] = pair_torque(x[1], held_P[2], held_P[3], &p.joint2);
    derivative(x, P, tau_ext, &p, value + N_OUTPUTS);
    /* written only now: a refused call leaves dv_unknown as it was */
    for (size_t i = 0; i < nu; i++) dv_unknown[i] = value[unknown_index(unknown[i])].d;
    return 0;
}
