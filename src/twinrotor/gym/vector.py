"""``TwinRotorVectorEnv``: ``num_envs`` TRMS environments stepped by one compiled call.

A native :class:`gymnasium.vector.VectorEnv`: states, parameters and references live in
2-D arrays and ``env_step_batch`` advances all sub-environments in parallel (numba
``prange``), so a step costs one Python call whatever ``num_envs`` is.

Autoreset: **next-step** (``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``,
Gymnasium's default). When sub-env i ends (terminated or truncated) at step n, step n
returns its final observation; at step n + 1 its action is ignored, it is reset and
that step returns the first observation of the new episode with reward 0 and
``terminated = truncated = False``.

Seeding: ``reset(seed=s)`` seeds sub-env i with ``s + i`` (a list gives one seed each),
so sub-env i draws exactly what ``TwinRotorEnv().reset(seed=s + i)`` draws, and its
later autoresets continue from its own generator as a single env's unseeded resets do.
``options`` of ``reset`` apply to every reset sub-env; ``options["reset_mask"]``
(bool array) resets only the masked sub-envs.

Infos are arrays over sub-envs: ``time`` (s), ``voltage`` (V, shape (num_envs, 2)),
``at_stop``, ``diverged``; ``reset`` returns ``reference`` labels.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from twinrotor.gym.config import N_OBS, EnvConfig
from twinrotor.gym.episode import sample_episode
from twinrotor.gym.kernels import (
    AT_STOP,
    DIVERGED,
    env_step_batch,
    env_step_batch_serial,
    observe,
)
from twinrotor.parameters import VECTOR_SIZE
from twinrotor.references import VECTOR_SIZE as REF_SIZE

__all__ = ["PARALLEL_MIN_ENVS", "TwinRotorVectorEnv"]

#: With ``parallel=None`` the batch is stepped on all numba threads from this size on
PARALLEL_MIN_ENVS = 64


class TwinRotorVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~twinrotor.gym.env.TwinRotorEnv`, same config.

    ``parallel``: step the batch with ``prange`` on all numba threads (True), on one
    thread (False) or, by default, in parallel from :data:`PARALLEL_MIN_ENVS` envs on
    (below that, thread start-up and barrier costs exceed the work). Results are
    identical either way.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": [],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        config: EnvConfig | None = None,
        parallel: bool | None = None,
        **options: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if parallel is None:
            parallel = num_envs >= PARALLEL_MIN_ENVS
        self.parallel = bool(parallel)
        self._kernel = env_step_batch if self.parallel else env_step_batch_serial
        options.pop("render_mode", None)
        self.config = EnvConfig.from_kwargs(config, **options)
        self.num_envs = num_envs
        self.render_mode = None
        bound = self.config.action_bounds()
        self.single_action_space = spaces.Box(-bound, bound, shape=(2,), dtype=np.float64)
        self._low, self._high = self.config.observation_bounds()
        self.single_observation_space = spaces.Box(self._low, self._high, dtype=np.float64)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        n = num_envs
        self._cfg = self.config.kernel_vector()
        self._max_steps = self.config.max_episode_steps
        self._x = np.zeros((n, 6))
        self._p = np.tile(self.config.nominal.to_vector(), (n, 1))
        self._ref_kind = np.zeros(n, dtype=np.int64)
        self._ref_vec = np.zeros((n, REF_SIZE))
        self._k = np.zeros(n, dtype=np.int64)
        self._refs = np.empty((n, 6))
        self._obs = np.zeros((n, N_OBS))
        self._u = np.zeros((n, 2))
        self._status = np.zeros(n, dtype=np.int64)
        self._prev_done = np.zeros(n, dtype=bool)
        self._rngs: list[np.random.Generator] = []
        self._labels = [""] * n
        assert self._p.shape[1] == VECTOR_SIZE

    def _reset_one(self, i: int, options: dict[str, Any] | None) -> None:
        episode = sample_episode(self._rngs[i], self.config, options)
        self._x[i] = episode.x0
        self._p[i] = episode.params
        self._ref_kind[i] = episode.reference.kind
        self._ref_vec[i] = episode.reference.to_vector()
        self._k[i] = 0
        self._u[i] = 0.0
        self._labels[i] = episode.reference_label
        observe(self._x[i], self._ref_kind[i], self._ref_vec[i], 0.0, self._low, self._high,
                self._refs[i], self._obs[i])

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed if isinstance(seed, int) else None)
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"expected {n} seeds, got {len(seeds)}")
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(n, dtype=bool)), dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"reset_mask must have shape ({n},), got {mask.shape}")
        if not self._rngs:
            self._rngs = [seeding.np_random(seeds[i])[0] for i in range(n)]
        elif seed is not None:
            for i in np.flatnonzero(mask):
                if seeds[i] is not None:
                    self._rngs[i] = seeding.np_random(seeds[i])[0]
        for i in range(n):
            if not mask[i]:
                continue
            self._reset_one(i, options)
            self._prev_done[i] = False
        return self._obs.copy(), {"reference": np.array(self._labels)}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._rngs:
            raise RuntimeError("call reset() before step()")
        a = np.ascontiguousarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        restart = self._prev_done.copy()
        bad = ~np.isfinite(a).all(axis=1) & ~restart  # autoresetting rows ignore theirs
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"actions must be finite: row {i} is {a[i].tolist()}")
        terminated = np.empty(self.num_envs, dtype=bool)
        truncated = np.empty(self.num_envs, dtype=bool)
        reward = np.empty(self.num_envs)
        self._kernel(self._x, a, self._p, self._ref_kind, self._ref_vec, self._k, restart,
                     self._max_steps, self._cfg, self._low, self._high,
                     self._refs, self._obs, self._u, reward, self._status,
                     terminated, truncated)
        if restart.any():
            for i in np.flatnonzero(restart):
                self._reset_one(int(i), None)
        np.logical_or(terminated, truncated, out=self._prev_done)
        info = {
            "time": self._k * self.config.dt,
            "voltage": self._u.copy(),
            "at_stop": self._status == AT_STOP,
            "diverged": self._status == DIVERGED,
        }
        return self._obs.copy(), reward, terminated, truncated, info

    @property
    def states(self) -> np.ndarray:
        """Copy of the true states, shape (num_envs, 6)."""
        return self._x.copy()
