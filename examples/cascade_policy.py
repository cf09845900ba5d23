"""The paper's cascade controller (Eqs. 55-64) as a policy acting through the gym env.

The observation holds the true state and the reference with its first and second
derivatives (see ``twinrotor.gym.config.OBSERVATION_NAMES``): exactly what the cascade
needs, so the policy is the compiled ``controller_step`` applied to the observation,
its voltage divided by u_max to give the normalised action.

Run:  python examples/cascade_policy.py [--seconds 60] [--frame out.png]
"""

from __future__ import annotations

import argparse

import numpy as np

from twinrotor.control.designs import CascadeController
from twinrotor.control.dispatch import DIAG_SIZE, controller_step
from twinrotor.gym import TwinRotorEnv


class CascadePolicy:
    """obs -> normalised action, through the same kernel the simulator runs."""

    def __init__(self, design: CascadeController | None = None, dt: float = 0.01,
                 u_max: float = 2.5) -> None:
        self.design = design or CascadeController()
        self.dt = dt
        self.u_max = u_max
        self._gains = self.design.gains_vector()
        self._params = self.design.params_vector()
        self._cstate = self.design.initial_state().copy()
        self._diag = np.full(DIAG_SIZE, np.nan)

    def reset(self) -> None:
        self._cstate = self.design.initial_state().copy()

    def __call__(self, obs: np.ndarray, t: float = 0.0) -> np.ndarray:
        u_m, u_t, status = controller_step(
            self.design.kind, t, obs[:6], obs[6:12], self._gains, self._params,
            self._cstate, self.dt, self._diag,
        )
        if status:
            raise RuntimeError(f"cascade failed at t = {t} s (status {status})")
        return np.array([u_m, u_t]) / self.u_max


def rollout(seconds: float = 60.0, dt: float = 0.01, substeps: int = 10,
            render: bool = False) -> dict[str, np.ndarray]:
    """Paper reference, start at rest at q = 0, no noise; returns the observations."""
    env = TwinRotorEnv(
        dt=dt, substeps=substeps, episode_time=seconds, reference="paper",
        init_spread=(0.0,) * 6, terminate_at_stops=False,
        render_mode="rgb_array" if render else None,
    )
    policy = CascadePolicy(dt=dt, u_max=env.config.u_max)
    obs, _ = env.reset(seed=0)
    observations, actions, rewards = [obs], [], []
    done = False
    while not done:
        action = policy(obs, env.time)
        obs, reward, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        done = terminated or truncated
    out = {"obs": np.array(observations), "action": np.array(actions),
           "reward": np.array(rewards)}
    if render:
        out["frame"] = env.render()
    env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0,
                        help="simulated time of the rollout in s (default 60)")
    parser.add_argument("--frame", help="write the last frame to this PNG file")
    args = parser.parse_args()
    run = rollout(args.seconds, render=bool(args.frame))
    obs = run["obs"]
    err = obs[:, :2] - obs[:, 6:8]
    print(f"{len(run['reward'])} steps, return {run['reward'].sum():.3f}")
    print(f"RMS tracking error: psi {np.sqrt(np.mean(err[:, 0] ** 2)):.4f} rad, "
          f"phi {np.sqrt(np.mean(err[:, 1] ** 2)):.4f} rad")
    if args.frame:
        import matplotlib.pyplot as plt

        plt.imsave(args.frame, run["frame"])
        print(f"frame written to {args.frame}")


if __name__ == "__main__":
    main()
