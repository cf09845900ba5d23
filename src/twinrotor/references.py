"""Reference trajectories q*(t) with analytic first and second derivatives.

Every reference packs into a float64 vector read by one compiled kernel,
``reference_kernel(kind, t, vector, out)``, which writes
``out = [psi*, phi*, dpsi*, dphi*, ddpsi*, ddphi*]``.

Kinds:

* ``MULTISINE``: per axis, q*(t) = offset + sum_i a_i sin(w_i t + phase_i), up to
  :data:`MAX_SINES` terms. The paper's reference (Eqs. 65-68) and constants are special
  cases.
* ``STEP``: per axis, a C2-smooth step from ``start`` to ``end`` beginning at ``t0`` and
  lasting ``rise`` seconds (quintic "smootherstep", so q_ddot* exists and is continuous).

Adding a kind: give it a new integer, a branch in ``reference_kernel`` and a frozen
dataclass below with ``kind``, ``to_vector()`` and a docstring naming its equation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np

from twinrotor._schema import key
from twinrotor.model.jit import leaf_kernel

__all__ = [
    "MAX_SINES",
    "VECTOR_SIZE",
    "ConstantReference",
    "MultisineReference",
    "PaperReference",
    "Reference",
    "StepReference",
]

MULTISINE = 0
STEP = 1
MAX_SINES = 8
_AXIS = 2 + 3 * MAX_SINES  # offset, count, then (amplitude, frequency, phase) triples
VECTOR_SIZE = 2 * _AXIS


@leaf_kernel
def _multisine_axis(t: float, v, base: int) -> tuple[float, float, float]:
    q, dq, ddq = v[base], 0.0, 0.0
    for i in range(int(v[base + 1])):
        a = v[base + 2 + 3 * i]
        w = v[base + 3 + 3 * i]
        ph = v[base + 4 + 3 * i]
        s, c = math.sin(w * t + ph), math.cos(w * t + ph)
        q += a * s
        dq += a * w * c
        ddq -= a * w * w * s
    return q, dq, ddq


@leaf_kernel
def _step_axis(t: float, v, base: int) -> tuple[float, float, float]:
    start, end, t0, rise = v[base], v[base + 1], v[base + 2], v[base + 3]
    tau = (t - t0) / rise
    if tau <= 0.0:
        return start, 0.0, 0.0
    if tau >= 1.0:
        return end, 0.0, 0.0
    span = end - start
    s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau * tau * (1.0 - tau) ** 2 / rise
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (rise * rise)
    return start + span * s, span * ds, span * dds


@leaf_kernel
def reference_kernel(kind: int, t: float, v, out) -> None:
    """Write [q*, dq*, ddq*] at time t (s) for the packed reference ``v`` into ``out``."""
    if kind == MULTISINE:
        a = _multisine_axis(t, v, 0)
        b = _multisine_axis(t, v, _AXIS)
    else:
        a = _step_axis(t, v, 0)
        b = _step_axis(t, v, _AXIS)
    out[0], out[2], out[4] = a
    out[1], out[3], out[5] = b


REANCHOR_STEPS = 1024  # exact sin/cos every this many samples, rotations in between


@leaf_kernel
def reference_on_grid(kind: int, k: int, dt: float, v, phasors, out) -> None:
    """``reference_kernel`` at t = k dt, for k = 0, 1, 2, ... called in order.

    For a multisine each term's (sin, cos) is advanced by one rotation through the
    angle w dt instead of being evaluated (two multiplications and an addition instead
    of two transcendental calls), and evaluated exactly every ``REANCHOR_STEPS`` samples:
    the rotations' round-off stays below ~1e-13 rad. ``phasors`` is a scratch array of
    shape (2 * MAX_SINES, 4) owned by the caller. Other kinds call ``reference_kernel``.
    """
    if kind != MULTISINE:
        reference_kernel(kind, k * dt, v, out)
        return
    t = k * dt
    anchor = k % REANCHOR_STEPS == 0
    for axis in range(2):
        base = axis * _AXIS
        q, dq, ddq = v[base], 0.0, 0.0
        for i in range(int(v[base + 1])):
            a = v[base + 2 + 3 * i]
            w = v[base + 3 + 3 * i]
            j = axis * MAX_SINES + i  # 2-D indexing: a row view would cost a refcount pair
            if anchor:
                phasors[j, 0] = math.sin(w * t + v[base + 4 + 3 * i])
                phasors[j, 1] = math.cos(w * t + v[base + 4 + 3 * i])
                phasors[j, 2] = math.sin(w * dt)
                phasors[j, 3] = math.cos(w * dt)
            s, c = phasors[j, 0], phasors[j, 1]
            q += a * s
            dq += a * w * c
            ddq -= a * w * w * s
            phasors[j, 0] = s * phasors[j, 3] + c * phasors[j, 2]
            phasors[j, 1] = c * phasors[j, 3] - s * phasors[j, 2]
        out[axis], out[2 + axis], out[4 + axis] = q, dq, ddq


class Reference:
    """Base of the reference dataclasses: evaluation from Python through the kernel."""

    kind: int

    def to_vector(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def evaluate(self, t: float | np.ndarray) -> np.ndarray:
        """Array of shape (..., 6): [psi*, phi*, dpsi*, dphi*, ddpsi*, ddphi*] at times t."""
        times = np.atleast_1d(np.asarray(t, dtype=np.float64))
        v = self.to_vector()
        out = np.empty((times.size, 6))
        for i, ti in enumerate(times.ravel()):
            reference_kernel(self.kind, ti, v, out[i])
        return out.reshape(*np.shape(t), 6)


Sine = tuple[float, float, float]


def _check_sines(sines: Sequence[Sequence[float]], axis: str) -> tuple[Sine, ...]:
    if len(sines) > MAX_SINES:
        raise ValueError(f"{axis}: at most {MAX_SINES} sine terms, got {len(sines)}")
    out = []
    for i, term in enumerate(sines):
        if len(term) not in (2, 3):
            raise ValueError(
                f"{axis} term {i}: expected [amplitude, frequency] or "
                f"[amplitude, frequency, phase], got {list(term)!r}"
            )
        values = [float(x) for x in term] + ([0.0] if len(term) == 2 else [])
        if not all(math.isfinite(x) for x in values):
            raise ValueError(f"{axis} term {i} must be finite, got {list(term)!r}")
        out.append(tuple(values))
    return tuple(out)


@dataclass(frozen=True)
class MultisineReference(Reference):
    """q*(t) = offset + sum a sin(w t + phase) per axis; terms are (a rad, w rad/s, phase rad)."""

    psi_offset: Annotated[float, key("pitch offset", "rad")] = 0.0
    phi_offset: Annotated[float, key("yaw offset", "rad")] = 0.0
    psi_sines: Annotated[tuple[tuple[float, ...], ...], key(
        f"pitch terms [amplitude rad, frequency rad/s, phase rad (optional)], at most "
        f"{MAX_SINES}")] = field(default=())
    phi_sines: Annotated[tuple[tuple[float, ...], ...], key(
        "yaw terms, as psi_sines")] = field(default=())
    kind: int = field(default=MULTISINE, init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "psi_sines", _check_sines(self.psi_sines, "psi_sines"))
        object.__setattr__(self, "phi_sines", _check_sines(self.phi_sines, "phi_sines"))
        for name in ("psi_offset", "phi_offset"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")

    def to_vector(self) -> np.ndarray:
        v = np.zeros(VECTOR_SIZE)
        for base, offset, sines in (
            (0, self.psi_offset, self.psi_sines),
            (_AXIS, self.phi_offset, self.phi_sines),
        ):
            v[base] = offset
            v[base + 1] = len(sines)
            for i, term in enumerate(sines):
                v[base + 2 + 3 * i : base + 5 + 3 * i] = term
        return v


def PaperReference() -> MultisineReference:
    """The reference of Eqs. 65-68.

    psi* = 0.4 + 0.1 (2 sin(0.0785 t) + sin(0.0157 t)),
    phi* = 0.8 sin(0.157 t) + 0.3 (sin(0.0785 t) + sin(0.0157 t)).
    """
    return MultisineReference(
        psi_offset=0.4,
        psi_sines=((0.2, 0.0785, 0.0), (0.1, 0.0157, 0.0)),
        phi_sines=((0.8, 0.157, 0.0), (0.3, 0.0785, 0.0), (0.3, 0.0157, 0.0)),
    )


def ConstantReference(psi: float = 0.0, phi: float = 0.0) -> MultisineReference:
    """A constant set point (psi, phi) in rad."""
    return MultisineReference(psi_offset=float(psi), phi_offset=float(phi))


@dataclass(frozen=True)
class StepReference(Reference):
    """Smoothed steps per axis: from ``*_start`` to ``*_end`` (rad), starting at ``*_time``
    (s), rising over ``*_rise`` seconds along the quintic 10 s^3 - 15 s^4 + 6 s^5."""

    psi_start: Annotated[float, key("pitch before the step", "rad")] = 0.0
    psi_end: Annotated[float, key("pitch after the step", "rad")] = 0.0
    psi_time: Annotated[float, key("start of the pitch step", "s")] = 0.0
    psi_rise: Annotated[float, key("rise time of the pitch step", "s", gt=0)] = 1.0
    phi_start: Annotated[float, key("yaw before the step", "rad")] = 0.0
    phi_end: Annotated[float, key("yaw after the step", "rad")] = 0.0
    phi_time: Annotated[float, key("start of the yaw step", "s")] = 0.0
    phi_rise: Annotated[float, key("rise time of the yaw step", "s", gt=0)] = 1.0
    kind: int = field(default=STEP, init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("psi_rise", "phi_rise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive, got {value!r}")

    def to_vector(self) -> np.ndarray:
        v = np.zeros(VECTOR_SIZE)
        v[0:4] = (self.psi_start, self.psi_end, self.psi_time, self.psi_rise)
        v[_AXIS : _AXIS + 4] = (self.phi_start, self.phi_end, self.phi_time, self.phi_rise)
        return v
