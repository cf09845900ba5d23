"""``twinrotor twin``: a virtual rig that speaks the UDP protocol.

It advances the compiled plant (``kernels.VirtualPlant``: the simulator's own
``sense``, ``delay_and_saturate`` and ``record_and_advance``) one period per command
(lock-step) or one period per ``dt`` of wall-clock time (real-time), and has a rig's
own protection: 0 V when no command has arrived for ``watchdog_after`` s of wall time.
Commands follow the rules of ``protocol`` (a replayed, late or far-ahead seq is dropped
and counted, never applied); the voltages are saturated at +-u_max by the actuators.

``--record FILE`` writes what it applied as it goes (:class:`Record`: the lines of about a
second at a time, so a kill leaves the periods so far); an existing file is replaced only
with ``--overwrite`` and only if it is a twin's record, never the config it reads.
"""

from __future__ import annotations

import json
import select
import socket
import sys
import time
from collections import Counter
from pathlib import Path

from twinrotor.config import SimulationConfig
from twinrotor.folders import LiveFile
from twinrotor.rig.kernels import VirtualPlant
from twinrotor.rig.protocol import (
    COMMAND,
    QUERY_SEQ,
    drop_counts,
    pack_measurement,
    sequence_verdict,
    unpack_command,
)

MAX_DRAIN = 64  # packets handled per wake-up before the clock is checked again
RECORD_COLUMNS = ("t", "psi", "phi", "dpsi", "dphi", "omega_m", "omega_t", "u_m", "u_t",
                  "cmd_seq", "watchdog", "late")
RECORD_HEADER = ",".join(RECORD_COLUMNS) + "\n"
RECORD_LINE = ",".join(["%.17g"] * len(RECORD_COLUMNS)) + "\n"  # numpy.savetxt's lines
FLUSH_S = 1.0  # s between writes of the record


class Record:
    """The twin's record on disk as it goes: a header, then one line per period,
    written about every :data:`FLUSH_S` s (the first line at once: the first result,
    when the file is moved into place; see :class:`twinrotor.folders.LiveFile`)."""

    def __init__(self, file: LiveFile) -> None:
        self.file = file
        self.file.write(RECORD_HEADER.encode())
        self.pending: list[str] = []
        self.rows = 0
        self.written = time.monotonic()

    def add(self, row: tuple[float, ...]) -> None:
        self.pending.append(RECORD_LINE % row)
        self.rows += 1
        if not self.file.published or time.monotonic() - self.written >= FLUSH_S:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            self.file.write("".join(self.pending).encode())
            self.pending = []
        if self.rows and not self.file.published:
            self.file.publish()
        self.written = time.monotonic()

    def close(self) -> None:
        try:
            if self.pending:
                self.flush()
        finally:
            self.file.close()

    def discard(self) -> None:
        """Close without a trace (the twin never started)."""
        self.file.discard()


def _is_record(path: Path) -> bool:
    """Whether ``path`` starts with a twin record's header (a file a twin wrote)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(RECORD_HEADER)) == RECORD_HEADER.encode()
    except OSError:
        return False


def open_record(path: Path, *, overwrite: bool = False, inputs=()) -> Record:
    """The twin's record file, checked and created now (a FolderError if it may not be
    written: its folder missing, an existing file without ``overwrite`` or not a twin's
    record, one of ``inputs``)."""
    return Record(LiveFile(path, overwrite=overwrite, ours=_is_record, inputs=inputs))


def bind_socket(host: str, port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    return sock


class Twin:
    """The virtual rig's state: plant, counters, the record of what it applied."""

    def __init__(self, cfg: SimulationConfig, sock: socket.socket, *, lockstep: bool,
                 watchdog_after: float, record: Record | None = None) -> None:
        self.cfg = cfg
        self.sock = sock
        self.lockstep = lockstep
        self.watchdog_after = watchdog_after
        self.plant = VirtualPlant(cfg)
        self.drops: Counter = Counter()
        self.received = 0
        self.sent = 0
        self.peer = None
        self.command = (0.0, 0.0)
        self.cmd_seq = -1
        self.cmd_time = time.monotonic()  # when the latest command arrived
        self.watchdog_trips = 0
        self.max_late = 0.0
        self.record = record

    def _apply(self, u_m: float, u_t: float, watchdog: bool, late: float) -> None:
        k, x = self.plant.k, self.plant.x
        row_x = tuple(float(v) for v in x)
        self.plant.advance(u_m, u_t)
        a_m, a_t = self.plant.applied
        if self.record is not None:
            self.record.add((k * self.cfg.dt, *row_x, a_m, a_t, float(self.cmd_seq),
                             float(watchdog), late))

    def _send(self) -> None:
        if self.peer is not None:
            self.sock.sendto(pack_measurement(self.plant.measurement()), self.peer)
            self.sent += 1

    def handle(self, data: bytes, addr) -> None:
        """One received datagram (never evaluated: ``struct`` numbers or a drop).

        The sender of an accepted packet becomes the peer that measurements go to."""
        self.received += 1
        cmd = unpack_command(data, self.drops)
        if cmd is None:
            return
        if cmd.seq == QUERY_SEQ:
            self.peer = addr
            self._send()
            return
        if self.lockstep:
            k = self.plant.k
            verdict = None if cmd.seq == k else "stale" if cmd.seq < k else "jump"
        else:
            verdict = sequence_verdict(cmd.seq, self.cmd_seq)
        if verdict is not None:
            self.drops[verdict] += 1
            return
        self.peer = addr
        self.cmd_seq = cmd.seq
        if self.lockstep:
            self._apply(cmd.u_m, cmd.u_t, False, 0.0)
            self._send()
            return
        self.command = (cmd.u_m, cmd.u_t)
        self.cmd_time = time.monotonic()

    def drain(self) -> None:
        for _ in range(MAX_DRAIN):
            try:
                data, addr = self.sock.recvfrom(COMMAND.size + 1)
            except BlockingIOError:
                return
            self.handle(data, addr)

    def serve_lockstep(self) -> None:
        self.sock.settimeout(FLUSH_S)  # idle: the record's last lines go to disk
        while True:
            try:
                data, addr = self.sock.recvfrom(COMMAND.size + 1)
            except TimeoutError:
                if self.record is not None:
                    self.record.flush()
                continue
            self.handle(data, addr)

    def serve_realtime(self) -> None:
        """Wait for the first packet, then one period per dt on absolute deadlines."""
        self.sock.setblocking(True)
        while self.peer is None:
            data, addr = self.sock.recvfrom(COMMAND.size + 1)
            self.handle(data, addr)
        self.sock.setblocking(False)
        self.cmd_time = time.monotonic()
        dt = self.cfg.dt
        start = time.monotonic()
        while True:
            deadline = start + (self.plant.k + 1) * dt
            while True:
                wait = deadline - time.monotonic()
                if wait <= 0:
                    break
                ready, _, _ = select.select([self.sock], [], [], wait)
                if ready:
                    self.drain()
            late = time.monotonic() - deadline
            self.max_late = max(self.max_late, late)
            tripped = time.monotonic() - self.cmd_time >= self.watchdog_after
            if tripped:
                self.watchdog_trips += 1
            u = (0.0, 0.0) if tripped else self.command
            self._apply(*u, tripped, late)
            self._send()

    def summary(self) -> dict:
        return {
            "periods": self.plant.k, "received": self.received, "sent": self.sent,
            "dropped": drop_counts(self.drops), "watchdog_periods_at_0V": self.watchdog_trips,
            "max_late_s": self.max_late,
        }  # fmt: skip



def serve(cfg: SimulationConfig, host: str, port: int, *, lockstep: bool,
          watchdog_after: float, record: Record | Path | None) -> int:
    """Run the twin until interrupted (SIGINT/SIGTERM); print a JSON summary at exit.

    ``record``: a :class:`Record` (:func:`open_record`) or a path of a new file."""
    if isinstance(record, str | Path):
        record = open_record(Path(record))
    try:
        sock = bind_socket(host, port)
    except BaseException:
        if record is not None:
            record.discard()
        raise
    twin = Twin(cfg, sock, lockstep=lockstep, watchdog_after=watchdog_after,
                record=record)
    mode = "lock-step" if lockstep else f"real-time at {1 / cfg.dt:g} Hz"
    try:  # a SIGTERM right after the line below still ends the twin cleanly
        print(f"twin listening on udp://{host}:{sock.getsockname()[1]} ({mode})", flush=True)
        twin.serve_lockstep() if lockstep else twin.serve_realtime()
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
        if record is not None:
            record.close()
        print(json.dumps(twin.summary()), flush=True)
        sys.stdout.flush()
    return 0
