"""Sampled (ZOH) loop vs the continuous-time cascade: max |q difference| per controller period.

Prints the numbers quoted in the README (section Accuracy). Run: python benchmarks/sampling_difference.py
"""
import numpy as np

import twinrotor as tr
from twinrotor.simulation.accuracy import integrate_continuous

cfg = tr.simulate(duration=0.001).config
times, states = integrate_continuous(cfg, np.zeros(6), 0.0, 20.0, rtol=1e-10, atol=1e-12)
for period in (0.0005, 0.001, 0.002, 0.004, 0.01):
    r = tr.simulate(duration=20.0, dt=period)
    tt = r.t
    s = np.array([np.interp(tt, times, states[:, i]) for i in range(2)]).T
    d = np.abs(r.record[:, 1:3] - s)
    late = tt >= 10
    print(f"dt={period*1e3:g} ms: start max |dpsi|={d[~late,0].max():.2e} |dphi|={d[~late,1].max():.2e}; t>=10: {d[late,0].max():.2e} {d[late,1].max():.2e}")
