"""N environments of one domain stepped inside Rust, as a ``gymnasium.vector.VectorEnv``."""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _core
from .env import observation_space, registry_name


class DtqnVectorEnv(VectorEnv):
    """``num_envs`` copies of a domain, one Python call per batch.

    Build it with ``gymnasium.make_vec("dtqn/GridverseMemory7x7-v0", num_envs=1024,
    vectorization_mode="vector_entry_point")`` or directly. Observations come as one array
    (``int64[N]`` for ``Discrete``, ``int64[N, d]`` for ``MultiDiscrete``, ``float32[N, d]`` for
    ``Box``), actions go in as one integer array. Autoreset follows Gymnasium 1.x's default
    (``AutoresetMode.NEXT_STEP``): the step after a sub-environment's episode ends resets it,
    ignores its action and returns the new episode's first observation with reward 0 and both
    flags ``False``. ``infos["is_success"]`` (with the mask ``infos["_is_success"]``) is present
    on steps where a sub-environment's original sets it.

    ``reset(seed=s)`` seeds sub-environment ``i`` with ``s + i``; a list gives one seed per
    sub-environment; without a seed the first reset draws them from ``self.np_random`` and later
    ones continue each sub-environment's stream.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["ansi"]}

    def __init__(
        self,
        num_envs: int,
        name: Optional[str] = None,
        path: Optional[str] = None,
        time_limit: Optional[int] = None,
        render_mode: Optional[str] = None,
        pairs: Optional[int] = None,
        delay: Optional[int] = None,
    ) -> None:
        if render_mode not in (None, "ansi"):
            raise ValueError(f"the vector form renders only as 'ansi', not {render_mode!r}")
        self._core = _core.VectorEnv(registry_name(name, path, pairs, delay), int(num_envs), time_limit)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.max_episode_steps = self._core.max_episode_steps
        self.single_observation_space = observation_space(self._core)
        self.single_action_space = spaces.Discrete(self._core.n_actions)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._seeded = False

    def reset(
        self,
        *,
        seed: Optional[Union[int, Sequence[Optional[int]]]] = None,
        options: Optional[dict[str, Any]] = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets every sub-environment; returns ``(observations, {})``."""
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
            seeds: list = [int(seed) + i for i in range(self.num_envs)]
        elif seed is None:
            super().reset(seed=None)
            if self._seeded:
                seeds = [None] * self.num_envs
            else:
                seeds = [int(s) for s in self.np_random.integers(0, 2**63, size=self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
        self._seeded = True
        return self._core.reset(seeds), {}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of every sub-environment (``actions``: ``N`` integers)."""
        a = np.asarray(actions)
        if a.dtype != np.int64:
            if a.dtype.kind not in "iub":
                raise TypeError(f"actions are integers, got an array of {a.dtype}")
            a = a.astype(np.int64)
        obs, reward, terminated, truncated, success, has_success = self._core.step(a.reshape(-1))
        infos: dict[str, Any] = {}
        if has_success.any():
            infos["is_success"] = success
            infos["_is_success"] = has_success
        return obs, reward, terminated, truncated, infos

    def render(self) -> Optional[tuple[str, ...]]:
        """``ansi``: every sub-environment's state as text."""
        if self.render_mode != "ansi":
            return None
        return tuple(self._core.render(i) for i in range(self.num_envs))
