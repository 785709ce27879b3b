/*
 * plant_derivatives.c: the plant's exact partial derivatives (forward mode), for
 * fmi2GetDirectionalDerivative. Being written.
 */
#include <stdio.h>

#include "model.h"

int sa_model_directional_derivative(Instance *s, const unsigned known[], size_t nk, const double dv_known[],
                                    const unsigned unknown[], size_t nu, double dv_unknown[], char *err,
                                    size_t size)
{
    (void)s, (void)known, (void)nk, (void)dv_known, (void)unknown, (void)nu, (void)dv_unknown;
    snprintf(err, size, "not written yet");
    return -1;
}
