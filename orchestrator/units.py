"""Unit conversion and linear transformations on connections (``y = factor * x + offset``).

FMI 2.0 defines a unit by its ``BaseUnit``: the SI exponents (kg, m, s, A, K, mol, cd, rad) and a
``factor`` and ``offset`` such that ``value_in_SI = factor * value_in_unit + offset``. Two units with the
same exponents convert into each other exactly by those numbers::

    x [u1]  ->  SI = f1 * x + o1  ->  y [u2] = (SI - o2) / f2 = (f1 / f2) * x + (o1 - o2) / f2

A connection may also carry an explicit transformation (a sign convention, another zero). It acts on
the source value **in the source's unit**, before the unit conversion (a joint counted clockwise in
degrees: ``factor = -1`` turns it counter-clockwise, still in degrees; the unit conversion then makes
radians). The composed map is again linear; :func:`connection_transform` returns it, with a note or a
warning that says what happens, or the reason the connection is refused.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["SI_NAMES", "Transform", "UnitConversionError", "connection_transform", "describe_base"]

SI_NAMES = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")  # order of Variable.base_unit exponents


class UnitConversionError(ValueError):
    """A transformation that cannot be applied (non-finite or zero factor, non-finite offset)."""


@dataclass(frozen=True)
class Transform:
    """``y = factor * x + offset`` (dimensionless numbers; the units are the connection's ends)."""

    factor: float = 1.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.factor, int | float) and math.isfinite(self.factor)) or self.factor == 0:
            raise UnitConversionError(f"factor must be a finite non-zero number, got {self.factor!r}")
        if not (isinstance(self.offset, int | float) and math.isfinite(self.offset)):
            raise UnitConversionError(f"offset must be a finite number, got {self.offset!r}")

    @property
    def identity(self) -> bool:
        """Whether the map leaves every value unchanged (then the master copies the value as it is)."""
        return self.factor == 1.0 and self.offset == 0.0

    def then(self, other: Transform) -> Transform:
        """``other`` applied after ``self``: ``x -> other(self(x))``."""
        return Transform(other.factor * self.factor, other.factor * self.offset + other.offset)

    def __call__(self, x: float) -> float:
        return self.factor * x + self.offset

    def inverse(self) -> Transform:
        """The map back: ``x = (y - offset) / factor``."""
        return Transform(1.0 / self.factor, -self.offset / self.factor)

    def __str__(self) -> str:
        if self.identity:
            return "y = x"
        sign = "-" if self.offset < 0 else "+"
        offset = f" {sign} {abs(self.offset):.12g}" if self.offset else ""
        return f"y = {self.factor:.12g} * x{offset}"


def describe_base(base: Sequence[float]) -> str:
    """``kg1.m-1.s-2`` for the exponent part of a ``Variable.base_unit`` tuple (``1`` if none)."""
    return ".".join(f"{k}{int(e)}" for k, e in zip(SI_NAMES, base[:8], strict=True) if e) or "1"


def connection_transform(
    src_unit: str | None,
    src_base: Sequence[float] | None,
    dst_unit: str | None,
    dst_base: Sequence[float] | None,
    explicit: Transform | None = None,
) -> tuple[Transform | None, str, str]:
    """The map a connection applies, and what to say about it.

    Parameters
    ----------
    src_unit, dst_unit
        Declared units of the source output and the target input (None or "" when undeclared).
    src_base, dst_base
        Their ``(kg, m, s, A, K, mol, cd, rad, factor, offset)`` from the FMUs' UnitDefinitions, or None.
    explicit
        The connection's own ``factor``/``offset``, applied in the source's unit before the conversion.

    Returns
    -------
    transform, level, message
        ``transform`` is None when the connection is refused (``level == "error"``). Otherwise it is the
        composed map (identity for a plain copy), and ``level`` is ``""`` (nothing to say), ``"note"``
        (a conversion or transformation is applied, described in ``message``) or ``"warning"`` (a unit
        is missing on one side: the value is passed unchanged).
    """
    explicit = explicit or Transform()
    shown = "" if explicit.identity else f" after the connection's own {explicit}"
    if not src_unit or not dst_unit:
        if src_unit == dst_unit or (not src_unit and not dst_unit):
            return (
                explicit,
                ("" if explicit.identity else "note"),
                ("" if explicit.identity else f"transformation {explicit}"),
            )
        missing, other = ("source", dst_unit) if not src_unit else ("target", src_unit)
        return (
            explicit,
            "warning",
            (
                f"the {missing} declares no unit, the other end is in '{other}': the value is passed "
                f"unchanged{shown} (no unit conversion)"
            ),
        )
    if src_unit == dst_unit and (src_base is None or dst_base is None or tuple(src_base) == tuple(dst_base)):
        if explicit.identity:
            return explicit, "", ""
        return explicit, "note", f"transformation {explicit} (in '{src_unit}')"
    if src_base is None or dst_base is None:
        undefined = [u for u, b in ((src_unit, src_base), (dst_unit, dst_base)) if b is None]
        return (
            None,
            "error",
            (
                f"unit mismatch ('{src_unit}' -> '{dst_unit}'): the FMUs' UnitDefinitions give no BaseUnit "
                f"of "
                f"{' and '.join(repr(u) for u in undefined)}, so the units cannot be compared or converted"
            ),
        )
    if tuple(src_base[:8]) != tuple(dst_base[:8]):
        return (
            None,
            "error",
            (
                f"unit mismatch ('{src_unit}' [{describe_base(src_base)}] -> '{dst_unit}' "
                f"[{describe_base(dst_base)}]): different base units cannot be converted"
            ),
        )
    (f1, o1), (f2, o2) = (float(src_base[8]), float(src_base[9])), (float(dst_base[8]), float(dst_base[9]))
    try:
        conversion = Transform(f1 / f2, (o1 - o2) / f2)  # one rounding each: bar -> Pa is exactly 1e5
    except (UnitConversionError, ZeroDivisionError):
        return (
            None,
            "error",
            (
                f"unit '{src_unit}' -> '{dst_unit}': a BaseUnit factor of 0 or a non-finite factor/offset "
                f"({f1!r}, {o1!r} -> {f2!r}, {o2!r}) in the UnitDefinitions"
            ),
        )
    total = explicit.then(conversion)
    if conversion.identity:  # one unit spelled two ways ('N.m', 'N*m')
        if explicit.identity:
            return total, "", ""
        return total, "note", f"transformation {explicit} ('{src_unit}' is '{dst_unit}')"
    return total, "note", f"converts '{src_unit}' -> '{dst_unit}'{shown}: {total}"
