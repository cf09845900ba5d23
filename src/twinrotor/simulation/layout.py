"""Named layouts shared by the compiled loop and its Python wrappers.

Every compiled array that is addressed by position has its positions named here: the
record row (``COL_*``, derived from ``SIGNALS``), the online metric accumulators
(``ACC_*``), the finished metrics (``MET_*``, derived from ``METRICS``) and the options
vector (``OPT_*``). The kernels use only these names, so the layouts cannot drift apart.
"""

from __future__ import annotations

SIGNALS = (
    "t", "psi", "phi", "dpsi", "dphi", "omega_m", "omega_t",
    "psi_ref", "phi_ref", "dpsi_ref", "dphi_ref", "omega_m_ref", "omega_t_ref",
    "u_m", "u_t", "gamma_psi", "gamma_phi",
)  # fmt: skip
N_SIGNALS = len(SIGNALS)

# record row: t, the true state (6), the reference (4), the controller's diagnostics and
# the applied voltage
COL_T = SIGNALS.index("t")
COL_STATE = SIGNALS.index("psi")  # first of the six state columns, in state order
COL_REF = SIGNALS.index("psi_ref")  # first of psi*, phi*, dpsi*, dphi*
COL_OMEGA_M_REF = SIGNALS.index("omega_m_ref")
COL_OMEGA_T_REF = SIGNALS.index("omega_t_ref")
COL_U_M = SIGNALS.index("u_m")
COL_U_T = SIGNALS.index("u_t")
COL_GAMMA_PSI = SIGNALS.index("gamma_psi")
COL_GAMMA_PHI = SIGNALS.index("gamma_phi")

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

# finished metrics: axis a's block starts at MET_AXIS0 + a * MET_AXIS_STRIDE, input j's at
# MET_INPUT0 + j * MET_INPUT_STRIDE; the offsets within a block follow AXIS_METRICS and
# INPUT_METRICS
MET_AXIS0 = METRICS.index("e_psi_rms")
MET_AXIS_STRIDE = len(AXIS_METRICS)
MET_RMS, MET_MAX, MET_RMS_SETTLED, MET_MAX_SETTLED, MET_IAE, MET_ISE, MET_T_ENTER, MET_T_SETTLE = (
    AXIS_METRICS.index(m) for m in AXIS_METRICS
)
MET_INPUT0 = METRICS.index("u_m_peak")
MET_INPUT_STRIDE = len(INPUT_METRICS)
MET_PEAK, MET_U_RMS, MET_SAT_FRACTION, MET_ENERGY = (INPUT_METRICS.index(m) for m in INPUT_METRICS)

# online accumulators (``simulation.online_metrics``): one block per axis, then one per input
ACC_SUM_E2, ACC_MAX_E, ACC_SUM_E2_SETTLED, ACC_N_SETTLED = 0, 1, 2, 3
ACC_MAX_E_SETTLED, ACC_SUM_ABS_E, ACC_T_ENTER, ACC_K_LAST_OUT = 4, 5, 6, 7
ACC_AXIS_STRIDE = 8
ACC_INPUT0 = 2 * ACC_AXIS_STRIDE
ACC_PEAK_U, ACC_SUM_U2, ACC_N_SATURATED = 0, 1, 2
ACC_INPUT_STRIDE = 3
N_ACC = ACC_INPUT0 + 2 * ACC_INPUT_STRIDE

# options vector of the compiled loop (all floats; see SimulationOptions.to_vector)
OPT_NOISE_PSI, OPT_NOISE_PHI, OPT_NOISE_OMEGA = 0, 1, 2
OPT_QUANT_PSI, OPT_QUANT_PHI = 3, 4
OPT_DELAY_STEPS = 5
OPT_TAU_PSI, OPT_TAU_PHI, OPT_TAU_STD = 6, 7, 8
OPT_SEED = 9  # < 0: no random draws at all
OPT_SETTLE_TIME, OPT_BAND = 10, 11
# rate estimator (``simulation.estimators``): kind (EST_*), derivative cutoff (Hz), Kalman
# acceleration noise (rad/s^2), measurement std of psi and phi (rad), 1.0 to feed the
# controller's commanded accelerations gamma to the Kalman prediction
OPT_EST_KIND, OPT_EST_CUTOFF, OPT_EST_ACCEL_STD = 12, 13, 14
OPT_EST_MEAS_PSI, OPT_EST_MEAS_PHI, OPT_EST_GAMMA = 15, 16, 17
OPT_LOCK = 18  # axes pinned: model.plant.LOCK_* ([model] lock)
OPT_RECORD_MEASURED = 19  # > 0: the record's state columns hold the sensed signals
OPT_BIAS_OMEGA_M, OPT_BIAS_OMEGA_T = 20, 21  # rad/s, constant tacho offsets
N_OPTIONS = 22

ESTIMATORS = ("exact", "derivative", "kalman")  # OPT_EST_KIND = position in this tuple
EST_EXACT, EST_DERIVATIVE, EST_KALMAN = (ESTIMATORS.index(e) for e in ESTIMATORS)

STATUS_OK = 0
STATUS_DIVERGED = 2
DIVERGENCE_LIMIT = 1e9  # |state entry| beyond this counts as blown up
