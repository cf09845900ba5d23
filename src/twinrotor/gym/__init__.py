"""Gymnasium environments of the TRMS (optional extra ``gym``: ``pip install '.[gym]'`` in a clone).

``TwinRotorEnv`` (single), ``TwinRotorVectorEnv`` (native batch), ``EnvConfig`` (every
option, documented once) and ``TwinRotor-v0`` registered with Gymnasium on import when
Gymnasium is installed. The classes are imported lazily, so importing this package
without Gymnasium installed is harmless until one of them is used.
"""

from __future__ import annotations

from typing import Any

from twinrotor.gym.registration import ENV_ID, register_envs, register_on_gymnasium_import

__all__ = ["ENV_ID", "EnvConfig", "TwinRotorEnv", "TwinRotorVectorEnv", "register_envs"]

_LAZY = {
    "TwinRotorEnv": "twinrotor.gym.env",
    "TwinRotorVectorEnv": "twinrotor.gym.vector",
    "EnvConfig": "twinrotor.gym.config",
}

register_on_gymnasium_import()


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        try:
            module = importlib.import_module(_LAZY[name])
        except ImportError as exc:
            raise ImportError(
                f"twinrotor.gym.{name} needs Gymnasium: pip install '.[gym]' in a clone of "
                f"twinrotor ({exc})"
            ) from exc
        return getattr(module, name)
    raise AttributeError(f"module 'twinrotor.gym' has no attribute {name!r}")
