"""Typed interface of the Rust extension module ``dtqn_envs._core`` (crates/dtqn-py/src)."""

from typing import Any, Optional, Sequence

import numpy as np
import numpy.typing as npt

__version__: str

class ResetNeeded(RuntimeError):
    """``step`` on an episode that has ended (or was never reset)."""

def list_envs() -> list[dict[str, Any]]:
    """Every registered domain: ``name``, ``gymnasium_id``, ``aliases``, ``description``,
    ``title``, ``max_episode_steps``, ``observation``, ``n_actions``."""

class Env:
    """One environment: a registry name or alias, or ``pomdp:PATH``."""

    def __init__(self, name: str, time_limit: Optional[int] = None) -> None: ...
    @staticmethod
    def recorded(episode_json: str) -> "Env":
        """A replay of the domain a recorded conformance episode ran on."""
    @property
    def name(self) -> str: ...
    @property
    def n_actions(self) -> int: ...
    @property
    def max_episode_steps(self) -> Optional[int]: ...
    @property
    def has_rgb(self) -> bool: ...
    def observation_space(self) -> dict[str, Any]:
        """``{"kind": "discrete", "n"}``, ``{"kind": "multi_discrete", "nvec"}`` or
        ``{"kind": "box", "dim", "low", "high"}``."""
    def reset(self, seed: Optional[int] = None) -> Any:
        """The first observation: ``int``, ``int64[d]`` or ``float32[d]``."""
    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """``(observation, reward, terminated, truncated, info)``."""
    def render(self) -> str: ...
    def render_rgb(self) -> Optional[npt.NDArray[np.uint8]]: ...
    def get_state(self) -> str: ...
    def set_state(self, state_json: str) -> None: ...
    def restore_recorded(self, state_json: str) -> Any: ...
    def expect_step(self, record_json: str) -> None: ...

class VectorEnv:
    """``num_envs`` environments of one domain, stepped in one call (NEXT_STEP autoreset)."""

    def __init__(self, name: str, num_envs: int, time_limit: Optional[int] = None) -> None: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def n_actions(self) -> int: ...
    @property
    def max_episode_steps(self) -> Optional[int]: ...
    def observation_space(self) -> dict[str, Any]: ...
    def reset(self, seeds: Sequence[Optional[int]]) -> np.ndarray: ...
    def step(
        self, actions: npt.NDArray[np.int64]
    ) -> tuple[
        np.ndarray,
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
    ]:
        """``(observations, rewards, terminated, truncated, success, has_success)``."""
    def render(self, index: int) -> str: ...
