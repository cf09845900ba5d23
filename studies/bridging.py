"""What the real-time runner should feed the controller in a period without a measurement.

The paper scenario, 15 s at 1 kHz, 4096-count encoders, Kalman rates, on the compiled plant
in process with measurements withheld (``tests/test_rig_degrade.LossyRig``) and the runner
on a fake clock. Three ways to bridge a withheld period:

- ``hold``: the newest measurement again (what ``twinrotor run`` does);
- ``extrapolate``: the last angles advanced by the estimated rates;
- ``predict``: the Kalman filter's own prediction (position + dt x rate), so that its
  innovation is zero.

Prints the settled errors (max |e| of the plant's true angles after 10 s) of each, for
1 in 3, 4 in 5 and 9 in 10 measurements withheld, against the full stream's.

    python studies/bridging.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from rig_peers import FakeClock
from test_rig_degrade import CONFIG, DT, LossyRig
from twinrotor.config import from_dict
from twinrotor.rig import runner
from twinrotor.rig.settings import rig_settings
from twinrotor.simulation.estimators import EST_POS, EST_RATE
from twinrotor.simulation.step import SCRATCH_EST, SCRATCH_MEASURED

DURATION = 15.0
LAW = runner.control_from_measurement


def bridged_law(rig: LossyRig, how: str):
    """``control_from_measurement`` with the angles of a withheld period replaced."""
    last = {"psi": 0.0, "phi": 0.0}

    def law(k, psi, phi, omega_m, omega_t, controller, reference, dt, opts, scratch):
        if k > 0 and rig.period in rig.silent and how != "hold":
            xm, est = scratch[SCRATCH_MEASURED], scratch[SCRATCH_EST]
            if how == "extrapolate":
                psi, phi = last["psi"] + dt * xm[2], last["phi"] + dt * xm[3]
            else:
                psi = est[EST_POS] + dt * est[EST_RATE]
                phi = est[EST_POS + 1] + dt * est[EST_RATE + 1]
        last["psi"], last["phi"] = psi, phi
        return LAW(k, psi, phi, omega_m, omega_t, controller, reference, dt, opts, scratch)

    return law


def settled(how: str, silent: set[int], folder: Path) -> np.ndarray:
    cfg = from_dict(CONFIG).replace(duration=DURATION)
    rig = LossyRig(cfg, silent)
    runner.time = FakeClock()
    runner.control_from_measurement = bridged_law(rig, how)
    out = folder / f"{how}-{len(silent)}"
    runner.run(rig, cfg, rig_settings({}, cfg.params, DT), out)
    log = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    true = np.array(rig.true)  # the plant's angles, period by period
    late = log["t"] >= 10.0
    return np.array([np.max(np.abs(true[late, i] - log[f"{a}_ref"][late]))
                     for i, a in enumerate(("psi", "phi"))])


def main() -> None:
    n = round(DURATION / DT)
    losses = {"none": set(), "1 in 3": set(range(1, n + 1, 3)),
              "4 in 5": {k for k in range(1, n + 1) if k % 5},
              "9 in 10": {k for k in range(1, n + 1) if k % 10}}
    with tempfile.TemporaryDirectory() as tmp:
        full = settled("hold", set(), Path(tmp))
        print(f"full stream: max |e_psi|, |e_phi| after 10 s = {full[0]:.3e}, {full[1]:.3e} rad")
        for how in ("hold", "extrapolate", "predict"):
            for name, silent in losses.items():
                if not silent:
                    continue
                e = settled(how, silent, Path(tmp))
                print(f"{how:12s} {name:8s} {e[0]:.3e} {e[1]:.3e} rad "
                      f"({100 * (e[0] / full[0] - 1):+.0f} %, {100 * (e[1] / full[1] - 1):+.0f} %)")


if __name__ == "__main__":
    main()
