"""Registration of ``TwinRotor-v0`` with Gymnasium, guarded and cheap.

Importing this module imports neither Gymnasium nor the environment. ``register_envs()``
registers the id if Gymnasium can be imported (about 60 ms on top of numpy)
and returns whether it did; it is idempotent. ``twinrotor.gym`` calls it on import, so
``gymnasium.make("twinrotor.gym:TwinRotor-v0")`` works with no other wiring.

(Gymnasium >= 1.0 no longer loads plugins from the ``gymnasium.envs`` entry-point group,
so registration has to happen on import.)
"""

from __future__ import annotations

__all__ = ["ENV_ID", "register_envs"]

ENV_ID = "TwinRotor-v0"
ENTRY_POINT = "twinrotor.gym.env:TwinRotorEnv"
VECTOR_ENTRY_POINT = "twinrotor.gym.vector:TwinRotorVectorEnv"


def register_envs() -> bool:
    """Register ``TwinRotor-v0`` (single and vector entry points) if Gymnasium is present."""
    try:
        import gymnasium
    except ImportError:
        return False

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT
        )
    return True
