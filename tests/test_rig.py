"""The rig bridge: protocol, virtual rig, runner, lock-step equality, faults, safety.

Real sockets on 127.0.0.1 and real processes; every wait is bounded.
"""

from __future__ import annotations

import json
import math
import select
import signal
import socket
import subprocess
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import twinrotor as tr
from rig_peers import Peer, drain_all
from twinrotor.config import from_dict, load_config
from twinrotor.rig import Measurement, SimRig, UdpRig
from twinrotor.rig.protocol import (
    COMMAND,
    MEASUREMENT,
    SEQ_WINDOW,
    pack_command,
    pack_measurement,
    unpack_command,
    unpack_measurement,
)
from twinrotor.rig.runner import RunStopped, run
from twinrotor.rig.settings import rig_settings
from twinrotor.rig.twin import MAX_DRAIN, bind_socket
from twinrotor.rig.twin import Twin as TwinState

RES = 2 * math.pi / 4096
ROOT = Path(__file__).resolve().parents[1]
CONFIG = f"""
[simulation]
duration = 60.0
dt = 0.01
substeps = 10
seed = 11
[sensors]
resolution_psi = {RES!r}
resolution_phi = {RES!r}
noise_omega = 0.5
[disturbance]
torque_std = 0.0005
[estimator]
kind = "kalman"
[rig]
watchdog_after = 0.05
"""


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "twinrotor.cli", *args]


def _read_line(proc: subprocess.Popen, timeout: float) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        proc.kill()
        pytest.fail(f"no output from {proc.args} within {timeout} s")
    return proc.stdout.readline()


class Twin:
    """A ``twinrotor twin`` process on a free loopback port."""

    def __init__(self, config: Path, *extra: str, cwd: Path | None = None) -> None:
        self.proc = subprocess.Popen(_cli("twin", "--port", "0", "--config", str(config), *extra),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     cwd=cwd)
        line = _read_line(self.proc, 180)
        assert "listening on udp://127.0.0.1:" in line, line
        self.port = int(line.split("udp://127.0.0.1:")[1].split()[0])
        self.url = f"udp://127.0.0.1:{self.port}"

    def stop(self) -> dict:
        """SIGTERM, then the JSON summary it prints (its stderr in ``self.err``)."""
        self.proc.send_signal(signal.SIGTERM)
        out, self.err = self.proc.communicate(timeout=30)
        assert self.proc.returncode == 0, self.err
        return json.loads(out.strip().splitlines()[-1])


@pytest.fixture()
def config(tmp_path) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(CONFIG)
    return path


# -- protocol ----------------------------------------------------------------------------

def test_packets_have_the_documented_sizes_and_byte_order():
    assert MEASUREMENT.size == 48 and COMMAND.size == 24
    data = pack_command(3, 1.5, -2.0)
    assert data[:8] == np.float64(3.0).astype("<f8").tobytes()
    assert data[8:16] == np.float64(1.5).astype("<f8").tobytes()
    assert data[16:] == np.float64(-2.0).astype("<f8").tobytes()
    m = Measurement(7, 0.07, 0.1, -0.2, 50.0, -30.0)
    raw = np.frombuffer(pack_measurement(m), dtype="<f8")
    np.testing.assert_array_equal(raw, [7, 0.07, 0.1, -0.2, 50.0, -30.0])


def test_malformed_packets_are_counted_not_returned():
    drops = Counter()
    assert unpack_command(b"\x00" * 10, drops) is None
    assert unpack_command(b"\x00" * 32, drops) is None
    assert unpack_command(pack_command(0, float("nan"), 0.0), drops) is None
    assert unpack_command(COMMAND.pack(0.5, 0.0, 0.0), drops) is None  # seq not an integer
    assert unpack_command(COMMAND.pack(-2.0, 0.0, 0.0), drops) is None  # below the query
    assert unpack_command(COMMAND.pack(-1.0, 0.0, 0.0), drops).seq == -1  # the query
    assert unpack_measurement(pack_measurement(Measurement(-1, 0, 0, 0, 0, 0)), drops) is None
    assert unpack_measurement(pack_measurement(Measurement(0, 0, 0, 0, 0, 0)), drops).seq == 0
    assert drops == Counter(size=2, non_finite=1, seq=3)


# -- the twin in process (packets handed to it, no clock) --------------------------------

@pytest.fixture(scope="module")
def twin_state():
    """An in-process real-time twin (no clock running: packets are handed to it)."""
    cfg = from_dict(tomllib.loads(CONFIG))
    sock = bind_socket("127.0.0.1", 0)
    yield lambda: TwinState(cfg, sock, lockstep=False, watchdog_after=0.005)
    sock.close()


def test_the_real_time_twin_applies_no_replayed_late_or_far_ahead_command(twin_state):
    twin = twin_state()
    peer, stranger = Peer(), Peer()
    me, other = peer.sock.getsockname(), stranger.sock.getsockname()
    steps = [  # (sender, seq, voltages, accepted)
        (me, 5, (1.0, 0.5), True),  # the first command sets the origin
        (other, 5, (2.0, 2.0), False),  # replayed: seq = last
        (other, 4, (2.0, 2.0), False),  # late
        (other, 5 + SEQ_WINDOW + 1, (2.0, 2.0), False),  # too far ahead
        (other, -2, (2.0, 2.0), False),  # not a seq
        (me, 6, (0.25, -0.5), True),
        (me, 6 + SEQ_WINDOW, (0.3, 0.2), True),  # the far end of the window
    ]
    for sender, seq, (u_m, u_t), accepted in steps:
        before = twin.command
        twin.handle(pack_command(seq, u_m, u_t), sender)
        assert twin.command == ((u_m, u_t) if accepted else before), seq
        assert twin.peer == me  # a refused packet does not take the measurements over
    assert twin.cmd_seq == 6 + SEQ_WINDOW
    assert {k: twin.drops[k] for k in ("stale", "jump", "seq")} == {"stale": 2, "jump": 1,
                                                                    "seq": 1}
    peer.close()
    stranger.close()


def _command_verdict(data: bytes, last: int) -> str | None:
    """The documented rules for a real-time command (numpy; "query" for seq -1)."""
    if len(data) != 24:
        return "size"
    seq, u_m, u_t = np.frombuffer(data, dtype="<f8")
    if not np.all(np.isfinite([seq, u_m, u_t])):
        return "non_finite"
    if seq < -1 or seq >= 2.0**53 or seq != np.trunc(seq):
        return "seq"
    if seq == -1:
        return "query"
    if seq <= last:
        return "stale"
    return "jump" if last >= 0 and seq - last > SEQ_WINDOW else None


def test_the_real_time_twin_applies_only_commands_that_pass_every_rule(twin_state):
    # seeded random and adversarial commands handed to the twin, against the rules
    rng = np.random.default_rng(35)
    twin, peer = twin_state(), Peer()
    me, last, command, drops = peer.sock.getsockname(), -1, (0.0, 0.0), Counter()
    for _ in range(600):
        base = max(last, 0)
        kind = int(rng.integers(0, 8))
        if kind == 0:
            data = rng.bytes(int(rng.integers(0, 40)))
        elif kind == 1:
            data = rng.bytes(24)
        else:
            seq = [base + 1, base + 1, base + SEQ_WINDOW, base + SEQ_WINDOW + 1, last, last - 1,
                   -1, -2, base + 0.5, 1.85e53, 2.0**53, float("nan")][int(rng.integers(0, 12))]
            u_m = float(rng.uniform(-3, 3))
            if rng.random() < 0.2:  # not a number, or absurd (the actuators saturate it)
                u_m = [float("nan"), float("inf"), 1e300][int(rng.integers(0, 3))]
            data = COMMAND.pack(float(seq), u_m, float(rng.uniform(-3, 3)))
        reason = _command_verdict(data, last)
        if reason is None:
            seq, u_m, u_t = np.frombuffer(data, "<f8").tolist()
            last, command = int(seq), (u_m, u_t)
        elif reason != "query":
            drops[reason] += 1
        twin.handle(data, me)
        assert (twin.cmd_seq, twin.command) == (last, command)
    assert {r: n for r, n in twin.drops.items() if n} == dict(drops)
    assert min(drops[r] for r in ("size", "non_finite", "seq", "stale", "jump")) > 0
    peer.close()


def test_the_twin_handles_at_most_max_drain_packets_per_wake_up(twin_state):
    # a flood cannot hold the twin's clock: each wake-up reads MAX_DRAIN packets at most
    twin, peer = twin_state(), Peer()
    peer.send([b"\x00" * 5] * (MAX_DRAIN + 10), twin.sock.getsockname())
    select.select([twin.sock], [], [], 5.0)
    twin.sock.setblocking(False)
    twin.drain()
    assert twin.received == MAX_DRAIN
    twin.drain()
    assert twin.received == MAX_DRAIN + 10 and twin.drops["size"] == MAX_DRAIN + 10
    peer.close()


# -- lock-step equality ------------------------------------------------------------------

def test_simrig_lockstep_run_equals_simulate(tmp_path, config):
    cfg = load_config(config)
    safety = rig_settings({}, cfg.params)
    report = run(SimRig(cfg), cfg, safety, tmp_path / "out")
    sim = tr.simulate(cfg)
    log = np.genfromtxt(tmp_path / "out" / "trajectory.csv", delimiter=",", names=True)
    assert report["periods"] == cfg.n_steps + 1
    np.testing.assert_allclose(log["u_m"], sim["u_m"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(log["u_t"], sim["u_t"], rtol=0, atol=1e-12)


def test_udp_lockstep_run_against_the_twin_equals_simulate(tmp_path, config):
    twin = Twin(config, "--lockstep", "--record", str(tmp_path / "twin.csv"))
    out = tmp_path / "out"
    done = subprocess.run(_cli("run", "--rig", twin.url, "--config", str(config),
                               "--duration", "60", "--out", str(out), "--lockstep"),
                          capture_output=True, text=True, timeout=300)
    summary = twin.stop()
    assert done.returncode == 0, done.stderr
    sim = tr.simulate(config)
    n = sim.config.n_steps
    applied = np.genfromtxt(tmp_path / "twin.csv", delimiter=",", names=True)
    assert summary["periods"] == n + 1  # 60 s of periods, then the stop's 0 V period
    for name in ("psi", "phi"):  # the twin's true state against the simulator's
        assert np.max(np.abs(applied[name][: n + 1] - sim[name])) <= 1e-9
    log = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    np.testing.assert_allclose(log["u_m"][:n], sim["u_m"][:n], rtol=0, atol=1e-12)
    assert applied["u_m"][n] == 0.0 and applied["u_t"][n] == 0.0  # stopped at 0 V
    timing = json.loads((out / "timing.json").read_text())
    assert timing["reason"] == "completed" and timing["packets"]["stale"] == 0


# -- faults ------------------------------------------------------------------------------

def test_bad_and_replayed_commands_are_counted_and_ignored_by_the_twin(config):
    twin = Twin(config, "--lockstep")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(10)
    addr = ("127.0.0.1", twin.port)

    def ask(data: bytes) -> Measurement:
        sock.sendto(data, addr)
        return unpack_measurement(sock.recv(100), Counter())

    assert ask(pack_command(-1, 0, 0)).seq == 0
    for bad in (b"\x01" * 10, b"\x01" * 40, pack_command(0, float("nan"), 1.0),
                pack_command(0, 1.0, float("inf"))):
        sock.sendto(bad, addr)
    assert ask(pack_command(0, 1.0, 1.0)).seq == 1
    sock.sendto(pack_command(0, 2.5, 2.5), addr)  # replayed: the boundary, seq = k - 1
    sock.sendto(pack_command(2, 2.5, 2.5), addr)  # one ahead of the current period
    sock.sendto(pack_command(-2, 2.5, 2.5), addr)  # below the query
    assert ask(pack_command(-1, 0, 0)).seq == 1  # none of them advanced the plant
    sock.close()
    summary = twin.stop()
    assert summary["dropped"] == {"size": 2, "non_finite": 2, "seq": 1, "implausible": 0,
                                  "stale": 1, "jump": 1}
    assert summary["periods"] == 1


def test_bad_and_replayed_measurements_are_counted_and_ignored_by_the_runner():
    fake = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fake.bind(("127.0.0.1", 0))
    rig = UdpRig("127.0.0.1", fake.getsockname()[1], lockstep=False)
    rig.write(0.0, 0.0)
    _, peer = fake.recvfrom(100)
    for data in (b"\x00" * 47, b"\x00" * 49,
                 pack_measurement(Measurement(5, 0.05, float("nan"), 0, 0, 0)),
                 pack_measurement(Measurement(5, 0.05, 0.1, 0.2, 3.0, 4.0)),
                 pack_measurement(Measurement(4, 0.04, 0.9, 0.9, 9.0, 9.0)),  # late
                 pack_measurement(Measurement(5, 0.05, 0.9, 0.9, 9.0, 9.0))):  # replayed
        fake.sendto(data, peer)
    m = drain_all(rig, 6)
    assert m == Measurement(5, 0.05, 0.1, 0.2, 3.0, 4.0)
    stats = rig.stats()
    assert (stats["size"], stats["non_finite"], stats["stale"]) == (2, 1, 2)
    assert rig.read() is None
    rig.close()
    fake.close()


def test_twin_killed_mid_run_stops_the_runner_within_lost_after(tmp_path, config):
    twin = Twin(config)
    out = tmp_path / "out"
    runner = subprocess.Popen(_cli("run", "--rig", twin.url, "--config", str(config),
                                   "--duration", "60", "--out", str(out)),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "started" in _read_line(runner, 180)
    time.sleep(1.0)
    twin.proc.kill()
    twin.proc.wait(10)
    _, err = runner.communicate(timeout=30)
    assert runner.returncode != 0
    assert len(err.strip().splitlines()) == 1 and "rig lost" in err, err
    log = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    seq, wall = log["meas_seq"], log["wall"]
    last_new = int(np.flatnonzero(seq == seq[-1])[0])
    # silence is bridged by the estimator's prediction, then stopped at [rig] lost_after
    # (0.05 s by default) of wall time: the last period logged is within it
    assert 0.05 - 0.02 <= wall[-1] - wall[last_new] <= 0.05
    assert np.all(log["bridged"][last_new + 1:] == 1.0) and log["bridged"][last_new] == 0.0
    report = json.loads((out / "timing.json").read_text())
    assert "rig lost" in report["reason"] and report["mode"] == "real-time"
    assert report["bridged_periods"] >= len(seq) - last_new - 1


def test_runner_killed_the_twin_applies_0V_within_its_watchdog(tmp_path, config):
    record = tmp_path / "twin.csv"
    twin = Twin(config, "--record", str(record))
    runner = subprocess.Popen(_cli("run", "--rig", twin.url, "--config", str(config),
                                   "--duration", "60", "--out", str(tmp_path / "out")),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "started" in _read_line(runner, 180)
    time.sleep(1.0)  # let it command the plant for a while (no assert depends on how long)
    runner.kill()
    runner.wait(10)
    # ask the twin (a query is not a command: the watchdog keeps counting) until it has
    # advanced 20 periods past its watchdog; bounded in count, however slow the machine
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(10)
    sock.sendto(pack_command(-1, 0.0, 0.0), ("127.0.0.1", twin.port))
    first = unpack_measurement(sock.recv(100), Counter()).seq
    for _ in range(10_000):
        if unpack_measurement(sock.recv(100), Counter()).seq > first + 5 + 20:
            break
    sock.close()
    summary = twin.stop()
    rows = np.genfromtxt(record, delimiter=",", names=True)
    last_cmd = int(np.flatnonzero(rows["cmd_seq"] == rows["cmd_seq"][-1])[0])
    first_trip = last_cmd + int(np.flatnonzero(rows["watchdog"][last_cmd:] == 1.0)[0])
    # the watchdog is a wall time ([rig] watchdog_after = 0.05 s): the plant's clock
    # follows the wall clock, within the twin's worst lateness
    gap = rows["t"][first_trip] - rows["t"][last_cmd]
    assert 0.05 - 0.01 <= gap <= 0.05 + 0.01 + rows["late"].max(), gap
    after = slice(first_trip, None)
    assert len(rows["u_m"][after]) > 10
    assert np.all(rows["u_m"][after] == 0.0) and np.all(rows["u_t"][after] == 0.0)
    assert np.all(rows["watchdog"][after] == 1.0)
    assert np.all(rows["watchdog"][last_cmd:first_trip] == 0.0)
    assert np.any(rows["u_m"][:last_cmd] != 0.0)
    assert summary["watchdog_periods_at_0V"] >= len(rows["u_m"][after])


def test_a_flood_of_100000_packets_leaves_the_twin_running_and_counting(config):
    # (how late the twin runs under the flood is a figure: benchmarks/bench_twin_flood.py)
    twin = Twin(config)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ("127.0.0.1", twin.port)
    sock.sendto(pack_command(-1, 0, 0), addr)  # starts the twin's clock; we are its peer
    junk = (b"\x00" * 5, b"\x00" * 100, pack_command(0, float("nan"), 0.0))
    for i in range(100_000):
        sock.sendto(junk[i % 3], addr)
    sock.settimeout(10)
    seqs = []
    while len(seqs) < 30:  # it kept its clock: measurements still come, newer and newer
        m = unpack_measurement(sock.recv(100), Counter())
        seqs.append(m.seq)
    sock.close()
    summary = twin.stop()
    assert np.all(np.diff(seqs) > 0) and seqs[-1] >= 29
    assert summary["dropped"]["size"] > 0 and summary["dropped"]["non_finite"] > 0
    assert summary["received"] == 1 + sum(summary["dropped"].values())  # all counted
    assert summary["periods"] >= seqs[-1]


# -- safety ------------------------------------------------------------------------------

def test_soft_limit_hit_gives_0V_and_a_stop_naming_the_axis(tmp_path, config):
    cfg = load_config(config)
    safety = rig_settings({"psi_max": 0.05}, cfg.params)
    rig = SimRig(cfg)
    with pytest.raises(RunStopped, match=r"soft limit: psi = 0\.05\d* rad outside \[.*0\.05\]"):
        run(rig, cfg, safety, tmp_path / "out")
    assert rig.last_command == (0.0, 0.0)
    log = np.genfromtxt(tmp_path / "out" / "trajectory.csv", delimiter=",", names=True)
    assert 0 < len(log) < cfg.n_steps and np.all(log["psi"] <= 0.05)


def test_voltage_clamp_and_slew_limit(tmp_path, config):
    cfg = load_config(config).replace(duration=5.0)
    safety = rig_settings({"u_max": 1.0, "max_slew": 5.0}, cfg.params)
    run(SimRig(cfg), cfg, safety, tmp_path / "out")
    log = np.genfromtxt(tmp_path / "out" / "trajectory.csv", delimiter=",", names=True)
    for u in ("u_m", "u_t"):
        assert np.max(np.abs(log[u])) <= 1.0
        assert np.max(np.abs(np.diff(log[u]))) <= 5.0 * cfg.dt + 1e-12
        assert np.max(np.abs(log[u])) == 1.0  # the clamp was reached


def test_exact_rates_cannot_run_on_a_rig(tmp_path):
    from twinrotor.config import ConfigError
    from twinrotor.rig.runner import run_loop

    cfg = from_dict({"simulation": {"duration": 1.0}})
    with pytest.raises(ConfigError, match="needs the true rates"):
        run_loop(SimRig(cfg), cfg, rig_settings({}, cfg.params), None)


@pytest.mark.parametrize("table, message", [
    ({"psi_max": 2.0}, r"\[rig\] psi_min = .*psi_max = 2\.0 rad must satisfy"),
    ({"u_max": 9.0}, r"\[rig\] u_max = 9\.0 V must be in"),
    ({"speed": 1}, r"unknown key 'speed' in \[rig\]"),
])
def test_bad_rig_settings_are_one_line_errors(table, message):
    from twinrotor.config import ConfigError

    with pytest.raises(ConfigError, match=message):
        rig_settings(table, tr.Parameters())


# -- security ----------------------------------------------------------------------------

def test_a_remote_rig_needs_an_explicit_flag(tmp_path):
    done = subprocess.run(_cli("run", "--rig", "udp://192.0.2.1:5000", "--duration", "1",
                               "--out", str(tmp_path / "o")), capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2
    assert "--allow-remote" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_bad_rig_url_is_a_one_line_error(tmp_path):
    done = subprocess.run(_cli("run", "--rig", "tcp://x", "--duration", "1",
                               "--out", str(tmp_path / "o")), capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and "is not udp://HOST:PORT" in done.stderr


def test_a_twin_asked_to_bind_beyond_loopback_warns_before_binding(tmp_path, config):
    # 192.0.2.1 (TEST-NET-1) is no address of this machine: the twin warns, then the bind
    # fails, so nothing is ever reachable from the network
    done = subprocess.run(_cli("twin", "--port", "0", "--host", "192.0.2.1", "--config",
                               str(config)), capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 2, done.stderr
    assert "warning: binding 192.0.2.1: the twin is reachable from the network" in lines[0]
    assert lines[1].startswith("twinrotor: error:") and done.stdout == ""


def test_a_running_twin_neither_evaluates_nor_unpickles_what_it_receives(tmp_path, config):
    # payloads that would delete a file or create one if unpickled or evaluated, in the
    # command's size, the measurement's size and as JSON; the twin (default loopback bind:
    # no warning) counts each as dropped and stays at period 0
    (tmp_path / "keep").write_text("mine")
    twin = Twin(config, "--lockstep", cwd=tmp_path)
    payloads = [b"cos\nremove\n(S'keep'\ntR. ",  # pickle: os.remove('keep'), 24 bytes
                b"cos\nremove\n(S'keep'\ntR.".ljust(48),
                b"open('made', 'w')".ljust(24),  # eval: creates 'made'
                b"__import__('os').remove('keep')".ljust(48),
                b'{"seq": 0, "u_m": 2.5, "u_t": 2.5}']
    assert len(payloads[0]) == 24 and len(payloads[1]) == 48
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(10)
    for data in payloads:
        sock.sendto(data, ("127.0.0.1", twin.port))
    sock.sendto(pack_command(-1, 0.0, 0.0), ("127.0.0.1", twin.port))
    assert unpack_measurement(sock.recv(100), Counter()).seq == 0
    sock.close()
    summary = twin.stop()
    assert (tmp_path / "keep").read_text() == "mine" and not (tmp_path / "made").exists()
    assert summary["received"] == len(payloads) + 1
    assert sum(summary["dropped"].values()) == len(payloads) and summary["periods"] == 0
    assert "warning" not in twin.err


def test_a_run_folder_can_be_overwritten_but_never_one_with_foreign_files(tmp_path, config):
    out = tmp_path / "run"
    command = _cli("run", "--rig", "sim", "--config", str(config), "--duration", "0.2",
                   "--out", str(out))
    first = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    manifest = json.loads((out / ".twinrotor-manifest.json").read_text())
    assert manifest["command"] == "run" and manifest["complete"]
    assert sorted(manifest["files"]) == sorted(p.name for p in out.iterdir()
                                               if not p.name.startswith("."))
    periods = json.loads((out / "timing.json").read_text())["periods"]
    (out / "timing.json").write_text("stale")
    again = subprocess.run([*command, "--overwrite"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert json.loads((out / "timing.json").read_text())["periods"] == periods
    (out / "notes.txt").write_text("mine")
    refused = subprocess.run([*command, "--overwrite"], capture_output=True, text=True,
                             timeout=300)
    assert refused.returncode == 2 and "did not write" in refused.stderr
    assert (out / "notes.txt").read_text() == "mine" and (out / "trajectory.csv").exists()


def test_run_tells_a_real_time_predictive_stage_to_set_its_plan_latency():
    # configs/cascade-robust.toml has the stage on with plan_latency = 0: a real-time run
    # is told to set it; a lock-step one (--rig sim is one) has nothing to be told
    from twinrotor.rig.cli import predictive_note

    cfg = tr.config.load_config(ROOT / "configs" / "cascade-robust.toml")
    assert "plan_latency" in predictive_note(cfg, lockstep=False)
    assert predictive_note(cfg, lockstep=True) is None
    later = tr.config.from_dict({**cfg.to_dict(), "controller": {
        **cfg.to_dict()["controller"], "predictive": {
            **cfg.to_dict()["controller"]["predictive"], "plan_latency": 0.04}}})
    assert predictive_note(later, lockstep=False) is None


def test_run_against_a_rig_is_told_the_predictive_stage_plans_on_the_model():
    # on a rig (not --rig sim), the stage's plans on an identified model of another form
    # made the tracking worse: the run names the rig config, which has the stage off
    from twinrotor.rig.cli import planning_note

    cfg = tr.config.load_config(ROOT / "configs" / "cascade-robust.toml")
    note = planning_note(cfg, simulated=False)
    assert "3 s ahead" in note and "configs/cascade-robust-rig.toml" in note
    assert planning_note(cfg, simulated=True) is None
    rig = tr.config.load_config(ROOT / "configs" / "cascade-robust-rig.toml")
    assert planning_note(rig, simulated=False) is None
    assert planning_note(tr.config.from_dict({}), simulated=False) is None  # the cascade


@pytest.mark.slow  # a fresh process compiles cascade-robust's rig kernel: about 75 s
def test_a_lockstep_run_of_the_predictive_stage_is_told_nothing(tmp_path):
    command = _cli("run", "--rig", "sim", "--config",
                   str(ROOT / "configs" / "cascade-robust.toml"), "--duration", "0.05",
                   "--out", str(tmp_path / "run"))
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "note" not in done.stderr
