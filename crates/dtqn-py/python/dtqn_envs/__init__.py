"""The eight domains of the DTQN paper as Gymnasium environments, stepped in Rust.

``import dtqn_envs`` registers every domain under Gymnasium's ``dtqn/`` namespace::

    import gymnasium, dtqn_envs
    env = gymnasium.make("dtqn/HeavenHell-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

``dtqn_envs.ids()`` lists the ids (each domain's ``CamelCase-v0`` id, its ``dtqn`` registry name
and the reference code's names where Gymnasium's id rules allow). ``DtqnVectorEnv`` steps N
copies in one call.
"""

from __future__ import annotations

from . import _core
from ._core import ResetNeeded, __version__
from .env import DtqnEnv
from .registration import ids, list_envs, register_envs
from .vector import DtqnVectorEnv

__all__ = [
    "DtqnEnv",
    "DtqnVectorEnv",
    "ResetNeeded",
    "__version__",
    "ids",
    "list_envs",
    "register_envs",
]

register_envs()
