"""Controlling a rig in real time: the rig contract, the UDP bridge, a virtual rig.

``Rig`` (``base``) is what ``twinrotor run`` drives: ``read() -> Measurement``,
``write(u_m, u_t)``, ``stop()`` (0 V), context manager. Implementations: ``UdpRig``
(the bridge, ``udp``; protocol in ``protocol``), ``SimRig`` (the compiled plant in
process, ``sim``) and the place for a DAQ driver (``hardware``). ``twin`` is the virtual
rig behind ``twinrotor twin``; ``runner`` the loop behind ``twinrotor run``.
"""

from twinrotor.rig.base import Rig, RigError
from twinrotor.rig.protocol import Measurement
from twinrotor.rig.sim import SimRig
from twinrotor.rig.udp import UdpRig

__all__ = ["Measurement", "Rig", "RigError", "SimRig", "UdpRig"]
