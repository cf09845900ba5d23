"""The sampled closed loop linearized at an operating point: the poles that move with the gains.

The simulator's loop (``simulation.step``) is, period after period, a map
z_{k+1} = Phi(z_k) of z = (plant state x, the controller's internal state ``cstate``):
the controller reads x(t_k) and the reference, its voltage is saturated at +-u_max and
held over the period while the plant makes ``substeps`` RK4 steps (Eqs. 9, 45). Its
Jacobian J at the plant's trim holding (psi*, phi*) at rest, the reference held there,
is taken by central differences; its eigenvalues z are the closed-loop poles of the
sampled loop, s = ln(z) / dt their continuous-time equivalents. The loop is stable
(locally) iff every |z| < 1.

What the linearization assumes, so that the poles are those of the gains and the plant:
the state is measured exactly (no noise, encoder counts, rate estimator or input delay)
and no disturbance acts. Coulomb friction (Eq. 52) is not differentiable at rest; as in
:mod:`twinrotor.linearize` its coefficients are set to zero in the plant and in the
controller's model (the dead band a linear model cannot represent). cascade-robust's
predictive stage re-plans on a horizon: it is not a differentiable map of one period and
is left out (``horizon = 0``): the poles are those of its law.

The controller's internal state is a vector of slots of which a law uses some. A slot the
map leaves as it is, whatever the state (an unused slot, a constant, a counter: row
``e_i`` of J), or one nothing reads within the period (an accumulator read on a
schedule: column ``e_i``), has the eigenvalue 1 and is decoupled from the loop (J is
block triangular in it), so it is dropped before the eigenvalues are taken; the other
poles are unchanged by this. A memory the law overwrites each period from the state
(the last sample of a difference quotient) has z = 0: a deadbeat mode with no
continuous equivalent, counted in ``deadbeat`` and not listed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numba import njit

from twinrotor.control.base import ControllerDesign
from twinrotor.control.dispatch import DIAG_SIZE, Law, law_step
from twinrotor.linearize import smooth_parameters
from twinrotor.model import layout as P
from twinrotor.model.plant import rk4_step, saturate
from twinrotor.parameters import Parameters, as_parameter_vector
from twinrotor.trim import OperatingPoint, trim

__all__ = [
    "LOCUS_FACTORS",
    "ClosedLoopPoles",
    "closed_loop_jacobian",
    "closed_loop_poles",
    "root_locus",
]

WARM_PERIODS = 20  # controller calls at the point before J is taken (memories, flags)
_REL_STEP = 1e-6
_INERT = 1e-9  # a Jacobian row or column within this of e_i: the slot is decoupled
_DEADBEAT = 1e-6  # |z| below this: a deadbeat mode (faster than any period resolves)
#: the factors a root locus scales its gain by: 0.25x to 4x, three to an octave
LOCUS_FACTORS = tuple(2.0 ** (k / 3) for k in range(-6, 7))


@dataclass(frozen=True)
class ClosedLoopPoles:
    """Closed-loop poles of the sampled loop at ``point``, sorted by the real part of s."""

    z: np.ndarray  # poles of the sampled loop (complex)
    s: np.ndarray  # their continuous equivalents ln(z) / dt, 1/s
    dt: float  # controller period, s
    deadbeat: int  # modes with z = 0, not in z or s
    point: OperatingPoint

    @property
    def stable(self) -> bool:
        """Every pole strictly inside the unit circle."""
        return bool(np.all(np.abs(self.z) < 1.0))

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.z))) if len(self.z) else 0.0


@njit(cache=True, error_model="numpy")
def _period(law, t, x, ref, gains, model, cstate, plant, dt, substeps, diag, work):
    """One period in place on (x, cstate): the law at t, then (substeps > 0) the voltage
    saturated and held over ``substeps`` RK4 steps. Returns (u_m, u_t, status) before
    saturation. Compiled for ``law``'s kind alone (``dispatch.law_step``)."""
    u_m, u_t, status = law_step(law, t, x, ref, gains, model, cstate, dt, diag)
    if status == 0 and substeps > 0:
        v_m, v_t = saturate(u_m, plant[P.u_max]), saturate(u_t, plant[P.u_max])
        h = dt / substeps
        for _ in range(substeps):
            rk4_step(x, v_m, v_t, plant, 0.0, 0.0, h, work)
    return u_m, u_t, status


class _Loop:
    """One period of the sampled loop as a map of z = (x, cstate)."""

    def __init__(self, design: ControllerDesign, plant: np.ndarray, ref: np.ndarray,
                 dt: float, substeps: int) -> None:  # fmt: skip
        self.law = Law(design.kind)
        self.gains = design.gains_vector()
        self.model = smooth_parameters(design.params_vector())
        self.plant = plant
        self.ref = ref
        self.dt, self.substeps = dt, substeps
        self.diag = np.empty(DIAG_SIZE)
        self.work = np.zeros((5, 6))

    def _run(self, k: int, x: np.ndarray, cstate: np.ndarray, substeps: int):
        u_m, u_t, status = _period(self.law, k * self.dt, x, self.ref, self.gains,
                                   self.model, cstate, self.plant, self.dt, substeps,
                                   self.diag, self.work)  # fmt: skip
        if status:
            raise ValueError(f"the controller stopped at the operating point (status {status})")
        return u_m, u_t

    def command(self, k: int, x: np.ndarray, cstate: np.ndarray) -> tuple[float, float]:
        """The law's voltage at period k (updating cstate), the plant not advanced."""
        return self._run(k, x, cstate, 0)

    def step(self, k: int, z: np.ndarray) -> np.ndarray:
        """One period from z = (x, cstate): the new z (z itself is left as it is)."""
        x, cstate = z[:6].copy(), z[6:].copy()
        self._run(k, x, cstate, self.substeps)
        return np.concatenate([x, cstate])


def _linearizable(design: ControllerDesign) -> ControllerDesign:
    if getattr(design, "horizon", 0.0):  # cascade-robust: its law, without the planner
        return dataclasses.replace(design, horizon=0.0)
    return design


def closed_loop_jacobian(
    design: ControllerDesign,
    psi: float,
    phi: float,
    plant: Parameters | np.ndarray | str | None = None,
    dt: float = 1e-3,
    substeps: int = 1,
) -> tuple[np.ndarray, np.ndarray, OperatingPoint]:
    """(J, slots, point): the Jacobian of one period of the loop in (x, the kept slots),
    ``plant`` by default the design's own model.

    ``slots`` are the indices of ``cstate`` kept (the others are inert, see the module
    docstring); ``point`` is the plant's trim at (psi, phi). Raises ValueError (TrimError)
    when the point cannot be trimmed, or when the controller's voltage is saturated there.
    """
    if not isinstance(design, ControllerDesign):
        raise TypeError(f"design must be a compiled controller design (a ControllerDesign of "
                        f"twinrotor.control.designs), got {type(design).__name__}")
    if not (isinstance(dt, int | float) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    design = _linearizable(design)
    plant_vec = as_parameter_vector(design.params if plant is None else plant)
    point = trim(psi, phi, plant_vec)
    p = smooth_parameters(plant_vec)
    ref = np.array([psi, phi, 0.0, 0.0, 0.0, 0.0])
    loop = _Loop(design, p, ref, float(dt), int(substeps))
    x0 = point.state.astype(float)
    cstate = design.initial_state().astype(float).copy()
    for k in range(WARM_PERIODS):  # the plant held at the point: memories see it at rest
        u = loop.command(k, x0.copy(), cstate)
    u_max = p[P.u_max]
    if max(abs(u[0]), abs(u[1])) >= u_max:
        raise ValueError(f"the controller's voltage ({u[0]:.3g}, {u[1]:.3g}) V is saturated "
                         f"at ψ = {psi:.4g}, φ = {phi:.4g} rad: the loop is not linear there")
    z0 = np.concatenate([x0, cstate])
    n = len(z0)
    h = _REL_STEP * np.maximum(1.0, np.abs(z0))
    J = np.empty((n, n))
    for i in range(n):
        zp, zm = z0.copy(), z0.copy()
        zp[i] += h[i]
        zm[i] -= h[i]
        J[:, i] = (loop.step(WARM_PERIODS, zp) - loop.step(WARM_PERIODS, zm)) / (2.0 * h[i])
    keep = list(range(n))
    while True:  # drop decoupled slots until none is left (each drop is exact)
        sub = J[np.ix_(keep, keep)]
        eye = np.eye(len(keep))
        decoupled = [j for j in range(6, len(keep))
                     if np.allclose(sub[j], eye[j], rtol=0.0, atol=_INERT)
                     or np.allclose(sub[:, j], eye[:, j], rtol=0.0, atol=_INERT)]  # fmt: skip
        if not decoupled:
            break
        keep = [i for j, i in enumerate(keep) if j not in set(decoupled)]
    kept = np.array(keep)
    return J[np.ix_(kept, kept)], kept[kept >= 6] - 6, point


def closed_loop_poles(
    design: ControllerDesign,
    psi: float,
    phi: float,
    plant: Parameters | np.ndarray | str | None = None,
    dt: float = 1e-3,
    substeps: int = 1,
) -> ClosedLoopPoles:
    """Closed-loop poles of ``design`` on ``plant`` (default: the design's own model) at
    the trim holding (psi, phi), sampled every ``dt`` s. See the module docstring."""
    J, _, point = closed_loop_jacobian(design, psi, phi, plant, dt, substeps)
    z = np.linalg.eigvals(J)
    live = np.abs(z) > _DEADBEAT
    z = z[live]
    s = np.log(z.astype(complex)) / dt
    order = np.lexsort((s.imag, s.real))
    return ClosedLoopPoles(z[order], s[order], float(dt), int(np.sum(~live)), point)


def root_locus(
    design: ControllerDesign,
    gain: str,
    index: int | None,
    psi: float,
    phi: float,
    plant: Parameters | np.ndarray | str | None = None,
    dt: float = 1e-3,
    substeps: int = 1,
    factors: tuple[float, ...] = LOCUS_FACTORS,
) -> list[tuple[float, ClosedLoopPoles | str]]:
    """The closed-loop poles as one gain is scaled: for each factor f, ``design`` with the
    setting ``gain`` (component ``index`` of a pitch/yaw pair, or a scalar with None)
    multiplied by f, linearized as :func:`closed_loop_poles` does. A factor whose design is
    refused, cannot be trimmed or saturates gives the message instead of poles (a locus
    may leave the linear region at its ends)."""
    value = getattr(design, gain, None)
    if value is None or isinstance(value, bool):
        raise ValueError(f"{type(design).__name__} has no numeric setting {gain!r}")
    pair = isinstance(value, tuple | list)
    if pair != (index is not None) or (pair and index not in (0, 1)):
        need = "a pair: index must be 0 or 1" if pair else "a scalar: index must be None"
        raise ValueError(f"{gain!r} is {need}, got {index!r}")
    out: list[tuple[float, ClosedLoopPoles | str]] = []
    for f in factors:
        if pair:
            scaled = list(value)
            scaled[index] = value[index] * f
            new = tuple(scaled)
        else:
            new = value * f
        try:
            moved = dataclasses.replace(design, **{gain: new})
            out.append((f, closed_loop_poles(moved, psi, phi, plant, dt, substeps)))
        except (ValueError, RuntimeError) as exc:
            out.append((f, str(exc)))
    return out
