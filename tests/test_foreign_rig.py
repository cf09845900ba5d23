"""The foreign rig (tests/foreign_rigs.py) speaks the protocol of docs/realtime.md:
``twinrotor run --lockstep`` against it exits 0, and what it logged is what the server
measured, an encoder's whole steps of the server's own true angles."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from foreign_rigs import (
    COMMAND,
    FOREIGN,
    MEASUREMENT,
    VARIANTS,
    ForeignPlant,
    Sensors,
    serve,
)

ROOT = Path(__file__).resolve().parents[1]
STEP = 2 * math.pi / 4096


def _start(plant, record, **kw):
    bound = threading.Event()
    port = []

    def ready(p):
        port.append(p)
        bound.set()

    out = {}
    th = threading.Thread(target=lambda: out.update(serve(
        plant, port=0, sensors=Sensors(seed=3), record=str(record), ready=ready, **kw)),
        daemon=True)
    th.start()
    assert bound.wait(10)
    return port[0], th, out


def _run_lockstep(port, configs, duration: float, out, timeout: float):
    """``twinrotor run --lockstep`` against the server at ``port`` with ``configs`` laid in
    order, as a user types it (a fresh process), bounded by ``timeout`` s."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    return subprocess.run([sys.executable, "-m", "twinrotor", "run", "--rig",
                           f"udp://127.0.0.1:{port}", "--lockstep",
                           *[x for c in configs for x in ("--config", str(c))],
                           "--duration", f"{duration:g}", "--out", str(out)],
                          capture_output=True, text=True, timeout=timeout, env=env,
                          stdin=subprocess.DEVNULL)


def test_rotor_is_a_first_order_lag_of_its_static_curve():
    # w(t) = h(u) (1 - exp(-t / T)) from rest, h(u) = k1 u + k2 u|u| (closed form)
    plant = ForeignPlant(lock="both")
    for _ in range(700):
        plant.step(2.0, -1.5)
    p = FOREIGN
    hm, ht = p.hm1_pos * 2.0 + p.hm2_pos * 4.0, -(p.ht1_neg * 1.5 + p.ht2_neg * 2.25)
    assert plant.x[4] == pytest.approx(hm * (1 - math.exp(-0.7 / p.T_m)), rel=1e-9)
    assert plant.x[5] == pytest.approx(ht * (1 - math.exp(-0.7 / p.T_t)), rel=1e-9)
    assert plant.x[:4] == [0.0, 0.0, 0.0, 0.0]  # both axes pinned


def test_beam_settles_where_thrust_balances_gravity():
    # l_m (a w^2 + b w) = Mg sin(psi - psi_h) at rest, within the Coulomb band B2psi
    p = FOREIGN
    w = p.hm1_pos * 1.5 + p.hm2_pos * 2.25
    torque = p.l_m * (p.am_pos * w * w + p.bm_pos * w)
    psi = p.psi_h + math.asin(torque / p.Mg)
    plant = ForeignPlant(psi0=psi + 0.05, lock="phi")
    plant.x[4] = w  # the rotor at its steady speed: the beam released 0.05 rad off
    for _ in range(20_000):
        plant.step(1.5, 0.0)
    band = math.asin((torque + p.B2psi) / p.Mg) - math.asin(torque / p.Mg)
    assert abs(plant.x[0] - psi) <= band
    assert abs(plant.x[2]) < 1e-3 and plant.x[1] == 0.0


def _speed(u_needed_thrust, a, b):
    return (-b + math.sqrt(b * b + 4 * a * u_needed_thrust)) / (2 * a)


def _voltage(w, k1, k2):
    return (-k1 + math.sqrt(k1 * k1 + 4 * k2 * w)) / (2 * k2)


def test_the_paper_scenario_is_reachable_within_u_max():
    # rest at the scenario's extremes (psi* up to 0.632 rad, |phi*| up to 1.07 rad): the
    # voltages that hold them from the module's equations, with 0.5 V to spare
    p = FOREIGN
    for psi, phi in ((0.632, 1.07), (0.632, -0.452), (0.4, 0.0)):
        fm = p.Mg * math.sin(psi - p.psi_h) / p.l_m
        wm = _speed(fm, p.am_pos, p.bm_pos)
        u_m = _voltage(wm, p.hm1_pos, p.hm2_pos)
        yaw = p.c1 * phi + p.c2 * phi**2 + p.c3 * phi**3 - p.Kc * wm  # tail must supply
        ft = yaw / (p.l_t * math.cos(psi))
        wt = _speed(ft, p.at_pos, p.bt_pos) if ft > 0 else -_speed(-ft, p.at_neg, p.bt_neg)
        u_t = (_voltage(wt, p.ht1_pos, p.ht2_pos) if wt > 0
               else -_voltage(-wt, p.ht1_neg, p.ht2_neg))
        assert abs(u_m) < p.u_max - 0.5 and abs(u_t) < p.u_max - 0.5, (psi, phi, u_m, u_t)
        # and the rotor speeds stay within the protocol's plausibility limits (paper rig)
        assert abs(wm) < 553 and abs(wt) < 1016


def test_dead_zone_variant_does_not_turn_below_its_dead_zone():
    plant = ForeignPlant(VARIANTS["deadzone"], lock="both")
    for _ in range(2000):
        plant.step(0.5, -0.5)  # inside dead zone + backlash: no drive at all
    assert plant.x[4] == 0.0 and plant.x[5] == 0.0
    for _ in range(2000):
        plant.step(1.0, 0.0)
    assert plant.x[4] > 0.0


def test_server_answers_commands_and_queries_as_documented(tmp_path):
    import socket

    plant = ForeignPlant(psi0=0.1, lock="phi")
    port, th, out = _start(plant, tmp_path / "r.npz", max_periods=3, max_seconds=10,
                           idle_seconds=1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2)
    s.sendto(COMMAND.pack(-1.0, 0.0, 0.0), ("127.0.0.1", port))
    seq, t, psi, phi, _, _ = MEASUREMENT.unpack(s.recv(100))
    assert (seq, t, phi) == (0.0, 0.0, 0.0)
    assert psi == round(0.1 / STEP) * STEP
    s.sendto(COMMAND.pack(5.0, 1.0, 1.0), ("127.0.0.1", port))  # not this period: a jump
    s.sendto(b"\0" * 23, ("127.0.0.1", port))  # size
    s.sendto(COMMAND.pack(0.0, 1.0, 1.0), ("127.0.0.1", port))
    seq, t, *_ = MEASUREMENT.unpack(s.recv(100))
    assert (seq, t) == (1.0, 0.001)
    s.sendto(COMMAND.pack(0.0, 1.0, 1.0), ("127.0.0.1", port))  # a replay: stale
    s.sendto(COMMAND.pack(1.0, 1.0, 1.0), ("127.0.0.1", port))
    assert MEASUREMENT.unpack(s.recv(100))[0] == 2.0
    s.close()
    th.join(10)
    assert out["periods"] == 2
    assert out["dropped"] == {"size": 1, "non_finite": 0, "seq": 0, "stale": 1, "jump": 1}


@pytest.mark.slow
def test_lockstep_run_against_the_foreign_rig(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[simulation]\ndt = 0.001\n[estimator]\nkind = \"kalman\"\n"
                   "[rig]\nencoder_counts_psi = 4096\nencoder_counts_phi = 4096\n")
    plant = ForeignPlant(psi0=0.05, phi0=0.02)
    record = tmp_path / "true.npz"
    port, th, out = _start(plant, record, max_periods=1100, max_seconds=25, idle_seconds=3)
    r = _run_lockstep(port, [cfg], 1.0, tmp_path / "out", timeout=25)
    th.join(10)
    assert r.returncode == 0, r.stderr
    log = pd.read_csv(tmp_path / "out" / "trajectory.csv")
    assert len(log) == 1001
    assert out["periods"] == 1001 and sum(out["dropped"].values()) == 0
    for axis in ("psi", "phi"):
        counts = log[axis].to_numpy() / STEP
        assert np.abs(counts - np.round(counts)).max() < 1e-6
    # the log's readings are the server's true angles at the same seq, quantized
    true = np.load(record)["x"]
    seq = log["meas_seq"].to_numpy().astype(int)
    np.testing.assert_allclose(log["meas_t"], seq * 0.001, atol=1e-12)
    np.testing.assert_allclose(log["psi"], np.round(true[seq, 0] / STEP) * STEP, atol=1e-12)
    np.testing.assert_allclose(log["phi"], np.round(true[seq, 1] / STEP) * STEP, atol=1e-12)
    # what the controller sent is what the server applied (clamped at 2.5 V)
    u = np.load(record)["u"]
    np.testing.assert_allclose(u[seq[1:]], np.clip(log[["u_m", "u_t"]].to_numpy()[:-1],
                                                   -2.5, 2.5), atol=1e-12)


@pytest.mark.slow
def test_rig_config_holds_the_foreign_rig_on_its_identified_model(tmp_path):
    """docs/on-your-rig.md, step 6: configs/cascade-robust-rig.toml with the model identify
    fitted to this rig (tests/data/foreign-manual-identified.toml) and the rig's encoders
    holds the paper scenario within 0.01 rad of the reference after 20 s, in the server's
    own true angles (the same law with the first-order yaw observer: 12 mrad)."""
    rig = tmp_path / "rig.toml"
    rig.write_text("[rig]\nencoder_counts_psi = 4096\nencoder_counts_phi = 4096\n")
    record = tmp_path / "true.npz"
    port, th, _ = _start(ForeignPlant(), record, max_periods=25_010, max_seconds=240,
                         idle_seconds=5)
    configs = [ROOT / "configs" / "cascade-robust-rig.toml",
               ROOT / "tests" / "data" / "foreign-manual-identified.toml", rig]
    r = _run_lockstep(port, configs, 25.0, tmp_path / "out", timeout=240)
    th.join(10)
    assert r.returncode == 0, r.stderr
    log = pd.read_csv(tmp_path / "out" / "trajectory.csv")
    true = np.load(record)["x"]
    seq = log["meas_seq"].to_numpy().astype(int)
    after = log["t"].to_numpy() >= 20.0
    e_psi = np.abs(true[seq, 0] - log["psi_ref"].to_numpy())[after]
    e_phi = np.abs(true[seq, 1] - log["phi_ref"].to_numpy())[after]
    assert after.sum() > 4000
    assert e_psi.max() < 0.01 and e_phi.max() < 0.01, (e_psi.max(), e_phi.max())
