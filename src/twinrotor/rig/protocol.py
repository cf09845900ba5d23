"""The UDP protocol between a rig and a controller: fixed-size little-endian float64 packets.

Measurement, rig -> controller, 48 bytes: ``[seq, t, psi, phi, omega_m, omega_t]``.
Command, controller -> rig, 24 bytes: ``[seq, u_m, u_t]``.

A command with seq = -1 is a query: the rig answers with its current measurement and
does not advance. Lock-step mode: command seq = k >= 0 is applied over [t_k, t_{k+1}),
then the rig advances one period and answers measurement seq = k + 1. Real-time mode:
the rig sends a measurement every period to the address it last heard from and applies
the latest command. A packet of the wrong size, with a non-finite or non-integer field
where an integer is due, or with a stale sequence number is dropped and counted, never
applied. Packets are only unpacked as numbers (``struct``): nothing received is
evaluated or unpickled.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from typing import NamedTuple

MEASUREMENT = struct.Struct("<6d")
COMMAND = struct.Struct("<3d")
QUERY_SEQ = -1
DROP_REASONS = ("size", "non_finite", "stale")


class Measurement(NamedTuple):
    """One sample of the rig's sensors at time t (s): angles (rad), rotor speeds (rad/s)."""

    seq: int
    t: float
    psi: float
    phi: float
    omega_m: float
    omega_t: float


class Command(NamedTuple):
    seq: int
    u_m: float
    u_t: float


def pack_measurement(m: Measurement) -> bytes:
    return MEASUREMENT.pack(float(m.seq), m.t, m.psi, m.phi, m.omega_m, m.omega_t)


def pack_command(seq: int, u_m: float, u_t: float) -> bytes:
    return COMMAND.pack(float(seq), u_m, u_t)


def _fields(data: bytes, layout: struct.Struct, drops: Counter) -> tuple[float, ...] | None:
    if len(data) != layout.size:
        drops["size"] += 1
        return None
    values = layout.unpack(data)
    if not all(math.isfinite(v) for v in values) or values[0] != int(values[0]):
        drops["non_finite"] += 1
        return None
    return values


def unpack_command(data: bytes, drops: Counter) -> Command | None:
    """The command in ``data``, or None (counted in ``drops``) if it is malformed."""
    f = _fields(data, COMMAND, drops)
    if f is None:
        return None
    if f[0] < QUERY_SEQ:
        drops["stale"] += 1
        return None
    return Command(int(f[0]), f[1], f[2])


def unpack_measurement(data: bytes, drops: Counter) -> Measurement | None:
    """The measurement in ``data``, or None (counted in ``drops``) if it is malformed."""
    f = _fields(data, MEASUREMENT, drops)
    if f is None:
        return None
    if f[0] < 0:
        drops["stale"] += 1
        return None
    return Measurement(int(f[0]), *f[1:])


def drop_counts(drops: Counter) -> dict[str, int]:
    return {reason: int(drops[reason]) for reason in DROP_REASONS}
