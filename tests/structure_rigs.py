"""A family of test rigs whose *structure* differs from the paper's model.

Each rig is the ``paper`` preset with some of the model's structural terms switched on
(``twinrotor.parameters.STRUCTURAL_TERMS``, docs/model.md): each term alone, the
friction and cable terms together, all of them together, and a cable with an offset rest
angle. The magnitudes are of the size published TRMS models report for a 33-220 against
the paper's own coefficients: a breakaway friction about twice the Coulomb one, a beam drag
comparable to the viscous friction at 1 rad/s, a cable whose cubic part equals about half
the linear one at 1 rad (and one whose quadratic, one-sided part is a quarter of it), the
Feedback manual's gyroscopic coefficient, rotor loads whose linear part is 10-25 % of
omega^2 at the speeds that hold the paper's reference, and a linear reaction of the main
rotor on the yaw of the Feedback manual's size (equal to the paper's C_Rm omega^2 at
260 rad/s, so that the reaction there is twice the paper's).

Tests and benchmarks take a rig by name (``rig("cubic_cable")``) or iterate ``RIGS``;
``TERMS_OF`` says which terms each rig has, so a structure selection can be scored.
"""

from __future__ import annotations

from twinrotor.parameters import Parameters

# the coefficients of each term on the rigs (the Stribeck velocities keep their defaults)
TERM_VALUES: dict[str, dict[str, float]] = {
    "stribeck_friction": {"f_spsi": 1.0e-3, "f_sphi": 6.0e-4},
    "quadratic_drag": {"f_qpsi": 2.0e-3, "f_qphi": 0.02},
    "cubic_cable": {"C_c3": 0.008},
    "asymmetric_cable": {"C_c2": 0.004},
    "gyroscopic": {"k_gy": 0.2},
    "linear_thrust": {"b_m_pos": 30.0, "b_m_neg": 15.0, "b_t_pos": 60.0, "b_t_neg": 40.0},
    "linear_reaction": {"C_Rm_lin": 1.2e-4},
}

TERMS_OF: dict[str, tuple[str, ...]] = {
    **{name: (name,) for name in TERM_VALUES},
    "friction_and_cable": ("stribeck_friction", "quadratic_drag", "cubic_cable"),
    "rotor_terms": ("gyroscopic", "linear_thrust"),
    "all_terms": tuple(TERM_VALUES),
}

# extra overrides that are not structural terms (the cable's offset rest angle)
_EXTRA: dict[str, dict[str, float]] = {"cable_offset": {"phi_0": 0.15, "C_c3": 0.008}}
TERMS_OF["cable_offset"] = ("cubic_cable",)


def overrides(name: str) -> dict[str, float]:
    """The parameter overrides of rig ``name`` (relative to the ``paper`` preset)."""
    if name not in TERMS_OF:
        raise KeyError(f"unknown rig {name!r}; known rigs: {', '.join(TERMS_OF)}")
    if name in _EXTRA:
        return dict(_EXTRA[name])
    out: dict[str, float] = {}
    for term in TERMS_OF[name]:
        out.update(TERM_VALUES[term])
    return out


def rig(name: str, base: Parameters | None = None) -> Parameters:
    """The parameter set of rig ``name`` (``base``, default the ``paper`` preset, with the
    rig's terms on)."""
    return (base or Parameters()).with_overrides(**overrides(name))


RIGS: tuple[str, ...] = tuple(TERMS_OF)
