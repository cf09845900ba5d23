"""A TRMS that twinrotor did not write: the Feedback Instruments 33-220 manual's model.

This module is independent of ``twinrotor.model`` and of ``twinrotor.rig``: it holds its
own plant (plain Python floats and NumPy, fixed-step RK4) and its own lock-step UDP server,
written from the protocol of docs/realtime.md, so that identification and control can be
tried on a rig whose friction, cable, cross-coupling and thrust terms differ in *form*
from the paper's Euler-Lagrange model.

The structure (Feedback Instruments, *Twin Rotor MIMO System 33-220 / 33-949S Advanced
Teaching Manual*, ch. 2, as reproduced by e.g. Rahideh & Shaheed, Proc. IMechE I 221
(2007), and the many papers that use its Simulink model):

* rotors: a first-order lag of a static nonlinearity of the voltage (no DC-motor
  electrical model, no omega|omega| drag):
  ``T_m dw_m/dt = h_m(u_m) - w_m``, ``h(u) = k1 u + k2 u|u|`` (separate coefficients for
  u >= 0 and u < 0); the speed is in rad/s;
* thrust ``F = a w^2 + b w`` (its own a, b for w >= 0 and w < 0);
* pitch: ``I1 psi'' = l_m F_m - Mg (sin psi cos psi_h - cos psi sin psi_h)``, i.e. the
  manual's ``-Mg sin psi`` with a rest angle psi_h (the beam hangs main rotor down),
  ``- B1psi psi' - B2psi sign(psi') - 0.5 k_c sin(2 psi) phi'^2 - Kgy l_m F_m phi' cos psi``;
* yaw: ``I2 phi'' = l_t F_t cos psi - B1phi phi' - B2phi sign(phi') - M_cable(phi)
  + Kc G(s) w_m``, ``M_cable = c1 phi + c2 phi^2 + c3 phi^3`` (an asymmetric
  polynomial, restoring everywhere), ``G(s) = (T0 s + 1)/(Tp s + 1)`` (the manual's
  lead-lag cross reaction of the main rotor);
* mechanical stops psi in [-1.05, 1.22] rad, phi in [-2.82, 2.82] rad (docs/model.md),
  hit inelastically; voltages clamped to +-2.5 V (the ``paper`` preset's u_max).

Parameters (``FOREIGN``), of a 33-220's size:

* I1 = 0.068 kg m^2, I2 = 0.02 kg m^2, B1psi = 0.006 N m s/rad, B2psi = 0.001 N m,
  k_c = 0.0326 kg m^2, Kgy = 0.05 s/rad, T0 = 3.5 s, Tp = 2 s: the manual's values;
* Mg = 0.30 N m (manual 0.32), rest angle psi_h = -0.55 rad (the paper's rig hangs at
  -0.62 rad: this one is chosen elsewhere on purpose, so that the documented
  "set [initial] psi to where it hangs" step is exercised);
* l_m = 0.24 m, l_t = 0.25 m (Table 3 of the paper: 0.246 and 0.282 m);
* thrust a_m = 1.4e-5 N s^2 (paper C_Tm+ 1.53e-5), b_m = 6e-4 N s: holding the paper's
  highest pitch reference (0.63 rad) needs w_m = 267 rad/s (paper: 260), about 1.8 V;
  tail a_t = 3.0e-6 N s^2 (paper C_Tt+ 3.25e-6), b_t = 1.5e-4 N s;
* rotor lags T_m = 0.7 s, T_t = 0.45 s: between the manual's 1.1 s / 1 s and the paper's
  linearized 0.55 s / 0.37 s at the reference's speeds;
  h_m(2.5 V) = 400 rad/s, h_t(2.5 V) = 700 rad/s: below the protocol's plausibility
  limits of the paper preset (553 and 1016 rad/s);
* yaw friction B1phi = 0.05 N m s/rad, B2phi = 0.005 N m (between the manual's 0.1 /
  0.01 and the paper's 0.03 / 3e-4);
* cable c1 = 0.012 N m/rad, c2 = 0.002 N m/rad^2, c3 = 0.003 N m/rad^3 (the paper's C_c
  is 0.016 N m/rad; at 1 rad this cable gives 0.017 N m);
* Kc = -1.25e-4 N m s/rad: at 267 rad/s the main rotor's reaction is -0.033 N m, the
  paper's C_Rm+ w^2 at its trim speed.

Other variants (``VARIANTS``): ``static-reaction`` (the cross reaction without its
lead-lag, T0 = Tp), ``static-reaction-odd-cable`` (that and an odd cable, c2 = 0) and
``heavy-slow`` (a heavier beam hanging at -0.72 rad, the manual's slower rotor lags
T_m = 1 s, T_t = 0.9 s, its stronger yaw friction, a stiffer odd cable and a larger
reaction; 1.95 V holds the 0.63 rad pitch). The variant ``deadzone`` adds to each drive
a dead zone of +-0.4 V after a backlash (hysteresis) of 0.15 V half-width: nothing
twinrotor's rotor model (or its structural terms) can express; it stands for the poor fit
that must be reported.

``python tests/foreign_rigs.py --port 0 ...`` serves the plant over UDP in lock-step (see
``serve``); it prints one JSON line with the port once bound and a JSON summary at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import struct
import sys
import time
from dataclasses import dataclass, replace

import numpy as np

MEASUREMENT = struct.Struct("<6d")  # seq, t, psi, phi, w_m, w_t
COMMAND = struct.Struct("<3d")  # seq, u_m, u_t
ENCODER_COUNTS = 4096


@dataclass(frozen=True)
class ForeignParams:
    """The manual-form TRMS's coefficients (SI; see the module docstring)."""

    I1: float = 0.068
    I2: float = 0.02
    Mg: float = 0.30
    psi_h: float = -0.55
    l_m: float = 0.24
    l_t: float = 0.25
    B1psi: float = 0.006
    B2psi: float = 0.001
    k_c: float = 0.0326
    Kgy: float = 0.05
    B1phi: float = 0.05
    B2phi: float = 0.005
    c1: float = 0.012
    c2: float = 0.002
    c3: float = 0.003
    Kc: float = -1.25e-4
    T0: float = 3.5
    Tp: float = 2.0
    T_m: float = 0.7
    T_t: float = 0.45
    # static nonlinearities h(u) = k1 u + k2 u|u|, rad/s per V and per V^2
    hm1_pos: float = 130.0
    hm2_pos: float = 12.0
    hm1_neg: float = 110.0
    hm2_neg: float = 10.0
    ht1_pos: float = 230.0
    ht2_pos: float = 20.0
    ht1_neg: float = 210.0
    ht2_neg: float = 18.0
    # thrust F = a w^2 + b w (w >= 0), a_neg w^2 + b_neg w in magnitude (w < 0)
    am_pos: float = 1.4e-5
    bm_pos: float = 6.0e-4
    am_neg: float = 0.9e-5
    bm_neg: float = 4.0e-4
    at_pos: float = 3.0e-6
    bt_pos: float = 1.5e-4
    at_neg: float = 2.2e-6
    bt_neg: float = 1.1e-4
    # limits
    psi_min: float = -1.05
    psi_max: float = 1.22
    phi_min: float = -2.82
    phi_max: float = 2.82
    u_max: float = 2.5
    # variant: drive dead zone (V) after a backlash of this half-width (V); 0: none
    dead_zone: float = 0.0
    backlash: float = 0.0


FOREIGN = ForeignParams()
VARIANTS = {"manual": FOREIGN, "deadzone": replace(FOREIGN, dead_zone=0.4, backlash=0.15),
            "static-reaction": replace(FOREIGN, T0=FOREIGN.Tp),
            "static-reaction-odd-cable": replace(FOREIGN, T0=FOREIGN.Tp, c2=0.0),
            "heavy-slow": replace(FOREIGN, Mg=0.36, psi_h=-0.72, T_m=1.0, T_t=0.9, B1phi=0.08,
                                  B2phi=0.008, c1=0.018, c2=0.0, c3=0.001, Kc=-1.8e-4,
                                  T0=3.0, am_pos=1.6e-5)}


def _h(u: float, k1p: float, k2p: float, k1n: float, k2n: float) -> float:
    if u >= 0.0:
        return k1p * u + k2p * u * u
    return k1n * u - k2n * u * u


def _thrust(w: float, ap: float, bp: float, an: float, bn: float) -> float:
    if w >= 0.0:
        return ap * w * w + bp * w
    return -(an * w * w - bn * w)  # odd: negative thrust for negative speed


def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


class ForeignPlant:
    """The manual-form TRMS, state ``[psi, phi, dpsi, dphi, w_m, w_t, z]`` (z: the state
    of the lead-lag cross reaction), advanced by fixed-step RK4 over each period."""

    def __init__(self, params: ForeignParams = FOREIGN, *, psi0: float = 0.0,
                 phi0: float = 0.0, lock: str = "none", dt: float = 1e-3,
                 substep: float = 1e-4) -> None:
        if lock not in ("none", "psi", "phi", "both"):
            raise ValueError(f"lock must be none, psi, phi or both, got {lock!r}")
        self.p = params
        self.lock_psi = lock in ("psi", "both")
        self.lock_phi = lock in ("phi", "both")
        self.dt = float(dt)
        self.n_sub = max(1, round(self.dt / substep))
        self.x = [float(psi0), float(phi0), 0.0, 0.0, 0.0, 0.0, 0.0]
        self.v_play = [0.0, 0.0]  # backlash outputs of the two drives
        self.t = 0.0

    # the drives: clamp, then (variant) backlash and dead zone, then the static curve
    def _drive(self, i: int, u: float) -> float:
        p = self.p
        u = min(max(u, -p.u_max), p.u_max)
        if p.backlash > 0.0:
            v = self.v_play[i]
            v = min(max(v, u - p.backlash), u + p.backlash)
            self.v_play[i] = v
            u = v
        if p.dead_zone > 0.0:
            u = math.copysign(max(abs(u) - p.dead_zone, 0.0), u)
        if i == 0:
            return _h(u, p.hm1_pos, p.hm2_pos, p.hm1_neg, p.hm2_neg)
        return _h(u, p.ht1_pos, p.ht2_pos, p.ht1_neg, p.ht2_neg)

    def _f(self, x, hm: float, ht: float):
        p = self.p
        psi, phi, dpsi, dphi, wm, wt, z = x
        Fm = _thrust(wm, p.am_pos, p.bm_pos, p.am_neg, p.bm_neg)
        Ft = _thrust(wt, p.at_pos, p.bt_pos, p.at_neg, p.bt_neg)
        s, c = math.sin(psi), math.cos(psi)
        dwm = (hm - wm) / p.T_m
        dwt = (ht - wt) / p.T_t
        dz = (wm - z) / p.Tp
        if self.lock_psi:
            ddpsi = 0.0
        else:
            ddpsi = (p.l_m * Fm
                     - p.Mg * (s * math.cos(p.psi_h) - c * math.sin(p.psi_h))
                     - p.B1psi * dpsi - p.B2psi * _sign(dpsi)
                     - 0.5 * p.k_c * math.sin(2.0 * psi) * dphi * dphi
                     - p.Kgy * p.l_m * Fm * dphi * c) / p.I1
        if self.lock_phi:
            ddphi = 0.0
        else:
            cross = p.Kc * (p.T0 / p.Tp * wm + (1.0 - p.T0 / p.Tp) * z)
            cable = p.c1 * phi + p.c2 * phi * phi + p.c3 * phi ** 3
            ddphi = (p.l_t * Ft * c - p.B1phi * dphi - p.B2phi * _sign(dphi) - cable
                     + cross) / p.I2
        return (dpsi if not self.lock_psi else 0.0, dphi if not self.lock_phi else 0.0,
                ddpsi, ddphi, dwm, dwt, dz)

    def _stops(self) -> None:
        p, x = self.p, self.x
        if x[0] < p.psi_min or x[0] > p.psi_max:
            x[0] = min(max(x[0], p.psi_min), p.psi_max)
            x[2] = 0.0
        if x[1] < p.phi_min or x[1] > p.phi_max:
            x[1] = min(max(x[1], p.phi_min), p.phi_max)
            x[3] = 0.0

    def step(self, u_m: float, u_t: float) -> None:
        """Hold (u_m, u_t) over one period."""
        hm, ht = self._drive(0, u_m), self._drive(1, u_t)
        h = self.dt / self.n_sub
        f = self._f
        for _ in range(self.n_sub):
            x = self.x
            k1 = f(x, hm, ht)
            k2 = f([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)], hm, ht)
            k3 = f([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)], hm, ht)
            k4 = f([a + h * b for a, b in zip(x, k3, strict=True)], hm, ht)
            self.x = [a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                      for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
            self._stops()
        self.t += self.dt

    def rest_angle(self) -> float:
        """Where the unpowered beam hangs (psi_h, by construction)."""
        return self.p.psi_h


class Sensors:
    """4096-count encoders on both angles, Gaussian tacho noise (seeded)."""

    def __init__(self, counts: int = ENCODER_COUNTS, tacho_noise: float = 1.0,
                 seed: int = 0) -> None:
        self.step = 2.0 * math.pi / counts
        self.noise = float(tacho_noise)
        self.rng = np.random.default_rng(seed)

    def read(self, x) -> tuple[float, float, float, float]:
        q = self.step
        n = self.rng.standard_normal(2) * self.noise
        return (round(x[0] / q) * q, round(x[1] / q) * q, x[4] + n[0], x[5] + n[1])


def serve(plant: ForeignPlant, *, port: int = 0, sensors: Sensors | None = None,
          max_periods: int = 200_000, max_seconds: float = 600.0, idle_seconds: float = 5.0,
          record: str | None = None, ready=None) -> dict:
    """Serve ``plant`` in lock-step on 127.0.0.1:``port`` (docs/realtime.md).

    Command seq = k (the current period) is applied over one period and answered with
    measurement seq k + 1, t = (k + 1) dt; seq = -1 is a query answered with the current
    measurement; any other packet is dropped and counted (``size``, ``non_finite``,
    ``seq``, ``stale``, ``jump``). Stops by itself after ``max_periods`` periods,
    ``max_seconds`` s of wall time, or ``idle_seconds`` without a packet once a command
    was applied. ``record`` (a .npz path) receives the true state after every period.
    ``ready(port)`` is called once bound. Returns the summary.
    """
    sensors = sensors or Sensors()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.2)
    bound = sock.getsockname()[1]
    if ready is not None:
        ready(bound)
    dropped = {k: 0 for k in ("size", "non_finite", "seq", "stale", "jump")}
    k = 0
    queries = 0
    meas = sensors.read(plant.x)
    t_rec, x_rec, u_rec = [0.0], [list(plant.x)], [(0.0, 0.0)]
    start = time.monotonic()
    last = None
    why = "max_periods"
    try:
        while k < max_periods:
            now = time.monotonic()
            if now - start > max_seconds:
                why = "max_seconds"
                break
            if last is not None and now - last > idle_seconds:
                why = "idle"
                break
            try:
                data, addr = sock.recvfrom(256)
            except TimeoutError:
                continue
            if len(data) != COMMAND.size:
                dropped["size"] += 1
                continue
            seq, um, ut = COMMAND.unpack(data)
            if not all(math.isfinite(v) for v in (seq, um, ut)):
                dropped["non_finite"] += 1
                continue
            if seq != -1 and not (seq == int(seq) and 0 <= seq < 2**53):
                dropped["seq"] += 1
                continue
            if seq == -1:
                queries += 1
                sock.sendto(MEASUREMENT.pack(float(k), k * plant.dt, *meas), addr)
                continue
            if seq < k:
                dropped["stale"] += 1
                continue
            if seq > k:
                dropped["jump"] += 1
                continue
            plant.step(um, ut)
            k += 1
            last = time.monotonic()
            meas = sensors.read(plant.x)
            t_rec.append(k * plant.dt)
            x_rec.append(list(plant.x))
            u_rec.append((min(max(um, -plant.p.u_max), plant.p.u_max),
                          min(max(ut, -plant.p.u_max), plant.p.u_max)))
            sock.sendto(MEASUREMENT.pack(float(k), k * plant.dt, *meas), addr)
    finally:
        sock.close()
        if record:
            np.savez(record, t=np.array(t_rec), x=np.array(x_rec), u=np.array(u_rec))
    return {"port": bound, "periods": k, "queries": queries, "dropped": dropped,
            "stopped": why, "seconds": round(time.monotonic() - start, 3)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="serve the manual-form TRMS over UDP, lock-step")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="manual")
    ap.add_argument("--lock", choices=("none", "psi", "phi", "both"), default="none")
    ap.add_argument("--psi0", type=float, default=0.0)
    ap.add_argument("--phi0", type=float, default=0.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tacho-noise", type=float, default=1.0)
    ap.add_argument("--max-periods", type=int, default=200_000)
    ap.add_argument("--max-seconds", type=float, default=600.0)
    ap.add_argument("--idle-seconds", type=float, default=5.0)
    ap.add_argument("--record", default=None)
    a = ap.parse_args(argv)
    plant = ForeignPlant(VARIANTS[a.variant], psi0=a.psi0, phi0=a.phi0, lock=a.lock, dt=a.dt)

    def ready(port: int) -> None:
        print(json.dumps({"port": port}), flush=True)

    summary = serve(plant, port=a.port, sensors=Sensors(tacho_noise=a.tacho_noise,
                                                        seed=a.seed),
                    max_periods=a.max_periods, max_seconds=a.max_seconds,
                    idle_seconds=a.idle_seconds, record=a.record, ready=ready)
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
