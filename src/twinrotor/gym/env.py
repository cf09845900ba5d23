"""``TwinRotorEnv``: the TRMS as a Gymnasium environment for learning controllers.

Spaces (float64 throughout, so a policy sees the simulator's numbers unrounded; wrap
with ``gymnasium.wrappers.DtypeObservation`` for float32):

* action: ``Box(-1, 1, (2,))`` = [u_m, u_t] / u_max (or volts, ``normalize_actions=False``);
  out-of-range actions are saturated, as the plant saturates its input at +-u_max.
* observation: ``Box(low, high, (12,))`` = [psi, phi, dpsi, dphi, omega_m, omega_t,
  psi*, phi*, dpsi*, dphi*, ddpsi*, ddphi*] (rad, rad/s, rad/s^2; see
  :data:`~twinrotor.gym.config.OBSERVATION_NAMES`): the true state and the reference with
  its first and second derivatives at the same instant, clipped to finite bounds
  (:meth:`EnvConfig.observation_bounds`, far beyond what the plant reaches).

Reward, termination, truncation and every option: :class:`~twinrotor.gym.config.EnvConfig`.
``reset(seed=..., options=...)`` draws parameters, reference and initial state from
``np_random`` (:func:`~twinrotor.gym.episode.sample_episode`; options ``state``,
``reference``, ``params``). Step info: ``time`` (s, t_{k+1}), ``voltage`` (V, applied
over the step), ``at_stop`` and ``diverged``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from twinrotor.gym.config import N_OBS, EnvConfig
from twinrotor.gym.episode import Episode, sample_episode
from twinrotor.gym.kernels import AT_STOP, DIVERGED, env_step, observe

__all__ = ["TwinRotorEnv"]


class TwinRotorEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """Track a reference with the TRMS; see the module docstring and :class:`EnvConfig`.

    ``TwinRotorEnv(config=None, render_mode=None, **options)``: ``options`` are
    :class:`EnvConfig` fields overriding ``config`` (e.g. ``dt=0.02``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 100}

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **options: Any
    ) -> None:
        self.config = EnvConfig.from_kwargs(config, **options)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / self.config.dt)}
        bound = self.config.action_bounds()
        self.action_space = spaces.Box(-bound, bound, shape=(2,), dtype=np.float64)
        self._low, self._high = self.config.observation_bounds()
        self.observation_space = spaces.Box(self._low, self._high, dtype=np.float64)
        self._cfg = self.config.kernel_vector()
        self._ref = np.empty(6)
        self._obs = np.empty(N_OBS)
        self._u = np.zeros(2)
        self._x = np.zeros(6)
        self._k = 0
        self._done: str | None = None
        self._warned = False
        self._episode: Episode | None = None
        self._renderer: Any = None

    # -- gymnasium API ----------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._episode = sample_episode(self.np_random, self.config, options)
        self._ref_vec = self._episode.reference.to_vector()
        self._ref_kind = int(self._episode.reference.kind)
        self._p = self._episode.params
        self._x = self._episode.x0.copy()
        self._k = 0
        self._done: str | None = None
        self._warned = False
        self._u[:] = 0.0
        observe(self._x, self._ref_kind, self._ref_vec, 0.0, self._low, self._high, self._ref,
                self._obs)
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), {"reference": self._episode.reference_label}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) [u_m, u_t], got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite [u_m, u_t], got {a.tolist()}")
        if self._done is not None and not self._warned:  # as Gymnasium's CartPole: warn once
            gymnasium.logger.warn(
                f"You are calling 'step()' even though this environment has already "
                f"returned {self._done} = True. You should always call 'reset()' once "
                f"you receive '{self._done} = True' -- any further steps are undefined "
                "behavior.")
            self._warned = True
        reward, status = env_step(
            self._x, a[0], a[1], self._p, self._ref_kind, self._ref_vec, self._k, self._cfg,
            self._low, self._high, self._ref, self._obs, self._u,
        )
        self._k += 1
        terminated = status != 0
        truncated = not terminated and self._k >= self.config.max_episode_steps
        if self._done is None and (terminated or truncated):
            self._done = "terminated" if terminated else "truncated"
        info = {
            "time": self._k * self.config.dt,
            "voltage": self._u.copy(),
            "at_stop": status == AT_STOP,
            "diverged": status == DIVERGED,
        }
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), float(reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render_mode; use "
                "TwinRotorEnv(render_mode='rgb_array') or gymnasium.make(..., render_mode=...)"
            )
            return None
        if self._renderer is None:
            from twinrotor.gym.render import Renderer

            self._renderer = Renderer(self.config.nominal, human=self.render_mode == "human")
        frame = self._renderer.draw(self._x, self._ref, self._u, self._k * self.config.dt)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- read-only views ------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """Copy of the true state [psi, phi, dpsi, dphi, omega_m, omega_t] (unclipped)."""
        return self._x.copy()

    @property
    def time(self) -> float:
        """Time of the current observation, t_k = k dt (s)."""
        return self._k * self.config.dt

    @property
    def episode(self) -> Episode | None:
        """The current episode's draws: x0, reference, packed parameters."""
        return self._episode

    def set_state(self, x: np.ndarray) -> None:
        """Overwrite the true state (for rendering tests and what-if studies)."""
        self._x[:] = np.asarray(x, dtype=np.float64)
        observe(self._x, self._ref_kind, self._ref_vec, self.time, self._low, self._high,
                self._ref, self._obs)
