"""identify.fit.replay, the voltage replay that identification and the optimal-voltage
benchmark use, against ``simulate`` with a program controller (an independent path: the
config, the design object and the one-run kernel)."""

from __future__ import annotations

import types

import numpy as np

import twinrotor as tr
from twinrotor.control.designs import ProgramController
from twinrotor.identify.fit import replay
from twinrotor.parameters import Parameters

STEPS = 2000  # 2 s at 1 ms


def _voltages() -> np.ndarray:
    t = np.arange(STEPS + 1) * 1e-3
    return np.column_stack([1.2 + 0.4 * np.sin(3.0 * t), 0.3 * np.cos(5.0 * t)])


def _simulated(torque_psi: float, torque_phi: float) -> np.ndarray:
    cfg = {"simulation": {"duration": STEPS * 1e-3, "dt": 1e-3},
           "disturbance": {"torque_psi": torque_psi, "torque_phi": torque_phi}}
    return tr.simulate(cfg, controller=ProgramController(schedule=_voltages())).record


def test_replay_with_torques_equals_simulate_with_the_same_program():
    grid = types.SimpleNamespace(lock="none", dt=1e-3, substeps=1)
    p = Parameters().to_vector()
    u = np.repeat(_voltages()[None], 3, 0)
    torques = np.array([[0.0, 0.0], [0.02, -0.005], [-0.01, 0.003]])
    rec = replay(u, np.repeat(p[None], 3, 0), np.zeros((3, 6)), grid, STEPS, torques=torques)
    for i, (tau_psi, tau_phi) in enumerate(torques):
        ref = _simulated(tau_psi, tau_phi)
        np.testing.assert_array_equal(rec[i, :, 1:7], ref[:, 1:7])
    assert not np.array_equal(rec[0, -1, 1:3], rec[1, -1, 1:3])  # the torque acts


def test_one_torque_pair_applies_to_every_run():
    grid = types.SimpleNamespace(lock="none", dt=1e-3, substeps=1)
    p = np.repeat(Parameters().to_vector()[None], 2, 0)
    u = np.repeat(_voltages()[None], 2, 0)
    pair = replay(u, p, np.zeros((2, 6)), grid, STEPS, torques=(0.02, -0.005))
    rows = replay(u, p, np.zeros((2, 6)), grid, STEPS, torques=np.array([[0.02, -0.005]] * 2))
    np.testing.assert_array_equal(pair, rows)
