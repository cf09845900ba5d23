"""Registration of ``TwinRotor-v0`` with Gymnasium, guarded and cheap.

Importing this module imports neither Gymnasium nor the environment. ``register_envs()``
registers the id if Gymnasium can be imported and returns whether it did; it is
idempotent. ``twinrotor.gym`` calls it on import.

``import twinrotor`` calls ``register_on_gymnasium_import()``: if Gymnasium is already
imported it registers at once, otherwise it waits for Gymnasium's own import (a one-shot
import hook), so ``TwinRotor-v0`` is available whichever of the two a user imports first,
while the simulation path never pays for importing Gymnasium (about 100 ms).

(Gymnasium >= 1.0 no longer loads plugins from the ``gymnasium.envs`` entry-point group,
so registration has to happen on import.)
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

__all__ = ["ENV_ID", "register_envs", "register_on_gymnasium_import"]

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


class _RegisterAfterImport(importlib.abc.MetaPathFinder):
    """Finds nothing itself; wraps Gymnasium's loader so registration follows its import."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None and hasattr(spec.loader, "exec_module"):
            exec_module = spec.loader.exec_module

            def exec_then_register(module):
                exec_module(module)
                register_envs()

            spec.loader.exec_module = exec_then_register
        return spec


def register_on_gymnasium_import() -> None:
    """Register now if Gymnasium is imported, else right after it is (never imports it)."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _RegisterAfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterImport())
