"""The staged fit: each experiment's lumped coefficients by simulation-error least squares.

For one experiment the model is simulated by the compiled simulator (``run_batch_kernel``
with the ``program`` controller replaying the logged voltages, the log's lock, no
noise) and ``scipy.optimize.least_squares`` minimises the weighted simulation error
sum_c sum_k ((y_c,sim(t_k) - y_c,meas(t_k)) / sigma_c)^2 over the channels the experiment
excites. sigma_c is the channel's noise level estimated from the data (second
differences), so the residuals are in units of noise.

The beam is lightly damped, so a free-run simulation over a whole log has a cost surface
full of local minima in the oscillation frequency. The fit therefore grows its horizon
(5 s, 15 s, the whole log), starting each horizon from the last estimate: a
continuation in the horizon, the simple cousin of multiple shooting for logs that start
at rest. The initial angle of a free axis is fitted too (a nuisance parameter: the
encoder reads it within half a count). A log whose voltages change only on a coarser
grid (the experiments' change on a 10 ms grid) is simulated on that grid
(``decimated``): ten times fewer steps, RK4 steps of at most 5 ms.

The Jacobian is taken by forward differences, all columns in one parallel batch; the
95 % intervals come from it at the optimum, cov = s^2 (J^T J)^-1 with s^2 the residual
variance.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from twinrotor.control.dispatch import PROGRAM, STATE_SIZE
from twinrotor.identify.data import Log
from twinrotor.identify.lumps import LUMPS, apply_lumps
from twinrotor.model.plant import LOCKS
from twinrotor.parameters import Parameters
from twinrotor.references import PaperReference
from twinrotor.simulation import layout as L
from twinrotor.simulation.kernel import run_batch_kernel

__all__ = ["StageFit", "fit_experiment", "noise_level", "simulate_log"]

CHANNEL_COLUMN = {"psi": L.COL_STATE, "phi": L.COL_STATE + 1,
                  "omega_m": L.COL_STATE + 4, "omega_t": L.COL_STATE + 5}
Z95 = 1.959963984540054
VERBOSE = 0
MAX_STEP = 5e-3  # s, the longest RK4 step of a decimated log's simulation


@dataclass
class StageFit:
    """One experiment's fit: free lumps, estimates, covariance (lump units), diagnostics."""

    experiment: str
    names: list[str]
    initial: np.ndarray
    estimate: np.ndarray
    covariance: np.ndarray
    nuisance: dict[str, float]
    condition: float
    n_residuals: int
    s2: float
    nfev: int

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def correlation(self) -> np.ndarray:
        s = self.std
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.covariance / np.outer(s, s)


def noise_level(y: np.ndarray) -> float:
    """A channel's white-noise std from its second differences (robust: MAD)."""
    d2 = np.diff(y, 2)
    mad = 1.4826 * np.median(np.abs(d2 - np.median(d2)))
    return float(max(mad / np.sqrt(6.0), 1e-4))


def _initial_state(log: Log, offsets: dict[str, float]) -> np.ndarray:
    d = log.data
    x0 = np.zeros(6)
    x0[0] = d["psi"][0] + offsets.get("psi0", 0.0)
    x0[1] = d["phi"][0] + offsets.get("phi0", 0.0)
    x0[4] = d["omega_m"][0] if d["u_m"][0] != 0.0 else 0.0
    x0[5] = d["omega_t"][0] if d["u_t"][0] != 0.0 else 0.0
    return x0


def decimated(log: Log, factors: tuple[int, ...] = (10, 5, 2)) -> Log:
    """``log`` on a grid q times coarser (the largest q of ``factors`` over whose blocks
    of q samples both voltages are constant, so the coarse zero-order hold replays them
    exactly), or ``log`` itself. The model is smooth between voltage changes and an
    RK4 step of up to ``MAX_STEP`` stays far below its time constants, so the fit
    simulates several times fewer steps for a negligible integration error (the beam's
    Coulomb friction switches sign within a step: the bound keeps that error small)."""
    u = np.column_stack([log.data["u_m"], log.data["u_t"]])[:-1]
    for q in factors:
        if log.n_steps % q == 0 and np.all(u.reshape(-1, q, 2) == u[::q, None, :]):
            step = log.dt / log.substeps
            per_step = min(q, max(1, round(MAX_STEP / step)))
            return dataclasses.replace(log, data={k: v[::q] for k, v in log.data.items()},
                                       dt=log.dt * q, substeps=log.substeps * q // per_step)
    return log


def simulate_log(log: Log, pvecs: np.ndarray, x0s: np.ndarray, n_steps: int | None = None
                 ) -> np.ndarray:
    """Records (runs, n_steps + 1, N_SIGNALS) of the log's voltages replayed on each plant
    vector of ``pvecs`` from each initial state of ``x0s``, with the log's lock."""
    n = log.n_steps if n_steps is None else n_steps
    runs = pvecs.shape[0]
    u = np.column_stack([log.data["u_m"], log.data["u_t"]])
    gains = np.ascontiguousarray(np.broadcast_to(u.T.ravel(), (runs, 2 * u.shape[0])))
    opts = np.zeros((runs, L.N_OPTIONS))
    opts[:, L.OPT_SEED] = -1.0
    opts[:, L.OPT_LOCK] = LOCKS[log.lock]
    reference = PaperReference()  # read by no one: the program kind has no feedback
    ref = reference.to_vector()
    record = np.empty((runs, n + 1, L.N_SIGNALS))
    status = np.zeros((runs, 2), dtype=np.int64)
    run_batch_kernel(np.ascontiguousarray(x0s), np.ascontiguousarray(pvecs), PROGRAM, gains,
                     np.ascontiguousarray(pvecs), np.zeros((runs, STATE_SIZE)),
                     reference.kind, np.ascontiguousarray(np.broadcast_to(ref, (runs,
                     ref.size))), (log.dt, n, log.substeps), 1, opts, record,
                     np.empty((runs, L.N_METRICS)), np.empty((runs, 6)), status)
    bad = status[:, 0] != 0
    record[bad] = np.nan
    return record


class _Problem:
    """Residuals and batched forward-difference Jacobian of one experiment's fit."""

    def __init__(self, logs: list[Log], base: Parameters, held: dict[str, float],
                 names: list[str], nuisance: list[tuple[int, str]]) -> None:
        self.sigma = [{c: noise_level(log.data[c]) for c in log.experiment.channels}
                      for log in logs]  # on the full grid: the noise of one sample
        self.logs, self.base, self.held, self.names, self.nuisance = (
            [decimated(log) for log in logs], base, held, names, nuisance)
        self.scale = np.array([held[n] for n in names])
        self.horizon = [log.n_steps for log in self.logs]

    def vectors(self, theta: np.ndarray) -> tuple[np.ndarray, list[dict[str, float]]]:
        k = len(self.names)
        values = dict(self.held)
        values.update({n: theta[i] * self.scale[i] for i, n in enumerate(self.names)})
        p = apply_lumps(self.base, values).to_vector()
        offsets: list[dict[str, float]] = [{} for _ in self.logs]
        for j, (log_index, name) in enumerate(self.nuisance):
            offsets[log_index][name] = theta[k + j]
        return p, offsets

    def residuals_many(self, thetas: list[np.ndarray]) -> np.ndarray:
        """Residual vectors (len(thetas), N) of several parameter points, one batch per log."""
        built = [self.vectors(th) for th in thetas]
        pv = np.array([b[0] for b in built])
        out = []
        for i, log in enumerate(self.logs):
            x0s = np.array([_initial_state(log, b[1][i]) for b in built])
            n = self.horizon[i]
            rec = simulate_log(log, pv, x0s, n)
            for c in log.experiment.channels:
                meas = log.data[c][: n + 1]
                out.append((rec[:, :, CHANNEL_COLUMN[c]] - meas) / self.sigma[i][c])
        return np.concatenate(out, axis=1)

    def segments(self) -> list[int]:
        """Lengths of the residual vector's pieces (one per log and channel)."""
        return [h + 1 for h, log in zip(self.horizon, self.logs, strict=True)
                for _ in log.experiment.channels]

    def fun(self, theta: np.ndarray) -> np.ndarray:
        r = self.residuals_many([theta])[0]
        return np.where(np.isfinite(r), r, 1e6)

    def jac(self, theta: np.ndarray) -> np.ndarray:
        steps = np.where(np.arange(theta.size) < len(self.names), 1e-5 * np.abs(theta) + 1e-9,
                         1e-6)
        points = [theta] + [theta + steps[i] * np.eye(theta.size)[i] for i in range(theta.size)]
        r = self.residuals_many(points)
        return ((r[1:] - r[0]) / steps[:, None]).T


def fit_experiment(logs: list[Log], base: Parameters, held: dict[str, float],
                   names: list[str]) -> StageFit:
    """Fit the lumps ``names`` (the others stay at ``held``) to one experiment's logs."""
    exp = logs[0].experiment
    nuisance = [(i, "psi0") for i, log in enumerate(logs) if log.lock == "phi"]
    nuisance += [(i, "phi0") for i, log in enumerate(logs) if log.lock == "psi"]
    problem = _Problem(logs, base, held, names, nuisance)
    theta = np.r_[np.ones(len(names)), np.zeros(len(nuisance))]
    lower = np.r_[np.full(len(names), 1e-3), np.full(len(nuisance), -0.01)]
    upper = np.r_[np.full(len(names), 1e3), np.full(len(nuisance), 0.01)]
    longest = max(log.duration for log in logs)
    horizons = [longest] if exp.name == "rotors" else [
        *[h for h in (5.0, 15.0) if h < longest], longest]
    nfev = 0
    for h in horizons:
        problem.horizon = [min(log.n_steps, round(h / log.dt)) for log in problem.logs]
        sol = least_squares(problem.fun, theta, jac=problem.jac, bounds=(lower, upper),
                            x_scale=np.r_[np.ones(len(names)), np.full(len(nuisance), 1e-3)],
                            method="trf", xtol=1e-6, ftol=1e-8, gtol=1e-8, max_nfev=40,
                            verbose=VERBOSE)
        theta, nfev = sol.x, nfev + sol.nfev
    jac = problem.jac(theta)
    resid = problem.fun(theta)
    n_res, n_par = resid.size, theta.size
    s2 = float(resid @ resid / max(1, n_res - n_par))
    jtj = jac.T @ jac
    cov_theta = s2 * correlation_inflation(resid, problem.segments()) * np.linalg.pinv(jtj)
    k = len(names)
    scale = problem.scale
    cov = cov_theta[:k, :k] * np.outer(scale, scale)
    col = np.linalg.norm(jac[:, :k], axis=0)
    normalised = jac[:, :k] / np.where(col > 0, col, 1.0)
    sv = np.linalg.svd(normalised, compute_uv=False)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
    return StageFit(exp.name, list(names), scale.copy(), theta[:k] * scale, cov,
                    {f"{logs[i].path}:{n}": float(theta[k + j]) for j, (i, n) in
                     enumerate(nuisance)}, condition, n_res, s2, nfev)


def correlation_inflation(resid: np.ndarray, lengths: list[int], max_lag: int = 5000) -> float:
    """Variance inflation 1 + 2 sum_k rho_k of correlated residuals (rho_k their
    autocorrelation, summed up to its first non-positive lag), averaged over the pieces.

    Quantized encoders on a slowly moving beam give residuals that stay put for many
    samples: treating them as white would make the intervals far too narrow.
    """
    factors, weights, at = [], [], 0
    for n in lengths:
        r = resid[at:at + n] - resid[at:at + n].mean()
        at += n
        spec = np.fft.rfft(r, 2 * n)
        acf = np.fft.irfft(spec * np.conj(spec))[: min(n, max_lag)]
        if acf[0] <= 0:
            continue
        rho = acf[1:] / acf[0]
        stop = np.argmax(rho <= 0) if np.any(rho <= 0) else rho.size
        factors.append(1.0 + 2.0 * float(rho[:stop].sum()))
        weights.append(float(acf[0]))
    return float(np.average(factors, weights=weights)) if factors else 1.0


def determined(logs: list[Log], base: Parameters, held: dict[str, float],
               names: list[str]) -> list[str]:
    """The lumps among ``names`` whose Jacobian column at the start is not zero: the
    logs excite them at all."""
    problem = _Problem(logs, base, held, names, [])
    jac = problem.jac(np.ones(len(names)))
    col = np.linalg.norm(jac, axis=0)
    return [n for n, c in zip(names, col, strict=True) if c > 1e-9 * max(col.max(), 1e-300)]


__all__ += ["LUMPS", "Z95", "determined"]
