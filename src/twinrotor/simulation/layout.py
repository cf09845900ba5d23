"""Column, metric and option layouts shared by the compiled loop and its Python wrappers."""

from __future__ import annotations

SIGNALS = (
    "t", "psi", "phi", "dpsi", "dphi", "omega_m", "omega_t",
    "psi_ref", "phi_ref", "dpsi_ref", "dphi_ref", "omega_m_ref", "omega_t_ref",
    "u_m", "u_t", "gamma_psi", "gamma_phi",
)  # fmt: skip
N_SIGNALS = len(SIGNALS)

AXIS_METRICS = ("rms", "max", "rms_settled", "max_settled", "iae", "ise", "t_enter", "t_settle")
INPUT_METRICS = ("peak", "rms", "sat_fraction", "energy")
METRICS = tuple(f"e_{axis}_{m}" for axis in ("psi", "phi") for m in AXIS_METRICS) + tuple(
    f"{u}_{m}" for u in ("u_m", "u_t") for m in INPUT_METRICS
)
N_METRICS = len(METRICS)
METRIC_UNITS = {
    "rms": "rad", "max": "rad", "rms_settled": "rad", "max_settled": "rad",
    "iae": "rad s", "ise": "rad^2 s", "t_enter": "s", "t_settle": "s",
    "peak": "V", "sat_fraction": "-", "energy": "V^2 s",
}  # fmt: skip

# Options vector of the compiled loop (all floats; see SimulationOptions)
OPT_NOISE_PSI, OPT_NOISE_PHI, OPT_NOISE_OMEGA = 0, 1, 2
OPT_QUANT_PSI, OPT_QUANT_PHI = 3, 4
OPT_DELAY_STEPS = 5
OPT_TAU_PSI, OPT_TAU_PHI, OPT_TAU_STD = 6, 7, 8
OPT_SEED = 9
OPT_SETTLE_TIME, OPT_BAND = 10, 11
N_OPTIONS = 12

STATUS_OK = 0
STATUS_DIVERGED = 2
DIVERGENCE_LIMIT = 1e9  # |state entry| beyond this counts as blown up
