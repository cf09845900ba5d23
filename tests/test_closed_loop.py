"""Closed-loop poles of the sampled loop, checked against what closed_loop.py does not use:
python-control's zero-order-hold discretization of ``linearize`` and the nonlinear
simulator."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twinrotor import Parameters, simulate
from twinrotor.closed_loop import (
    LOCUS_FACTORS,
    closed_loop_jacobian,
    closed_loop_poles,
    root_locus,
)
from twinrotor.control.designs import CascadeController, LqrController, PidController
from twinrotor.linearize import linearize
from twinrotor.references import ConstantReference

PSI, PHI, DT = 0.2, 0.3, 1e-3


def _smooth_plant() -> Parameters:
    """The paper's plant without Coulomb and Stribeck friction: the linearization zeroes
    them at rest, so the nonlinear runs compared with it must not have them either."""
    return Parameters().with_overrides(f_cpsi=0.0, f_cphi=0.0, f_spsi=0.0, f_sphi=0.0)


def _sorted(z: np.ndarray) -> np.ndarray:
    return z[np.lexsort((np.round(z.imag, 9), np.round(z.real, 9)))]


def _zoh_poles(design: CascadeController, plant: Parameters) -> np.ndarray:
    """The cascade has no internal state: J = Ad + Bd K, Ad, Bd the exact ZOH of the
    plant's (A, B) (python-control) and K the law's gain from its sampled Python form."""
    point_sys = linearize(PSI, PHI, plant, outputs="full", dt=DT)
    Ad, Bd = np.asarray(point_sys.A), np.asarray(point_sys.B)
    from twinrotor.trim import trim

    x0 = trim(PSI, PHI, plant).state
    ctrl = design.sampled(ConstantReference(PSI, PHI), DT)
    K = np.empty((2, 6))
    for i in range(6):
        h = 1e-6 * max(1.0, abs(x0[i]))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        K[:, i] = (ctrl(0.0, xp) - ctrl(0.0, xm)) / (2 * h)
    return np.linalg.eigvals(Ad + Bd @ K)


def test_cascade_poles_equal_the_zoh_discretization_of_the_linearized_plant():
    plant = _smooth_plant()
    design = CascadeController(params=plant)
    got = closed_loop_poles(design, PSI, PHI, plant, DT)
    assert got.deadbeat == 0 and len(got.z) == 6
    np.testing.assert_allclose(_sorted(got.z), _sorted(_zoh_poles(design, plant)), atol=1e-7)
    assert got.stable


def test_the_root_locus_is_the_zoh_poles_of_each_scaled_gain():
    """K_P^m yaw scaled 0.25x to 4x: each entry is the ZOH reference of that design, and
    the locus moves (its poles at 4x are not those at 0.25x)."""
    plant = _smooth_plant()
    design = CascadeController(params=plant)
    locus = root_locus(design, "kp_m", 1, PSI, PHI, plant, DT, factors=(0.25, 1.0, 4.0))
    assert [f for f, _ in locus] == [0.25, 1.0, 4.0]
    for f, poles in locus:
        scaled = dataclasses.replace(design, kp_m=(design.kp_m[0], design.kp_m[1] * f))
        np.testing.assert_allclose(_sorted(poles.z), _sorted(_zoh_poles(scaled, plant)),
                                   atol=1e-7)  # fmt: skip
    assert np.max(np.abs(_sorted(locus[0][1].z) - _sorted(locus[2][1].z))) > 1e-3
    assert LOCUS_FACTORS[0] == 0.25 and LOCUS_FACTORS[-1] == 4.0 and 1.0 in LOCUS_FACTORS


def test_a_root_locus_names_a_gain_it_cannot_scale():
    design = CascadeController()
    with pytest.raises(ValueError, match="no numeric setting 'nothing'"):
        root_locus(design, "nothing", 0, PSI, PHI)
    with pytest.raises(ValueError, match="index must be 0 or 1"):
        root_locus(design, "kp_m", None, PSI, PHI)


@pytest.mark.parametrize("design_cls", [LqrController, PidController])
def test_linear_prediction_matches_the_nonlinear_simulator(design_cls):
    """A small rate and rotor-speed offset from the trim, run by ``simulate``: its deviation
    from the run without it follows J^k dz to second order in the offset (halving the
    offset quarters the gap). Larger offsets take the tail rotor through zero speed, where
    its thrust coefficient switches (Eq. 18): no linearization holds across that."""
    plant = _smooth_plant()
    design = design_cls(params=plant)
    J, slots, point = closed_loop_jacobian(design, PSI, PHI, plant, DT)
    n_steps = 1500

    def run(dx: np.ndarray) -> np.ndarray:
        init = dict(zip(("psi", "phi", "dpsi", "dphi", "omega_m", "omega_t"),
                        (point.state + dx).tolist(), strict=True))  # fmt: skip
        result = simulate({
            "model": {"parameters": plant.to_dict()},
            "controller": design.to_table() | {"parameters": plant.to_dict()},
            "reference": {"kind": "constant", "psi": PSI, "phi": PHI},
            "simulation": {"duration": n_steps * DT, "dt": DT},
            "initial": init,
        })  # fmt: skip
        return np.column_stack([result[k] for k in init])

    base = run(np.zeros(6))  # the deviation is taken from this run, not from the trim

    def gap(scale: float) -> tuple[float, float]:
        """(largest |nonlinear - linear| deviation, largest nonlinear deviation)."""
        dx = scale * np.array([0.0, 0.0, 0.02, -0.03, 2.0, -3.0])
        states = run(dx)
        dz = np.concatenate([dx, np.zeros(len(slots))])
        worst = peak = 0.0
        for k in range(n_steps):
            deviation = states[k] - base[k]
            worst = max(worst, float(np.max(np.abs(deviation - dz[:6]))))
            peak = max(peak, float(np.max(np.abs(deviation))))
            dz = J @ dz
        return worst, peak

    (big, peak), (small, _) = gap(0.1), gap(0.05)
    assert big < 0.01 * peak  # measured: 0.55 % (LQR), 0.14 % (PID)
    assert small < 0.3 * big  # second order in the offset: the linear part is exact


def test_a_gain_moves_the_poles_and_a_long_period_destabilizes():
    plant = Parameters()
    base = closed_loop_poles(CascadeController(), PSI, PHI, plant, DT)
    stiffer = closed_loop_poles(
        dataclasses.replace(CascadeController(), kp_m=(8.0, 6.0)), PSI, PHI, plant, DT
    )
    assert not np.allclose(_sorted(base.s), _sorted(stiffer.s), atol=1e-3)
    slow = closed_loop_poles(CascadeController(), PSI, PHI, plant, 0.5)
    assert base.stable and not slow.stable and slow.spectral_radius > 1.0


def test_bad_points_and_periods_are_refused_by_name():
    with pytest.raises(ValueError, match="dt"):
        closed_loop_poles(CascadeController(), PSI, PHI, None, 0.0)
    with pytest.raises(ValueError, match="substeps"):
        closed_loop_poles(CascadeController(), PSI, PHI, None, DT, substeps=0)
    with pytest.raises(ValueError, match="stop"):
        closed_loop_poles(CascadeController(), 3.0, PHI, None, DT)
    with pytest.raises(TypeError, match="ControllerDesign"):
        closed_loop_poles(lambda t, x: (0.0, 0.0), PSI, PHI, None, DT)
