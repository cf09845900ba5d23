"""What a controller is in twinrotor: the contract every controller follows.

A controller is a *sampled* object: at each sampling instant t_k = k dt it receives the
time and the measured state x = [psi, phi, dpsi, dphi, omega_m, omega_t] and returns
the commanded voltages [u_m, u_t] (V), which the plant holds constant until t_{k+1}
(zero-order hold) and saturates at +-u_max. It may keep internal state between calls
(integrators, filters), which ``reset()`` clears. Python form::

    class MyController:
        def reset(self) -> None: ...
        def __call__(self, t: float, x: np.ndarray) -> np.ndarray: ...  # shape (2,)

Any such object can be passed to :func:`twinrotor.simulate` (a Python loop around the
compiled plant step) and to the gym environment.

Built-in controllers are also *compiled*: a frozen :class:`ControllerDesign` dataclass
(gains, nominal model) packs into vectors read by the kernel ``controller_step`` of
``twinrotor.control.dispatch``, so the simulator, the batch runner and the gym
environment run them with no Python in the loop. ``design.sampled(reference, dt)``
returns the Python form above, calling that same kernel.

Recipe for a new compiled controller:

1. a module with an ``@njit(cache=True)`` law ``(t, x, ref, gains, p, cstate, dt, diag)
   -> (u_m, u_t, status)``, equation numbers in its docstring; internal state lives in
   ``cstate`` (length ``dispatch.STATE_SIZE``), diagnostics in ``diag``;
2. a new integer kind, an adapter to the common signature in ``dispatch.LAWS`` (what
   ``law_step`` compiles for that kind alone) and one branch in ``dispatch.controller_step``;
3. a frozen dataclass subclassing :class:`ControllerDesign` in ``designs.py`` giving
   ``kind``, ``gains_vector()`` and a name in ``designs.CONTROLLERS``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import ClassVar

import numpy as np

from twinrotor._checks import STATE_NAMES, as_vector
from twinrotor.control.dispatch import DIAG_SIZE, STATE_SIZE, controller_step
from twinrotor.parameters import Parameters
from twinrotor.references import (
    MAX_SINES,
    REANCHOR_STEPS,
    Reference,
    reference_kernel,
    reference_on_grid,
)


class ControllerError(RuntimeError):
    """The controller cannot produce a voltage (for example E(q) singular)."""


STATUS_MESSAGES = {
    1: "E(q) is singular (|cos psi| < 1e-6): the cascade cannot invert Eq. 61",
    2: "cascade-robust's 'segment' is not a whole number of sampling periods dt",
    99: "unknown controller kind",
}


@dataclass(frozen=True)
class ControllerDesign:
    """Base of the compiled controllers: gains plus the nominal model the law uses."""

    params: Parameters = field(default_factory=Parameters)
    kind: ClassVar[int]
    name: ClassVar[str]

    def gains_vector(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def to_table(self) -> dict[str, object]:
        """The design's gains as a config table (``kind`` plus every field but ``params``)."""
        table: dict[str, object] = {"kind": self.name}
        for f in fields(self):
            if f.name != "params":
                value = getattr(self, f.name)
                table[f.name] = list(value) if isinstance(value, tuple) else value
        return table

    def params_vector(self) -> np.ndarray:
        return self.params.to_vector()

    def initial_state(self) -> np.ndarray:
        """Internal state at t = 0 (zeros unless a design says otherwise)."""
        return np.zeros(STATE_SIZE)

    def sampled(self, reference: Reference, dt: float = 1e-3) -> SampledController:
        """The sampled Python form of this controller, tracking ``reference``."""
        return SampledController(self, reference, dt)


class SampledController:
    """(t, measured state) -> voltage, through the compiled ``controller_step`` kernel.

    After each call, ``diagnostics`` holds [omega_m*, omega_t*, gamma_psi, gamma_phi]
    (NaN for laws that have no such signals). Called at t = 0, dt, 2 dt, ... in order
    (as the simulator does), the reference is sampled exactly as the compiled loop
    samples it (``reference_on_grid``), so a run with this object equals the compiled
    run bit for bit; at any other t it is evaluated directly.
    """

    def __init__(self, design: ControllerDesign, reference: Reference, dt: float) -> None:
        self.design = design
        self.reference = reference
        self.dt = float(dt)
        self._gains = design.gains_vector()
        self._params = design.params_vector()
        self._ref_vector = reference.to_vector()
        self._ref = np.empty(6)
        self._phasors = np.empty((2 * MAX_SINES, 4))
        self.diagnostics = np.full(DIAG_SIZE, np.nan)
        self.reset()

    def reset(self) -> None:
        self._cstate = self.design.initial_state().copy()
        self._last_k = -1

    def _sample_reference(self, t: float) -> None:
        k = round(t / self.dt)
        on_grid = k * self.dt == t
        if on_grid and (k == self._last_k + 1 or k % REANCHOR_STEPS == 0):
            reference_on_grid(self.reference.kind, k, self.dt, self._ref_vector,
                              self._phasors, self._ref)
            self._last_k = k
        else:
            reference_kernel(self.reference.kind, t, self._ref_vector, self._ref)
            self._last_k = -2  # the phasors are stale until the next anchor

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        x = as_vector(x, STATE_NAMES, "state")
        t = float(t)
        self._sample_reference(t)
        u_m, u_t, status = controller_step(
            self.design.kind, t, x, self._ref, self._gains, self._params,
            self._cstate, self.dt, self.diagnostics,
        )
        if status:
            raise ControllerError(f"t = {t:.6g} s, psi = {x[0]:.6g} rad: {STATUS_MESSAGES[status]}")
        return np.array([u_m, u_t])
