"""The samples of a sweep: grid points (full factorial) times random draws, numbered from 0.

Sample ``g * n + r`` is grid point ``g`` (``itertools.product`` of the axes in the order written, last
axis fastest) with draw ``r`` of ``n``; every grid point gets the same draws (common random numbers, so
grid points are compared on the same plants). Draws come from ``numpy.random.default_rng(seed)``
(PCG64): a matrix of uniform numbers ``u`` in (0, 1), one column per parameter in the order written,
either plain (``rng.random``) or a Latin hypercube (per column, one point in each of the n strata, in
a random order), mapped through each distribution's inverse CDF. Same description and seed, same
samples, on any machine with the same numpy.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from ...system import Value
from .description import Distribution, SweepSpec

__all__ = ["Sample", "make_samples"]

_TINY = 1e-12  # u is kept in [1e-12, 1 - 1e-12]: the normal inverse CDF is finite there


@dataclass(frozen=True)
class Sample:
    """One run of a sweep.

    Attributes
    ----------
    id
        Sample number, 0 ... size - 1.
    values
        ``name -> value`` of every varied parameter.
    """

    id: int
    values: dict[str, Value]


def _uniforms(spec: SweepSpec) -> np.ndarray:
    n, d = spec.samples, len(spec.draws)
    if d == 0:
        return np.empty((n, 0))
    rng = np.random.default_rng(spec.seed)
    if spec.latin_hypercube:
        u = np.empty((n, d))
        for j in range(d):
            u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    else:
        u = rng.random((n, d))
    return np.clip(u, _TINY, 1.0 - _TINY)


def _inverse_cdf(dist: Distribution, u: float) -> float:
    if dist.kind == "uniform":
        return dist.a + u * (dist.b - dist.a)
    z = NormalDist().inv_cdf(u)
    if dist.kind == "normal":
        return dist.a + dist.b * z
    return math.exp(dist.a + dist.b * z)  # lognormal


def make_samples(spec: SweepSpec) -> list[Sample]:
    """Every sample of the sweep, in id order."""
    u = _uniforms(spec)
    drawn = [
        {name: _inverse_cdf(dist, float(u[r, j])) for j, (name, dist) in enumerate(spec.draws.items())}
        for r in range(spec.samples)
    ]
    out: list[Sample] = []
    axes = list(spec.grid)
    for point in itertools.product(*spec.grid.values()):
        grid_values = dict(zip(axes, point, strict=True))
        for r in range(spec.samples):
            out.append(Sample(len(out), {**grid_values, **drawn[r]}))
    return out
