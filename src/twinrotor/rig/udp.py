"""``UdpRig``: the controller's end of the UDP bridge (see ``protocol``)."""

from __future__ import annotations

import socket
import time
from collections import Counter

from twinrotor.rig.base import Rig, RigError
from twinrotor.rig.protocol import (
    MEASUREMENT,
    QUERY_SEQ,
    Measurement,
    drop_counts,
    pack_command,
    unpack_measurement,
)

MAX_DRAIN = 256  # packets read per call at most (a flood cannot hold the loop)


def parse_rig_url(url: str) -> tuple[str, int]:
    """(host, port) of ``udp://HOST:PORT``, or a ValueError naming the URL."""
    prefix = "udp://"
    host, _, port = url[len(prefix):].rpartition(":") if url.startswith(prefix) else ("", "", "")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--rig {url!r} is not udp://HOST:PORT")
    return host, int(port)


class UdpRig(Rig):
    """The rig at (host, port) over UDP, in lock-step or real-time mode.

    Lock-step: ``read()`` returns the measurement of the current period, waiting up to
    ``timeout`` s (re-querying), ``write`` sends command seq = k and the answer seq = k + 1
    is awaited by the next ``read``. Real-time: ``read()`` returns the newest valid
    measurement received since the last call, or None; ``write`` sends the command with
    the next sequence number.
    """

    def __init__(self, host: str, port: int, *, lockstep: bool = False,
                 timeout: float = 1.0) -> None:
        self.address = (host, port)
        self.lockstep = lockstep
        self.timeout = timeout
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(self.address)  # datagrams from anyone else are not delivered
        self.drops: Counter = Counter()
        self.seq = 0
        self.last_seq = -1
        self.sent = 0
        self.received = 0
        self._started = False

    def _recv_valid(self, timeout: float | None) -> Measurement | None:
        self.sock.settimeout(timeout)
        try:
            data = self.sock.recv(MEASUREMENT.size + 1)
        except (TimeoutError, BlockingIOError):
            return None
        except ConnectionRefusedError as exc:
            raise RigError(f"rig at udp://{self.address[0]}:{self.address[1]} refused: "
                           f"nothing listens there") from exc
        self.received += 1
        m = unpack_measurement(data, self.drops)
        return m

    def query(self) -> Measurement:
        """The rig's current measurement (command seq = -1), waiting up to ``timeout``."""
        deadline = time.monotonic() + self.timeout
        while True:
            self._send(QUERY_SEQ, 0.0, 0.0)
            m = self._recv_valid(min(0.05, max(deadline - time.monotonic(), 1e-3)))
            if m is not None:
                self.last_seq = m.seq
                if self.lockstep:
                    self.seq = m.seq
                return m
            if time.monotonic() > deadline:
                raise RigError(f"no answer from udp://{self.address[0]}:{self.address[1]} "
                               f"within {self.timeout:g} s")

    def _send(self, seq: int, u_m: float, u_t: float) -> None:
        try:
            self.sock.send(pack_command(seq, u_m, u_t))
        except ConnectionRefusedError as exc:
            raise RigError(f"rig at udp://{self.address[0]}:{self.address[1]} refused: "
                           f"nothing listens there") from exc
        self.sent += 1

    def read(self) -> Measurement | None:
        if self.lockstep:
            return self._read_lockstep()
        newest = None
        self.sock.settimeout(0.0)
        for _ in range(MAX_DRAIN):
            try:
                data = self.sock.recv(MEASUREMENT.size + 1)
            except (BlockingIOError, ConnectionRefusedError):
                break
            self.received += 1
            m = unpack_measurement(data, self.drops)
            if m is not None and m.seq <= self.last_seq:
                self.drops["stale"] += 1
            elif m is not None:
                newest = m
                self.last_seq = m.seq
        return newest

    def _read_lockstep(self) -> Measurement:
        if not self._started:
            self._started = True
            return self.query()
        deadline = time.monotonic() + self.timeout
        while True:
            m = self._recv_valid(max(deadline - time.monotonic(), 1e-3))
            if m is not None and m.seq == self.seq:
                self.last_seq = m.seq
                return m
            if m is not None:
                self.drops["stale"] += 1
                continue
            if time.monotonic() > deadline:
                raise RigError(f"rig lost: no measurement seq {self.seq} from "
                               f"udp://{self.address[0]}:{self.address[1]} within "
                               f"{self.timeout:g} s")

    def write(self, u_m: float, u_t: float) -> None:
        """Lock-step: the command of period k = the last measurement's seq; real-time: the
        next of the controller's own sequence numbers."""
        self._send(self.seq, u_m, u_t)
        self.seq += 1

    def stop(self) -> None:
        """0 V with a fresh sequence number (in lock-step mode the rig then advances one
        period under 0 V)."""
        try:
            self._send(self.seq, 0.0, 0.0)
            self.seq += 1
        except (RigError, OSError):
            pass

    def close(self) -> None:
        self.sock.close()

    def stats(self) -> dict[str, int]:
        return {"sent": self.sent, "received": self.received, **drop_counts(self.drops)}
