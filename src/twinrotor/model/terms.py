"""Public NumPy views of the model terms, for people who design their own controllers.

Each function checks its input, converts ``params`` (a Parameters, a preset name, a
packed vector, or None for the ``paper`` preset) and calls the compiled kernel of
``electrical``, ``mechanical`` or ``plant``: there is no second copy of the physics here.
"""

from __future__ import annotations

import math

import numpy as np

from twinrotor._checks import STATE_NAMES, VOLTAGE_NAMES, as_vector
from twinrotor.model import electrical as _el
from twinrotor.model import layout as P
from twinrotor.model import mechanical as _mech
from twinrotor.model import plant as _plant
from twinrotor.parameters import Parameters, as_parameter_vector

ParamsLike = Parameters | np.ndarray | str | None

__all__ = [
    "coriolis_matrix",
    "dynamics",
    "friction_vector",
    "gamma_vector",
    "gravity_vector",
    "input_matrix",
    "mass_matrix",
    "n_matrix",
    "torque_vector",
]


def dynamics(
    state: np.ndarray,
    voltage: np.ndarray,
    params: ParamsLike = None,
    *,
    torque: np.ndarray | None = None,
) -> np.ndarray:
    """State derivative dx/dt (Eqs. 9 and 45), x = [psi, phi, dpsi, dphi, omega_m, omega_t].

    ``voltage`` = [u_m, u_t] in V is saturated at +-u_max; ``torque`` is an optional
    disturbance [tau_psi, tau_phi] in N m. The mechanical stops act as resting contacts
    (see :mod:`twinrotor.model.plant`).
    """
    x = as_vector(state, STATE_NAMES, "state")
    u = as_vector(voltage, VOLTAGE_NAMES, "voltage")
    tau = np.zeros(2) if torque is None else as_vector(torque, ("tau_psi", "tau_phi"), "torque")
    out = np.empty(6)
    _plant.plant_rhs(x, u[0], u[1], as_parameter_vector(params), tau[0], tau[1], out)
    return out


def mass_matrix(q: np.ndarray, params: ParamsLike = None) -> np.ndarray:
    """Inertia matrix M(q) of Eq. 46 (kg m^2), q = [psi, phi]."""
    psi = as_vector(q, ("psi", "phi"), "q")[0]
    m11, m12, m22 = _mech.mass_matrix(math.sin(psi), math.cos(psi), as_parameter_vector(params))
    return np.array([[m11, m12], [m12, m22]])


def coriolis_matrix(q: np.ndarray, dq: np.ndarray, params: ParamsLike = None) -> np.ndarray:
    """C(q, q_dot) of Eq. 47 (kg m^2/s), as printed in the paper."""
    psi = as_vector(q, ("psi", "phi"), "q")[0]
    dpsi, dphi = as_vector(dq, ("dpsi", "dphi"), "dq")
    p = as_parameter_vector(params)
    c11, c12, c21, c22 = _mech.coriolis_matrix(math.sin(psi), math.cos(psi), dpsi, dphi, p)
    return np.array([[c11, c12], [c21, c22]])


def input_matrix(q: np.ndarray, omega: np.ndarray, params: ParamsLike = None) -> np.ndarray:
    """E(q) of Eq. 48 (N m s^2/rad^2), coefficients chosen by the signs of omega."""
    psi = as_vector(q, ("psi", "phi"), "q")[0]
    w = as_vector(omega, ("omega_m", "omega_t"), "omega")
    e = _mech.input_matrix(math.cos(psi), w[0] >= 0.0, w[1] >= 0.0, as_parameter_vector(params))
    return np.array([[e[0], e[1]], [e[2], e[3]]])


def gravity_vector(q: np.ndarray, params: ParamsLike = None) -> np.ndarray:
    """G(q) of Eq. 51 (N m)."""
    psi = as_vector(q, ("psi", "phi"), "q")[0]
    p = as_parameter_vector(params)
    return np.array([_mech.gravity_torque(math.sin(psi), math.cos(psi), p), 0.0])


def friction_vector(dq: np.ndarray, params: ParamsLike = None) -> np.ndarray:
    """F(q_dot) of Eq. 52 (N m): viscous plus Coulomb friction."""
    dpsi, dphi = as_vector(dq, ("dpsi", "dphi"), "dq")
    return np.array(_mech.friction_torque(dpsi, dphi, as_parameter_vector(params)))


def torque_vector(q: np.ndarray, domega: np.ndarray, params: ParamsLike = None,
                  omega_m: float = 0.0) -> np.ndarray:
    """T(q, omega, omega_dot) of Eq. 53 (N m): cable torque minus the rotor reaction
    torques; ``omega_m`` (rad/s) matters only with the structural linear reaction."""
    psi, phi = as_vector(q, ("psi", "phi"), "q")
    dw = as_vector(domega, ("domega_m", "domega_t"), "domega")
    return np.array(
        _mech.cable_and_reaction_torque(
            math.cos(psi), phi, float(omega_m), dw[0], dw[1], as_parameter_vector(params)
        )
    )


def n_matrix(params: ParamsLike = None) -> np.ndarray:
    """N = diag(n_m, n_t) of Eq. 10, in rad/(s^2 V)."""
    p = as_parameter_vector(params)
    return np.diag([p[P.n_m], p[P.n_t]])


def gamma_vector(omega: np.ndarray, params: ParamsLike = None) -> np.ndarray:
    """Gamma(omega) of Eq. 11 in rad/s^2."""
    w = as_vector(omega, ("omega_m", "omega_t"), "omega")
    return np.array(_el.gamma_terms(w[0], w[1], as_parameter_vector(params)))
