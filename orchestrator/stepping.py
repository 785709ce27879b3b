"""The master's Gauss-Seidel steps as one compiled loop: the FMI calls of many steps in one call.

With FMUs whose model is C, the stepping through :mod:`orchestrator.master` costs mostly the Python
around each FMI call (ctypes converts the arguments and releases the GIL per call). This module compiles
a small generic C loop (:data:`KERNEL_SOURCE`, no Python API) with the machine's C compiler, once per
source version, into the user's cache folder, and runs the steps through it: per step and instance in
order the ``fmi2Set<T>`` calls, ``fmi2DoStep``, the ``fmi2Get<T>`` calls and the conversion of Integer and
Boolean outputs to float64, then the test of every exchanged value for NaN/inf and the recording of the
outputs. Everything it calls and every array it writes was set up by the master (the same bare calls and
the same memory as the master's Python loop), so the results are the same bit for bit: the time of step
k is ``t0 + k * h`` in double precision as in Python (compiled with ``-ffp-contract=off``), the copies are
copies.

Without a C compiler, or for a slave that is not a ctypes-loaded FMU binary, the master keeps its Python
loop (:func:`load_kernel` returns None).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

from .toolchain import c_compiler

__all__ = ["KERNEL_SOURCE", "Op", "kernel_path", "load_kernel"]

KERNEL_SOURCE = r"""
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
"""

_FLAGS = ("-shared", "-fPIC", "-O2", "-ffp-contract=off", "-std=c11")


class Op(ctypes.Structure):
    """One operation of a step (``sa_op`` in :data:`KERNEL_SOURCE`)."""

    _fields_ = (
        ("kind", ctypes.c_int),
        ("fn", ctypes.c_void_p),
        ("component", ctypes.c_void_p),
        ("vr", ctypes.c_void_p),
        ("n", ctypes.c_size_t),
        ("values", ctypes.c_void_p),
        ("pos", ctypes.c_void_p),
    )


SET, DO_STEP, GET, INTS = 0, 1, 2, 3


def kernel_path() -> Path:
    """Where the compiled loop of this source version and platform lives (the user's cache folder)."""
    key = " ".join((KERNEL_SOURCE, *_FLAGS, sys.platform, platform.machine()))  # a shared home: one each
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    try:
        import platformdirs

        folder = Path(platformdirs.user_cache_path("softarm")) / "master"
    except ImportError:  # pragma: no cover - platformdirs is a dependency
        folder = Path(tempfile.gettempdir()) / f"softarm-master-{os.getuid()}"
    return folder / f"steps-{digest}.so"


@functools.lru_cache(maxsize=1)
def load_kernel() -> ctypes._CFuncPtr | None:  # type: ignore[name-defined]
    """The compiled loop ``softarm_master_steps`` (compiled first if needed), or None without a C
    compiler or when compiling or loading fails (the master then steps in Python)."""
    path = kernel_path()
    if not path.is_file():
        compiler = c_compiler()
        if compiler is None:
            return None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            source = path.with_name(f".{path.stem}.{os.getpid()}.c")
            tmp = path.with_name(f".{path.stem}.{os.getpid()}.so")
            source.write_text(KERNEL_SOURCE, encoding="ascii")
            subprocess.run(
                [compiler, *_FLAGS, "-o", str(tmp), str(source)], check=True, capture_output=True, timeout=120
            )
            os.replace(tmp, path)  # atomic: processes compiling at once never load half a file
            source.unlink(missing_ok=True)
        except (OSError, subprocess.SubprocessError):
            return None
    try:
        library = ctypes.CDLL(str(path))
    except OSError:
        return None
    function = library.softarm_master_steps
    function.restype = ctypes.c_int
    c_ll, c_p = ctypes.c_longlong, ctypes.c_void_p
    function.argtypes = (
        c_p,  # ops
        ctypes.c_int,  # n_ops
        c_ll,  # k0
        c_ll,  # k1
        ctypes.c_double,  # t0
        ctypes.c_double,  # h
        c_ll,  # every
        ctypes.c_int,  # chain
        c_p,  # y
        c_ll,  # ny
        c_p,  # y_before
        c_p,  # y_after
        c_p,  # rows
        c_p,  # at
        c_p,  # failed_op
        c_p,  # failed_status
    )
    return function
