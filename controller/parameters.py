"""Controller parameters with the default references and controller parameters (docs/model.md) defaults,
validated at construction.

Everything the controller knows is here: the muscle geometry (S4), the stiffness-estimate constant,
the gains, the initial estimates, the sample period, the built-in references and the options of
S7.4, S7.6, S6.4 and S10.1a. The controller has no access to the plant's parameters: the defaults of
``pihat0`` and ``Gamma`` are computed from the S8.1/S8.2 *true* values written out below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from .regressor import base_parameters, pi_new

__all__ = [
    "DELAY_COMPENSATIONS",
    "FINITE",
    "GEOM_PREDICT_VALUES",
    "NON_NEGATIVE",
    "POSITIVE",
    "RANGES",
    "REFERENCE_SOURCES",
    "STIFFNESS_SOURCES",
    "Bounds",
    "ControllerParameterError",
    "ControllerParameters",
    "JointGeometry",
    "SinusoidReference",
    "StiffnessSchedule",
    "default_gamma",
    "default_pihat0",
    "true_pi_new",
]

STIFFNESS_SOURCES = ("estimate", "measured", "measured_corrected")
DELAY_COMPENSATIONS = ("none", "euler", "model")
REFERENCE_SOURCES = ("internal", "input")

#: S8.1 / S8.2 true values, used only for the default initial estimates (S8.4).
_TRUE_ARM = {
    "m1": 1.2,
    "m2": 0.8,
    "l1": 0.30,
    "l2": 0.25,
    "I1": 1.2 * 0.30**2 / 12,
    "I2": 0.8 * 0.25**2 / 12,
    "g": 9.81,
}
_TRUE_K = 0.04 * 0.04  # K R [m], both joints
_GAMMA_ROWS = (3e-3, 3e-2)  # gamma_row of S8.4 [1/(N rad)]
_PIHAT0_SCALE = 0.85  # S8.4: estimates start 15 % below the true values


class ControllerParameterError(ValueError):
    """An invalid controller parameter (the message names it, its value and what is allowed).

    Attributes
    ----------
    name : str
        The parameter as this package names it (``Lambda[0]``: entry 0 of ``Lambda``).
    value : object
        The rejected value.
    allowed : str
        What is allowed.
    """

    def __init__(self, name: str, value: object, allowed: str) -> None:
        super().__init__(f"controller parameter {name}={value!r} is invalid: {allowed}")
        self.name, self.value, self.allowed = name, value, allowed


def true_pi_new() -> tuple[float, ...]:
    """``Pi_new`` of the S8.1/S8.2 default arm and muscles (S5.3 units).

    Returns
    -------
    tuple of 8 float
    """
    return pi_new(base_parameters(**_TRUE_ARM), _TRUE_K, _TRUE_K)


def default_pihat0() -> tuple[float, ...]:
    """Default initial estimate ``Pi_hat(0) = 0.85 Pi_new,true`` (S8.4)."""
    return tuple(_PIHAT0_SCALE * p for p in true_pi_new())


def default_gamma(
    pihat0: tuple[float, ...] | None = None, gamma_rows: tuple[float, float] = _GAMMA_ROWS
) -> tuple[float, ...]:
    """Adaptation gains ``Gamma_j = gamma_row(j) Pi_hat_j(0)^2`` (S8.4).

    Parameters
    ----------
    pihat0 : sequence of 8 float, optional
        Initial estimate; default :func:`default_pihat0`.
    gamma_rows : (float, float)
        ``gamma`` for the entries of row 1 (j = 1..5) and row 2 (j = 6..8) [1/(N rad)].

    Returns
    -------
    tuple of 8 float
        ``Gamma`` [S5.3 unit^2 / (N rad)].
    """
    p0 = default_pihat0() if pihat0 is None else pihat0
    return tuple(gamma_rows[0 if j < 5 else 1] * p0[j] ** 2 for j in range(8))


#: The values a parameter may take, as ``(low, high, low_included)``: finite, above ``low`` (or equal to
#: it when ``low_included``) and at most ``high``.
Bounds = tuple[float, float, bool]
POSITIVE: Bounds = (0.0, math.inf, False)
NON_NEGATIVE: Bounds = (0.0, math.inf, True)
FINITE: Bounds = (-math.inf, math.inf, True)
#: The range of every scalar (or each entry of a vector) the classes below validate, by class and field,
#: as they enforce it; the controller FMU declares the same ranges as min/max (fmus/controller_fmu.py).
#: Not said by a range: lmax > lmin, the switch times in order, a built-in reference inside the joint's
#: range, and the options' allowed values.
RANGES: dict[str, dict[str, Bounds]] = {
    "ControllerParameters": {
        "P_max": POSITIVE,
        "k_hat_S": POSITIVE,
        "Lambda": POSITIVE,
        "K_d": POSITIVE,
        "K_s": POSITIVE,
        "Gamma": POSITIVE,
        "pihat0": FINITE,
        "S_init": POSITIVE,
        "T": POSITIVE,
        "t_start": FINITE,
    },
    # lmax: > lmin, which is > 0
    "JointGeometry": {"R": POSITIVE, "lmin": POSITIVE, "lmax": POSITIVE, "q_off": FINITE},
    "SinusoidReference": {"offset": FINITE, "amplitude": FINITE, "frequency": NON_NEGATIVE, "phase": FINITE},
    "StiffnessSchedule": {"initial": POSITIVE, "t_switch": FINITE, "value": POSITIVE},
}
#: the values of ``geom_predict``: 1 (mid-interval geometry) or 0
GEOM_PREDICT_VALUES = (0, 1)


def _fail(name: str, value: object, allowed: str) -> ControllerParameterError:
    return ControllerParameterError(name, value, allowed)


def _finite(name: str, value: object) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise _fail(name, value, "must be a real number") from None
    if not math.isfinite(v):
        raise _fail(name, value, "must be finite")
    return v


def _ranged(name: str, value: object, bounds: Bounds, unit: str = "") -> float:
    """``value`` as a float if it lies in ``bounds``, else :class:`ControllerParameterError`."""
    v = _finite(name, value)
    low, high, included = bounds
    unit = f" {unit}" if unit else ""
    if not (v >= low if included else v > low):
        raise _fail(name, value, f"must be {'>=' if included else '>'} {low:g}{unit}")
    if v > high:
        raise _fail(name, value, f"must be <= {high:g}{unit}")
    return v


def _vector(name: str, value: object, n: int, bounds: Bounds) -> tuple[float, ...]:
    try:
        items = tuple(value)  # type: ignore[arg-type]
    except TypeError:
        raise _fail(name, value, f"must be a sequence of {n} numbers") from None
    if len(items) != n:
        raise _fail(name, value, f"must have exactly {n} entries")
    return tuple(_ranged(f"{name}[{i}]", v, bounds) for i, v in enumerate(items))


@dataclass(frozen=True)
class JointGeometry:
    """Muscle geometry of one joint known to the controller (S3.2, S8.2).

    Attributes
    ----------
    R : float
        Pulley radius [m].
    lmin : float
        Zero-force (fully contracted) muscle length [m].
    lmax : float
        Rest (maximum) muscle length [m].
    q_off : float
        Joint offset [rad]; the range is ``[q_off, q_off + (lmax - lmin)/R]``.
    """

    R: float = 0.04
    lmin: float = 0.225
    lmax: float = 0.300
    q_off: float = 0.0

    def __post_init__(self) -> None:
        ranges = RANGES["JointGeometry"]
        _ranged("R", self.R, ranges["R"])
        _ranged("lmin", self.lmin, ranges["lmin"])
        if not _finite("lmax", self.lmax) > self.lmin:  # and so > 0
            raise _fail("lmax", self.lmax, f"must be > lmin = {self.lmin}")
        _ranged("q_off", self.q_off, ranges["q_off"])

    @property
    def q_lo(self) -> float:
        """Lower end of the joint range [rad] (muscle b at l_min)."""
        return self.q_off

    @property
    def q_hi(self) -> float:
        """Upper end of the joint range [rad] (muscle a at l_min)."""
        return self.q_off + (self.lmax - self.lmin) / self.R


@dataclass(frozen=True)
class SinusoidReference:
    """Built-in position reference ``q_d(t) = offset + amplitude sin(2 pi frequency t + phase)`` (S8.3).

    Attributes
    ----------
    offset : float
        Mean [rad].
    amplitude : float
        Amplitude [rad].
    frequency : float
        Frequency [Hz], >= 0.
    phase : float
        Phase at t = 0 [rad].
    """

    offset: float
    amplitude: float
    frequency: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        ranges = RANGES["SinusoidReference"]
        for f in fields(self):
            _ranged(f.name, getattr(self, f.name), ranges[f.name], "Hz" if f.name == "frequency" else "")


@dataclass(frozen=True)
class StiffnessSchedule:
    """Built-in piecewise-constant stiffness reference (S8.3).

    Attributes
    ----------
    initial : float
        ``S_d`` before the first switch [N m/rad], > 0.
    switches : tuple of (float, float)
        ``(t_switch [s], value [N m/rad])`` in non-decreasing time order; right-continuous: the
        sample with ``k >= round((t_switch - t_start)/T)`` has the new value.
    """

    initial: float
    switches: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        ranges = RANGES["StiffnessSchedule"]
        _ranged("initial", self.initial, ranges["initial"])
        try:
            sw = tuple((float(t), float(v)) for t, v in self.switches)
        except (TypeError, ValueError):
            raise _fail("switches", self.switches, "must be a sequence of (t_switch, value) pairs") from None
        for i, (t, v) in enumerate(sw):
            _ranged(f"switches[{i}].t_switch", t, ranges["t_switch"])
            _ranged(f"switches[{i}].value", v, ranges["value"])
            if i and t < sw[i - 1][0]:
                raise _fail(
                    f"switches[{i}].t_switch", t, f"must be >= the previous switch time {sw[i - 1][0]!r} s"
                )
        object.__setattr__(self, "switches", sw)

    def switch_indices(self, T: float, t_start: float = 0.0) -> tuple[tuple[int, float], ...]:
        """Switches as ``(sample index round((t_switch - t_start)/T), value)`` pairs.

        Parameters
        ----------
        T : float
            Sample period [s].
        t_start : float
            Time of sample 0 [s].
        """
        key = (T, t_start)
        cache = self.__dict__.get("_index_cache")
        if cache is None or cache[0] != key:
            cache = (key, tuple((round((t - t_start) / T), v) for t, v in self.switches))
            object.__setattr__(self, "_index_cache", cache)  # memo of a pure function of frozen fields
        return cache[1]


def _default_q_ref1() -> SinusoidReference:
    return SinusoidReference(offset=0.85, amplitude=0.40, frequency=0.5, phase=0.0)


def _default_q_ref2() -> SinusoidReference:
    return SinusoidReference(offset=0.95, amplitude=0.45, frequency=0.7, phase=math.pi / 3.0)


def _default_s_ref1() -> StiffnessSchedule:
    return StiffnessSchedule(initial=8.0, switches=((10.0, 16.0), (20.0, 8.0)))


def _default_s_ref2() -> StiffnessSchedule:
    return StiffnessSchedule(initial=5.0, switches=((15.0, 12.0), (25.0, 5.0)))


@dataclass(frozen=True)
class ControllerParameters:
    """All controller parameters (docs/model.md: the default references and controller parameters); per-joint
    pairs are ``(joint 1, joint 2)``.

    Attributes
    ----------
    joint1, joint2 : JointGeometry
        Muscle geometry known to the controller.
    P_max : float
        Upper pressure limit [Pa] (the lower one is 0 Pa gauge).
    k_hat_S : (float, float)
        Muscle constant ``K R`` used for the stiffness estimate [m].
    Lambda : (float, float)
        Sliding-surface gains [1/s].
    K_d : (float, float)
        Damping gains in ``tau_new`` units [N s/rad].
    K_s : (float, float)
        Stiffness-loop rates [1/s].
    Gamma : tuple of 8 float
        Adaptation gains [S5.3 unit^2/(N rad)]; default :func:`default_gamma`.
    pihat0 : tuple of 8 float
        Initial parameter estimate (S5.3 units); default :func:`default_pihat0`.
    S_init : (float, float)
        Initial stiffness estimate, sets ``nu(0)`` (S7.5) [N m/rad].
    T : float
        Sample period = communication step [s].
    t_start : float
        Time of sample k = 0 [s]; ``t_k = t_start + k T``.
    q_ref1, q_ref2 : SinusoidReference
        Built-in position references.
    S_ref1, S_ref2 : StiffnessSchedule
        Built-in stiffness references.
    stiffness_source : {'measured_corrected', 'estimate', 'measured'}
        S7.4.
    delay_compensation : {'none', 'euler', 'model'}
        S10.1a.
    geom_predict : {1, 0}
        1: actuator geometry at ``q + (T/2) qdot`` (S7.6); 0: plain sampled law (fails AC7).
    nu_clamp : bool
        Runtime null-space clamp (S6.4).
    sd_feedforward : bool
        Add ``Sdot_d`` (backward difference of the S_d in use) in the stiffness law (S7.1).
    reference_source : {'internal', 'input'}
        Built-in references or references supplied by the caller at every step.
    """

    joint1: JointGeometry = field(default_factory=JointGeometry)
    joint2: JointGeometry = field(default_factory=JointGeometry)
    P_max: float = 6e5
    k_hat_S: tuple[float, float] = (1.6e-3, 1.6e-3)
    Lambda: tuple[float, float] = (10.0, 10.0)
    K_d: tuple[float, float] = (1250.0, 400.0)
    K_s: tuple[float, float] = (5.0, 5.0)
    Gamma: tuple[float, ...] = field(default_factory=default_gamma)
    pihat0: tuple[float, ...] = field(default_factory=default_pihat0)
    S_init: tuple[float, float] = (5.0, 3.0)
    T: float = 1e-3
    t_start: float = 0.0
    q_ref1: SinusoidReference = field(default_factory=_default_q_ref1)
    q_ref2: SinusoidReference = field(default_factory=_default_q_ref2)
    S_ref1: StiffnessSchedule = field(default_factory=_default_s_ref1)
    S_ref2: StiffnessSchedule = field(default_factory=_default_s_ref2)
    stiffness_source: str = "measured_corrected"
    delay_compensation: str = "none"
    geom_predict: int = 1
    nu_clamp: bool = True
    sd_feedforward: bool = False
    reference_source: str = "internal"

    def __post_init__(self) -> None:
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        for name in ("joint1", "joint2"):
            if not isinstance(getattr(self, name), JointGeometry):
                raise _fail(name, getattr(self, name), "must be a JointGeometry")
        ranges = RANGES["ControllerParameters"]
        put("P_max", _ranged("P_max", self.P_max, ranges["P_max"]))
        for name in ("k_hat_S", "Lambda", "K_d", "K_s", "S_init"):
            put(name, _vector(name, getattr(self, name), 2, ranges[name]))
        put("Gamma", _vector("Gamma", self.Gamma, 8, ranges["Gamma"]))
        put("pihat0", _vector("pihat0", self.pihat0, 8, ranges["pihat0"]))
        put("T", _ranged("T", self.T, ranges["T"]))
        put("t_start", _ranged("t_start", self.t_start, ranges["t_start"]))
        for name, allowed in (
            ("stiffness_source", STIFFNESS_SOURCES),
            ("delay_compensation", DELAY_COMPENSATIONS),
            ("reference_source", REFERENCE_SOURCES),
        ):
            if getattr(self, name) not in allowed:
                raise _fail(name, getattr(self, name), f"must be one of {', '.join(map(repr, allowed))}")
        if self.geom_predict not in GEOM_PREDICT_VALUES:
            raise _fail("geom_predict", self.geom_predict, "must be 1 (mid-interval geometry) or 0")
        put("geom_predict", int(self.geom_predict))
        for name in ("nu_clamp", "sd_feedforward"):
            if getattr(self, name) not in (True, False):
                raise _fail(name, getattr(self, name), "must be a bool")
            put(name, bool(getattr(self, name)))
        for name, cls in (
            ("q_ref1", SinusoidReference),
            ("q_ref2", SinusoidReference),
            ("S_ref1", StiffnessSchedule),
            ("S_ref2", StiffnessSchedule),
        ):
            if not isinstance(getattr(self, name), cls):
                raise _fail(name, getattr(self, name), f"must be a {cls.__name__}")
        if self.reference_source == "internal":
            for name, ref, g in (("q_ref1", self.q_ref1, self.joint1), ("q_ref2", self.q_ref2, self.joint2)):
                lo = ref.offset - abs(ref.amplitude)
                hi = ref.offset + abs(ref.amplitude)
                if not (g.q_lo < lo and hi < g.q_hi):
                    raise _fail(
                        name,
                        ref,
                        f"reference spans [{lo:.6g}, {hi:.6g}] rad, which must lie inside the joint's "
                        f"admissible range ({g.q_lo:.6g}, {g.q_hi:.6g}) rad",
                    )

    @property
    def geometry(self) -> tuple[JointGeometry, JointGeometry]:
        """``(joint1, joint2)``."""
        return (self.joint1, self.joint2)
