"""Physical parameters of the TRMS (paper Tables 1-5), presets and the packed vector.

Names follow ``PAPER-NOTES.md``: the paper's symbols in ASCII, with the clashing
``k_t``/``k_m`` of Tables 2, 4 and 5 renamed ``k_tt``, ``k_gt`` and ``k_gm``.

The compiled kernels take the parameters as one float64 vector: the physical
entries in the order of :data:`PARAMETER_NAMES`, followed by the derived quantities
of :data:`DERIVED_NAMES` (Eqs. 10-11, 17-19, 22-24 and J3 after Eq. 26). Derived
quantities are computed here and nowhere else (:func:`derived_quantities`).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DERIVED_NAMES",
    "PARAMETER_NAMES",
    "PRESETS",
    "STRUCTURAL_TERMS",
    "TERM_PARAMETER_NAMES",
    "UNITS",
    "VECTOR_SIZE",
    "ParameterError",
    "Parameters",
    "StructuralTerm",
    "as_parameter_vector",
    "check_parameter_rows",
    "derived_quantities",
    "get_preset",
]


class ParameterError(ValueError):
    """A parameter set that is not physical or names an unknown parameter."""


@dataclass(frozen=True)
class Parameters:
    """Every entry of Tables 1-5 plus gravity, the mechanical stops and the voltage limit.

    Units are SI throughout; each field's unit is listed in :data:`UNITS`.
    ``l_T1_sign`` selects the sign of l_T1 (Eq. 18): ``+1`` is the consistent sign
    (main-rotor side heavier, the ``paper`` preset), ``-1`` the sign as printed
    (``paper-as-printed``). See PAPER-NOTES.md, erratum 1.
    """

    # Table 1: main rotor
    k_vm: float = 0.0202  # V s/rad, back-EMF constant
    R_m: float = 8.0  # ohm, armature resistance
    L_m: float = 0.86e-3  # H, armature inductance (neglected by Eq. 3, kept for reference)
    k_tm: float = 0.0202  # N m/A, torque constant
    k_um: float = 8.5  # -, interface gain (Eq. 1)
    C_Qm_pos: float = 2.695e-7  # N m s^2/rad^2, aerodynamic load, omega_m >= 0
    C_Qm_neg: float = 2.46e-7  # N m s^2/rad^2, aerodynamic load, omega_m < 0
    f_vm: float = 3.89e-6  # N m s/rad, viscous friction
    I_m: float = 1.05e-4  # kg m^2, rotor inertia I_m1
    # Table 2: tail rotor
    k_vt: float = 0.0202  # V s/rad
    R_t: float = 8.0  # ohm
    L_t: float = 0.86e-3  # H
    k_tt: float = 0.0202  # N m/A (Table 2's k_t)
    k_ut: float = 6.5  # -
    C_Qt: float = 1.164e-8  # N m s^2/rad^2
    f_vt: float = 1.715e-6  # N m s/rad
    I_t: float = 2.1e-5  # kg m^2, rotor inertia I_t1
    # Table 3: geometry and masses
    l_t: float = 0.282  # m, tail part of the free-free beam
    l_m: float = 0.246  # m, main part of the free-free beam
    l_b: float = 0.290  # m, counterbalance beam
    l_cb: float = 0.276  # m, counterweight to joint (l_mcb of Eq. 23)
    r_ms: float = 0.155  # m, main shield radius
    r_ts: float = 0.1  # m, tail shield radius
    h: float = 0.06  # m, pivoted beam length (l_h after Eq. 26)
    m_tr: float = 0.221  # kg, tail motor and rotor
    m_mr: float = 0.236  # kg, main motor and rotor
    m_cb: float = 0.068  # kg, counterweight
    m_t: float = 0.015  # kg, tail part of the free-free beam
    m_m: float = 0.014  # kg, main part of the free-free beam
    m_b: float = 0.022  # kg, counterbalance beam
    m_ts: float = 0.119  # kg, tail shield
    m_ms: float = 0.219  # kg, main shield
    m_h: float = 0.01  # kg, pivoted beam
    # Table 4: pitch
    C_Tm_pos: float = 1.53e-5  # N s^2/rad^2, main thrust, omega_m >= 0
    C_Tm_neg: float = 8.8e-6  # N s^2/rad^2, main thrust, omega_m < 0
    C_Rt: float = 9.7e-8  # N m s^2/rad^2, tail-rotor drag torque on pitch
    f_vpsi: float = 0.0024  # N m s/rad, pitch viscous friction
    f_cpsi: float = 5.69e-4  # N m, pitch Coulomb friction
    k_gt: float = 2.6e-5  # N m s^2/rad, tail inertial counter torque (Table 4's k_t)
    # Table 5: yaw
    C_Tt_pos: float = 3.25e-6  # N s^2/rad^2, tail thrust, omega_t >= 0
    C_Tt_neg: float = 1.72e-6  # N s^2/rad^2, tail thrust, omega_t < 0
    C_Rm_pos: float = 4.9e-7  # N m s^2/rad^2, main-rotor drag torque on yaw, omega_m >= 0
    C_Rm_neg: float = 4.1e-7  # N m s^2/rad^2, omega_m < 0
    f_vphi: float = 0.03  # N m s/rad, yaw viscous friction
    f_cphi: float = 3e-4  # N m, yaw Coulomb friction
    C_c: float = 0.016  # N m/rad, cable stiffness
    phi_0: float = 0.0  # rad, cable rest angle
    k_gm: float = 2e-4  # N m s^2/rad, main inertial counter torque (Table 5's k_m)
    # Environment and limits
    g: float = 9.81  # m/s^2
    psi_min: float = -1.05  # rad
    psi_max: float = 1.22  # rad
    phi_min: float = -2.82  # rad
    phi_max: float = 2.82  # rad
    u_max: float = 2.5  # V
    l_T1_sign: float = 1.0  # +1 consistent (preset "paper"), -1 as printed
    # Structural terms beyond the paper (docs/model.md, "Structural terms"): each is zero
    # by default, and with all of them zero the model is the paper's, bit for bit.
    f_spsi: float = 0.0  # N m, pitch Stribeck friction (breakaway excess over f_cpsi)
    v_spsi: float = 0.1  # rad/s, pitch Stribeck velocity
    f_sphi: float = 0.0  # N m, yaw Stribeck friction
    v_sphi: float = 0.1  # rad/s, yaw Stribeck velocity
    f_qpsi: float = 0.0  # N m s^2/rad^2, pitch quadratic (aerodynamic) drag
    f_qphi: float = 0.0  # N m s^2/rad^2, yaw quadratic (aerodynamic) drag
    C_c3: float = 0.0  # N m/rad^3, cubic cable stiffness
    C_c2: float = 0.0  # N m/rad^2, quadratic (one-sided) cable stiffness
    k_gy: float = 0.0  # s/rad, gyroscopic torque on pitch per main thrust torque, yaw rate
    b_m_pos: float = 0.0  # rad/s, linear term of the main rotor's load, omega_m >= 0
    b_m_neg: float = 0.0  # rad/s, the same, omega_m < 0
    b_t_pos: float = 0.0  # rad/s, linear term of the tail rotor's load, omega_t >= 0
    b_t_neg: float = 0.0  # rad/s, the same, omega_t < 0
    C_Rm_lin: float = 0.0  # N m s/rad, main rotor's reaction on yaw linear in omega_m

    def __post_init__(self) -> None:
        _validate(self)

    # -- construction -------------------------------------------------------------
    @classmethod
    def preset(cls, name: str = "paper", **overrides: float) -> Parameters:
        """A named preset (``"paper"`` or ``"paper-as-printed"``) with overrides by name."""
        return get_preset(name).with_overrides(**overrides)

    def with_overrides(self, **overrides: float) -> Parameters:
        """A copy with the named parameters replaced; unknown names raise ParameterError."""
        unknown = [k for k in overrides if k not in PARAMETER_NAMES]
        if unknown:
            raise ParameterError(
                f"unknown parameter {unknown[0]!r}; known names: {', '.join(PARAMETER_NAMES)}"
            )
        clean: dict[str, float] = {}
        for key, value in overrides.items():
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise ParameterError(
                    f"parameter {key!r} must be a number, got {type(value).__name__} {value!r}"
                )
            clean[key] = float(value)
        return replace(self, **clean)

    @classmethod
    def from_toml(cls, path: str | Path, table: str = "model") -> Parameters:
        """Read ``[model] preset = ...`` and ``[model.parameters]`` overrides from a TOML file."""
        path = Path(path)
        with path.open("rb") as fh:
            data = tomllib.load(fh)
        section: dict[str, Any] = data.get(table, {})
        if not isinstance(section, dict):
            raise ParameterError(f"{path}: [{table}] must be a table, got {section!r}")
        unknown = [k for k in section if k not in ("preset", "parameters")]
        if unknown:
            raise ParameterError(
                f"{path}: unknown key {unknown[0]!r} in [{table}] (known keys: preset, "
                f"parameters; parameter overrides go in [{table}.parameters])"
            )
        overrides = section.get("parameters", {})
        if not isinstance(overrides, dict):
            raise ParameterError(
                f"{path}: [{table}.parameters] must be a table, got {overrides!r}"
            )
        try:
            preset = get_preset(section.get("preset", "paper"))
        except ParameterError as exc:
            raise ParameterError(f"{path}: [{table}] preset: {exc}") from None
        try:
            return preset.with_overrides(**overrides)
        except ParameterError as exc:
            raise ParameterError(f"{path}: [{table}.parameters]: {exc}") from None

    # -- views ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @property
    def active_terms(self) -> tuple[str, ...]:
        """The structural terms of :data:`STRUCTURAL_TERMS` with a nonzero coefficient."""
        return tuple(name for name, term in STRUCTURAL_TERMS.items()
                     if any(getattr(self, c) != 0.0 for c in term.coefficients))

    @property
    def derived(self) -> dict[str, float]:
        """The derived quantities of :data:`DERIVED_NAMES`, by name."""
        return dict(zip(DERIVED_NAMES, derived_quantities(self), strict=True))

    def to_vector(self) -> np.ndarray:
        """Physical entries then derived quantities, as the compiled kernels expect."""
        raw = [getattr(self, name) for name in PARAMETER_NAMES]
        return np.array(raw + list(derived_quantities(self)), dtype=np.float64)

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> Parameters:
        """Inverse of :meth:`to_vector` (the derived tail is recomputed, not read)."""
        vector = np.asarray(vector, dtype=np.float64)
        if vector.shape != (VECTOR_SIZE,):
            raise ParameterError(
                f"parameter vector must have shape ({VECTOR_SIZE},), got {vector.shape}"
            )
        return cls(**{name: float(v) for name, v in zip(PARAMETER_NAMES, vector, strict=False)})


PARAMETER_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Parameters))


@dataclass(frozen=True)
class StructuralTerm:
    """A named term of the model beyond the paper's (docs/model.md, "Structural terms").

    ``coefficients`` are the parameters whose zero switches the term off (all zero by
    default); ``shape`` the parameters that only shape it (Stribeck velocities);
    ``equation`` the torque it adds, in the notation of Eq. 45.
    """

    name: str
    coefficients: tuple[str, ...]
    shape: tuple[str, ...]
    equation: str
    meaning: str


STRUCTURAL_TERMS: dict[str, StructuralTerm] = {
    term.name: term
    for term in (
        StructuralTerm(
            "stribeck_friction", ("f_spsi", "f_sphi"), ("v_spsi", "v_sphi"),
            "F_i += f_si sgn(v) / (1 + (v / v_si)^2), v = dpsi or dphi",
            "friction that falls from breakaway (f_c + f_s) to Coulomb (f_c) as the axis "
            "speeds up"),
        StructuralTerm(
            "quadratic_drag", ("f_qpsi", "f_qphi"), (),
            "F_i += f_qi v |v|",
            "aerodynamic drag of the beam, growing with the square of its rate"),
        StructuralTerm(
            "cubic_cable", ("C_c3",), (),
            "T_phi += C_c3 (phi - phi_0)^3",
            "a cable that stiffens (C_c3 > 0) or softens (C_c3 < 0) as it winds up"),
        StructuralTerm(
            "asymmetric_cable", ("C_c2",), (),
            "T_phi += C_c2 (phi - phi_0)^2",
            "a cable stiffer on one side of its rest angle than on the other (C_c2 > 0: "
            "stiffer for phi > phi_0)"),
        StructuralTerm(
            "gyroscopic", ("k_gy",), (),
            "T_psi += k_gy (C_Tm l_m Omega_m) dphi cos psi",
            "the main rotor's gyroscopic torque on pitch while the beam turns in yaw"),
        StructuralTerm(
            "linear_thrust", ("b_m_pos", "b_m_neg", "b_t_pos", "b_t_neg"), (),
            "Omega_i = omega_i |omega_i| + b_i+- omega_i",
            "thrust and drag curves with a linear part, asymmetric in the rotor's "
            "direction"),
        StructuralTerm(
            "linear_reaction", ("C_Rm_lin",), (),
            "T_phi += C_Rm_lin omega_m cos psi",
            "a reaction torque of the main rotor on the yaw that grows linearly with its "
            "speed (the Feedback manual's Kc omega_m), beside the paper's C_Rm omega_m^2"),
    )
}

TERM_PARAMETER_NAMES: tuple[str, ...] = tuple(
    name for t in STRUCTURAL_TERMS.values() for name in t.coefficients + t.shape
)

DERIVED_NAMES: tuple[str, ...] = (
    "m_T1",  # kg, Eq. 17
    "l_T1",  # m, Eq. 18 (sign per l_T1_sign)
    "lm_T1",  # kg m, l_T1 * m_T1
    "J1",  # kg m^2, Eq. 19
    "m_T2",  # kg, Eq. 22
    "l_T2",  # m, Eq. 23
    "lm_T2",  # kg m, l_T2 * m_T2
    "J2",  # kg m^2, Eq. 24
    "J3",  # kg m^2, after Eq. 26 (l_h = h)
    "n_m",  # rad/(s^2 V), Eq. 10
    "n_t",  # rad/(s^2 V), Eq. 10
    "a_m",  # 1/s, linear coefficient of Gamma_m, Eq. 11
    "a_t",  # 1/s, linear coefficient of Gamma_t, Eq. 11
)

VECTOR_SIZE = len(PARAMETER_NAMES) + len(DERIVED_NAMES)

UNITS: dict[str, str] = {
    **dict.fromkeys(["k_vm", "k_vt"], "V s/rad"),
    **dict.fromkeys(["R_m", "R_t"], "ohm"),
    **dict.fromkeys(["L_m", "L_t"], "H"),
    **dict.fromkeys(["k_tm", "k_tt"], "N m/A"),
    **dict.fromkeys(["k_um", "k_ut", "l_T1_sign"], "-"),
    **dict.fromkeys(
        ["C_Qm_pos", "C_Qm_neg", "C_Qt", "C_Rt", "C_Rm_pos", "C_Rm_neg"], "N m s^2/rad^2"
    ),
    **dict.fromkeys(["C_Tm_pos", "C_Tm_neg", "C_Tt_pos", "C_Tt_neg"], "N s^2/rad^2"),
    **dict.fromkeys(["f_vm", "f_vt", "f_vpsi", "f_vphi"], "N m s/rad"),
    **dict.fromkeys(["I_m", "I_t"], "kg m^2"),
    **dict.fromkeys(["l_t", "l_m", "l_b", "l_cb", "r_ms", "r_ts", "h"], "m"),
    **dict.fromkeys(["m_tr", "m_mr", "m_cb", "m_t", "m_m", "m_b", "m_ts", "m_ms", "m_h"], "kg"),
    **dict.fromkeys(["f_cpsi", "f_cphi"], "N m"),
    **dict.fromkeys(["k_gt", "k_gm"], "N m s^2/rad"),
    "C_c": "N m/rad",
    **dict.fromkeys(["phi_0", "psi_min", "psi_max", "phi_min", "phi_max"], "rad"),
    "g": "m/s^2",
    "u_max": "V",
    **dict.fromkeys(["f_spsi", "f_sphi"], "N m"),
    **dict.fromkeys(["v_spsi", "v_sphi", "b_m_pos", "b_m_neg", "b_t_pos", "b_t_neg"], "rad/s"),
    **dict.fromkeys(["f_qpsi", "f_qphi"], "N m s^2/rad^2"),
    "C_c3": "N m/rad^3",
    "C_c2": "N m/rad^2",
    "C_Rm_lin": "N m s/rad",
    "k_gy": "s/rad",
}

_POSITIVE = [
    "k_vm",
    "k_vt",
    "R_m",
    "R_t",
    "L_m",
    "L_t",
    "k_tm",
    "k_tt",
    "k_um",
    "k_ut",
    "I_m",
    "I_t",
    "l_t",
    "l_m",
    "l_b",
    "l_cb",
    "r_ms",
    "r_ts",
    "h",
    "m_tr",
    "m_mr",
    "m_cb",
    "m_t",
    "m_m",
    "m_b",
    "m_ts",
    "m_ms",
    "m_h",
    "C_Tm_pos",
    "C_Tm_neg",
    "C_Tt_pos",
    "C_Tt_neg",
    "u_max",
    "v_spsi",
    "v_sphi",
]
_NON_NEGATIVE = [
    "C_Qm_pos",
    "C_Qm_neg",
    "C_Qt",
    "f_vm",
    "f_vt",
    "C_Rt",
    "C_Rm_pos",
    "C_Rm_neg",
    "f_vpsi",
    "f_cpsi",
    "f_vphi",
    "f_cphi",
    "C_c",
    "k_gt",
    "k_gm",
    "g",
    "f_spsi",
    "f_sphi",
    "f_qpsi",
    "f_qphi",
    "b_m_pos",
    "b_m_neg",
    "b_t_pos",
    "b_t_neg",
    "C_Rm_lin",
]


def _validate(p: Parameters) -> None:
    for name in PARAMETER_NAMES:
        value = getattr(p, name)
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
            raise ParameterError(f"parameter {name!r} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ParameterError(f"parameter {name!r} must be finite, got {value!r}")
    broken = _broken_rule(None, p)
    if broken is not None:
        raise ParameterError(broken[1])


def check_parameter_rows(vectors: np.ndarray, what: str = "params") -> None:
    """The rules of :class:`Parameters` on packed vectors (rows of shape (n, VECTOR_SIZE),
    finite), all rows at once: a ParameterError naming the first row and parameter that
    breaks one, or a row whose derived entries disagree with its physical ones."""
    physical = vectors[:, :len(PARAMETER_NAMES)]
    broken = _broken_rule(physical)
    if broken is not None:
        raise ParameterError(f"{what}[{broken[0]}]: {broken[1]}")
    derived = _derived_rows(physical)
    tail = vectors[:, len(PARAMETER_NAMES):]
    off = np.abs(tail - derived) > 1e-12 * np.maximum(np.abs(tail), np.abs(derived))
    if off.any():
        row, j = np.argwhere(off)[0]
        raise ParameterError(
            f"{what}[{row}]: derived entry {DERIVED_NAMES[j]} = {float(tail[row, j])!r} "
            f"disagrees with the physical entries ({float(derived[row, j])!r}); pack "
            "vectors with Parameters.to_vector()")


class _Columns:
    """Parameters by attribute, one array entry per parameter set (for the rules)."""

    def __init__(self, physical: np.ndarray) -> None:
        self.__dict__.update(zip(PARAMETER_NAMES, physical.T, strict=True))


def _derived_rows(physical: np.ndarray) -> np.ndarray:
    """:func:`derived_quantities` of each row of physical entries, (n, len(DERIVED_NAMES))."""
    with np.errstate(all="ignore"):  # float64 arithmetic: inf, never OverflowError
        return np.column_stack(np.broadcast_arrays(*derived_quantities(_Columns(physical))))


def _bound(name: str, positive: bool) -> tuple[Callable, Callable]:
    def ok(c):
        return getattr(c, name) > 0.0 if positive else getattr(c, name) >= 0.0

    def message(c, row: int) -> str:
        return (f"parameter {name!r} must be {'positive' if positive else '>= 0'}, got "
                f"{_value(c, name, row)!r} {UNITS[name]}")

    return ok, message


def _value(c, name: str, row: int) -> float:
    value = getattr(c, name)
    return float(value[row]) if isinstance(value, np.ndarray) else float(value)


#: (ok(c), message(c, row)) of every rule of a physical parameter set, declared once for
#: :class:`Parameters` and a batch's packed vectors: ``c`` has the parameters as
#: attributes, floats (one set) or arrays (one entry per set), and ``ok`` works on both
_RULES: list[tuple[Callable, Callable]] = [
    *(_bound(name, True) for name in _POSITIVE),
    *(_bound(name, False) for name in _NON_NEGATIVE),
    (lambda c: (c.l_T1_sign == 1.0) | (c.l_T1_sign == -1.0),
     lambda c, r: f"parameter 'l_T1_sign' must be +1 or -1, got {_value(c, 'l_T1_sign', r)!r}"),
    (lambda c: (c.psi_min > -math.pi / 2) & (c.psi_min < 0.0) & (c.psi_max > 0.0)
     & (c.psi_max < math.pi / 2),
     lambda c, r: ("pitch stops must satisfy -pi/2 < psi_min < 0 < psi_max < pi/2, got "
                   f"psi_min={_value(c, 'psi_min', r)!r}, psi_max={_value(c, 'psi_max', r)!r}")),
    (lambda c: (c.phi_min < 0.0) & (c.phi_max > 0.0),
     lambda c, r: ("yaw stops must satisfy phi_min < 0 < phi_max, got "
                   f"phi_min={_value(c, 'phi_min', r)!r}, phi_max={_value(c, 'phi_max', r)!r}")),
]


def _broken_rule(physical: np.ndarray | None, one: Parameters | None = None
                 ) -> tuple[int, str] | None:
    """(first row, message) of the first rule (:data:`_RULES`, then finite derived
    quantities) that a row of ``physical`` (n, len(PARAMETER_NAMES)), finite, breaks;
    else None. Or of the single set ``one`` (``physical`` None), evaluated in Python
    floats (fast; as an array only to word a failure)."""
    if one is not None:
        try:
            if all(ok(one) for ok, _ in _RULES) and all(
                    map(math.isfinite, derived_quantities(one))):
                return None
        except (OverflowError, ZeroDivisionError):
            pass
        physical = np.array([[getattr(one, name) for name in PARAMETER_NAMES]])
    c = _Columns(physical)
    for ok, message in _RULES:
        bad = np.flatnonzero(np.logical_not(ok(c)))
        if bad.size:
            return int(bad[0]), message(c, int(bad[0]))
    found = np.argwhere(~np.isfinite(_derived_rows(physical)))
    if found.size:
        row, j = found[0]
        return int(row), (f"the derived {DERIVED_NAMES[j]} is not finite: "
                          f"{_farthest(c, row)} is out of range")
    return None


def _farthest(c: _Columns, row: int) -> str:
    """``name = value unit`` of the parameter of row ``row`` farthest (in orders of
    magnitude) from the ``paper`` preset: the likely culprit of a non-finite result."""
    paper = Parameters.__dataclass_fields__

    def distance(name: str) -> float:
        value, nominal = abs(_value(c, name, row)), abs(float(paper[name].default))
        if value == 0.0 or nominal == 0.0:
            return 0.0
        return abs(math.log10(value) - math.log10(nominal))

    name = max(_POSITIVE + _NON_NEGATIVE, key=distance)
    return f"{name} = {_value(c, name, row)!r} {UNITS[name]}"


def derived_quantities(p: Parameters) -> tuple[float, ...]:
    """Derived quantities in the order of :data:`DERIVED_NAMES`.

    Eq. 17: m_T1; Eq. 18: l_T1 with the sign of ``l_T1_sign`` (erratum 1);
    Eq. 19: J1; Eqs. 22-24: m_T2, l_T2, J2; J3 = m_h h^2 / 3 (erratum 3);
    Eq. 10: n = k_t k_u / (I R); Eq. 11: a = (k_t k_v / R + f_v) / I.
    """
    main_side = p.m_m / 2 + p.m_mr + p.m_ms
    tail_side = p.m_t / 2 + p.m_tr + p.m_ts
    m_T1 = p.m_m + p.m_mr + p.m_ms + p.m_t + p.m_tr + p.m_ts
    l_T1 = p.l_T1_sign * (main_side * p.l_m - tail_side * p.l_t) / m_T1
    J1 = (
        (p.m_t / 3 + p.m_tr + p.m_ts) * p.l_t**2
        + (p.m_m / 3 + p.m_mr + p.m_ms) * p.l_m**2
        + p.m_ts * p.r_ts**2
        + 0.5 * p.m_ms * p.r_ms**2
    )
    m_T2 = p.m_b + p.m_cb
    l_T2 = (p.m_b * p.l_b / 2 + p.m_cb * p.l_cb) / m_T2
    J2 = p.m_b * p.l_b**2 / 3 + p.m_cb * p.l_cb**2
    J3 = p.m_h * p.h**2 / 3
    n_m = p.k_tm * p.k_um / (p.I_m * p.R_m)
    n_t = p.k_tt * p.k_ut / (p.I_t * p.R_t)
    a_m = (p.k_tm * p.k_vm / p.R_m + p.f_vm) / p.I_m
    a_t = (p.k_tt * p.k_vt / p.R_t + p.f_vt) / p.I_t
    return (m_T1, l_T1, l_T1 * m_T1, J1, m_T2, l_T2, l_T2 * m_T2, J2, J3, n_m, n_t, a_m, a_t)


PRESETS: dict[str, Parameters] = {
    "paper": Parameters(),
    "paper-as-printed": Parameters(l_T1_sign=-1.0),
}


def get_preset(name: str) -> Parameters:
    """The preset called ``name``; an unknown name raises ParameterError listing the known ones."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ParameterError(
            f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}"
        ) from None


_DEFAULT_VECTOR = PRESETS["paper"].to_vector()
_DEFAULT_VECTOR.setflags(write=False)


def as_parameter_vector(params: Parameters | np.ndarray | str | None) -> np.ndarray:
    """The packed float64 vector for ``params``: a Parameters, a preset name, a vector or None.

    ``None`` means the ``paper`` preset. A vector is checked for shape and finiteness and
    its derived tail is recomputed, so a hand-edited vector cannot disagree with itself.
    """
    if params is None:
        return _DEFAULT_VECTOR
    if isinstance(params, Parameters):
        return params.to_vector()
    if isinstance(params, str):
        return get_preset(params).to_vector()
    vector = np.asarray(params, dtype=np.float64)
    if vector.shape != (VECTOR_SIZE,):
        raise ParameterError(
            f"params must be a Parameters, a preset name or a vector of {VECTOR_SIZE} floats, "
            f"got an array of shape {vector.shape}"
        )
    return Parameters.from_vector(vector).to_vector()
