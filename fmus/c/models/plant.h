/*
 * plant.h: what plant.c shares with plant_derivatives.c (the plant's exact directional derivatives),
 * internal to the plant's binary (hidden like every symbol of the native FMUs but the fmi2 calls).
 */
#ifndef SOFTARM_PLANT_H
#define SOFTARM_PLANT_H

#include <stddef.h>

#include "model.h"

/* the model's own state (Instance.extra): the pressures applied (co-simulation: over the last step;
   Model Exchange: sampled in the last event mode) [4], then the clipping flags [4] */
#define X_APPLIED 0
#define X_CLIPPING 4

/* arm_from_values (fmus/plant_fmu.py): the validated ArmParameters of the instance's parameter values,
   with base_tuple a1..a5; 0, or -1 with a message naming the first non-physical parameter */
int arm_from_values(const Instance *s, ArmParameters *p, char *err, size_t size);

/* the admissible range [q_lo, q_hi] of one joint (MuscleParameters.q_lo, .q_hi) */
double muscle_q_lo(const MuscleParameters *m);
double muscle_q_hi(const MuscleParameters *m);

#endif
