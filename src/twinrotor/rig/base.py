"""The rig contract: what ``twinrotor run`` needs from a TRMS, real or virtual."""

from __future__ import annotations

from abc import ABC, abstractmethod

from twinrotor.rig.protocol import Measurement


class RigError(RuntimeError):
    """The rig is lost or answered something unusable; the message says what and when."""


class Rig(ABC):
    """A TRMS as the controller sees it.

    ``read()`` returns the latest measurement (lock-step rigs: the measurement of the
    current period; real-time rigs: the newest one received, or None if none arrived
    since the last call); ``write(u_m, u_t)`` sends the voltages for the current period;
    ``stop()`` applies 0 V. A rig is a context manager whose exit calls ``stop()`` and
    ``close()``, whatever the way out.
    """

    lockstep: bool = True

    @abstractmethod
    def read(self) -> Measurement | None: ...

    @abstractmethod
    def write(self, u_m: float, u_t: float) -> None: ...

    def stop(self) -> None:
        self.write(0.0, 0.0)

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the connection (nothing to do by default)."""

    def stats(self) -> dict[str, int]:
        return {}

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.stop()
        finally:
            self.close()
