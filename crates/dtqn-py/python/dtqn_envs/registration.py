"""Gymnasium ids for every domain of the dtqn-envs registry (read from it, not listed here)."""

from __future__ import annotations

from typing import Any

import gymnasium
from gymnasium.envs.registration import ENV_ID_RE

from . import _core

NAMESPACE = "dtqn"
_ENTRY = "dtqn_envs.env:DtqnEnv"
_VECTOR_ENTRY = "dtqn_envs.vector:DtqnVectorEnv"
_POMDP_ID = "Pomdp-v0"


def list_envs() -> list[dict[str, Any]]:
    """Every domain: ``name``, ``gymnasium_id``, ``aliases``, ``description``, ``title``,
    ``max_episode_steps``, ``observation``, ``n_actions``."""
    return _core.list_envs()


def _names(info: dict[str, Any]) -> list[str]:
    """The ids of one domain: its Gymnasium id first, then its registry name and aliases that
    are valid Gymnasium ids."""
    out = [info["gymnasium_id"], info["name"]]
    out += [a for a in info["aliases"] if ENV_ID_RE.fullmatch(a) and a not in out]
    return out


def ids() -> list[str]:
    """Every id ``import dtqn_envs`` registers, ``dtqn/Pomdp-v0`` last."""
    out = [f"{NAMESPACE}/{n}" for info in list_envs() for n in _names(info)]
    return out + [f"{NAMESPACE}/{_POMDP_ID}"]


def register_envs() -> None:
    """Registers every id with Gymnasium (again on a second call: harmless)."""
    for info in list_envs():
        for n in _names(info):
            env_id = f"{NAMESPACE}/{n}"
            if env_id in gymnasium.registry:
                continue
            gymnasium.register(
                id=env_id,
                entry_point=_ENTRY,
                vector_entry_point=_VECTOR_ENTRY,
                kwargs={"name": info["name"]},
                # The environment applies its own time limit (the one dtqn trains with).
                max_episode_steps=None,
            )
    pomdp = f"{NAMESPACE}/{_POMDP_ID}"
    if pomdp not in gymnasium.registry:
        gymnasium.register(
            id=pomdp, entry_point=_ENTRY, vector_entry_point=_VECTOR_ENTRY, kwargs={"name": "pomdp"}
        )
