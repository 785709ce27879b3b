/* The master's Gauss-Seidel steps as one compiled loop (see orchestrator/stepping.py): per step and
   operation the fmi2Set<T>/fmi2DoStep/fmi2Get<T> calls the master set up, then the NaN/inf test of every
   exchanged value and the recording of the outputs. No Python API; compiled with -ffp-contract=off so
   that t0 + k * h is the same double as Python's. */
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef int (*values_fn)(void *, const unsigned int *, size_t, void *);
typedef int (*step_fn)(void *, double, double, int);

/* one operation of a step: 0 fmi2Set<T>, 1 fmi2DoStep, 2 fmi2Get<T>, 3 ints to doubles in y */
typedef struct {
    int kind;
    void *fn;
    void *component;
    const unsigned int *vr;
    size_t n;
    void *values;         /* set and get: the values; 3: the ints */
    const long long *pos; /* 3: where in y */
} sa_op;

/* Steps k0 <= k < k1. Returns 0, 1 (ops[*failed_op] returned *failed_status > fmi2Warning) or 2 (a
   non-finite value in y after step *at); *at is the step reached, *rows the rows recorded. */
int softarm_master_steps(const sa_op *ops, int n_ops, long long k0, long long k1, double t0, double h,
                         long long every, int chain, double *y, long long ny, double *y_before,
                         double *y_after, long long *rows, long long *at, int *failed_op,
                         int *failed_status)
{
    long long r = *rows;
    for (long long k = k0; k < k1; k++) {
        *at = k;
        double t = t0 + (double)k * h;
        int record = k % every == 0;
        if (record && !chain) memcpy(y_before + r * ny, y, (size_t)ny * sizeof(double));
        for (int j = 0; j < n_ops; j++) {
            const sa_op *op = &ops[j];
            int status = 0;
            if (op->kind == 1) {
                status = ((step_fn)op->fn)(op->component, t, h, 1);
            } else if (op->kind == 3) {
                const int *src = (const int *)op->values;
                for (size_t i = 0; i < op->n; i++) y[op->pos[i]] = (double)src[i];
            } else {
                status = ((values_fn)op->fn)(op->component, op->vr, op->n, op->values);
            }
            if (status > 1) {
                *rows = r;
                *failed_op = j;
                *failed_status = status;
                return 1;
            }
        }
        for (long long i = 0; i < ny; i++) {
            if (!isfinite(y[i])) {
                *rows = r;
                return 2;
            }
        }
        if (record) {
            memcpy(y_after + r * ny, y, (size_t)ny * sizeof(double));
            r++;
        }
    }
    *rows = r;
    *at = k1;
    return 0;
}
