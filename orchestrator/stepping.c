/* The master's steps as one compiled loop (see orchestrator/stepping.py): per step and operation the
   input copies and conversions, fmi2Set<T>/fmi2DoStep/fmi2Get<T> calls the master set up (in the order
   of its algorithm, Gauss-Seidel or Jacobi), then the NaN/inf test of every exchanged value and the
   recording of the outputs. No Python API; compiled with -ffp-contract=off so that t0 + k * h is the
   same double as Python's and factor * y + offset the same as numpy's multiply, then add. */
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef int (*values_fn)(void *, const unsigned int *, size_t, void *);
typedef int (*step_fn)(void *, double, double, int);

enum { SA_SET = 0, SA_DO_STEP = 1, SA_GET = 2, SA_INTS = 3, SA_COPY = 4 };

/* one operation of a step: fmi2Set<T>, fmi2DoStep, fmi2Get<T>, ints to doubles in y, or the copy of
   an instance's inputs from y (u[i] = y[pos[i]], times factors[i], plus offsets[i] where given) */
typedef struct {
    int kind;
    void *fn;
    void *component;
    const unsigned int *vr;
    size_t n;
    void *values;            /* set and get: the values; ints: the ints; copy: the inputs (doubles) */
    const long long *pos;    /* ints: where in y they go; copy: where in y the sources are */
    const double *factors;   /* copy: the conversion's factors, or NULL */
    const double *offsets;   /* copy: the conversion's offsets, or NULL */
} sa_op;

/* Steps k0 <= k < k1. Returns 0, 1 (ops[*failed_op] returned *failed_status > fmi2Warning) or 2 (a
   non-finite value in y after step *at); *at is the step reached, *rows the rows recorded. A recorded
   step keeps y before it (unless chain: then it is the previous step's y after) and, with y_after, y
   after it. */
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
            switch (op->kind) {
            case SA_DO_STEP:
                status = ((step_fn)op->fn)(op->component, t, h, 1);
                break;
            case SA_INTS: {
                const int *src = (const int *)op->values;
                for (size_t i = 0; i < op->n; i++) y[op->pos[i]] = (double)src[i];
                break;
            }
            case SA_COPY: {
                double *u = (double *)op->values;
                for (size_t i = 0; i < op->n; i++) {
                    double x = y[op->pos[i]];
                    if (op->factors) x = x * op->factors[i];
                    if (op->offsets) x = x + op->offsets[i];
                    u[i] = x;
                }
                break;
            }
            default:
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
            if (y_after) memcpy(y_after + r * ny, y, (size_t)ny * sizeof(double));
            r++;
        }
    }
    *rows = r;
    *at = k1;
    return 0;
}
