"""``SimRig``: the compiled plant in process, lock-step (for tests and dry runs)."""

from __future__ import annotations

from twinrotor.config import SimulationConfig
from twinrotor.rig.base import Rig
from twinrotor.rig.kernels import VirtualPlant
from twinrotor.rig.protocol import Measurement


class SimRig(Rig):
    """The config's plant and sensors; each ``write`` advances one period."""

    lockstep = True

    def __init__(self, cfg: SimulationConfig) -> None:
        self.plant = VirtualPlant(cfg)
        self.last_command: tuple[float, float] | None = None

    def read(self) -> Measurement:
        return self.plant.measurement()

    def write(self, u_m: float, u_t: float) -> None:
        self.last_command = (u_m, u_t)
        self.plant.advance(u_m, u_t)

    def stop(self) -> None:
        self.last_command = (0.0, 0.0)  # 0 V held; the plant does not advance
