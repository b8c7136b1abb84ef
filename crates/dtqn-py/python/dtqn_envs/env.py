"""One environment of the paper as a ``gymnasium.Env``."""

from __future__ import annotations

from typing import Any, Optional, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _core


def observation_space(core: _core.Env | _core.VectorEnv | dict) -> spaces.Space:
    """The Gymnasium space a core environment's observations lie in."""
    d = core if isinstance(core, dict) else core.observation_space()
    if d["kind"] == "discrete":
        return spaces.Discrete(d["n"])
    if d["kind"] == "multi_discrete":
        return spaces.MultiDiscrete(np.array(d["nvec"], dtype=np.int64))
    return spaces.Box(
        low=np.array(d["low"], dtype=np.float32),
        high=np.array(d["high"], dtype=np.float32),
        dtype=np.float32,
    )


def registry_name(
    name: Optional[str],
    path: Optional[str] = None,
    pairs: Optional[int] = None,
    delay: Optional[int] = None,
) -> str:
    """The dtqn-envs registry name for Gymnasium's keyword arguments.

    ``path`` loads a ``.pomdp`` file (``dtqn/Pomdp-v0``); ``pairs`` sizes Memory Cards and
    ``delay`` the cue corridor.
    """
    if path is not None:
        if name not in (None, "pomdp"):
            raise ValueError(f"path= is for dtqn/Pomdp-v0, not for {name}")
        return f"pomdp:{path}"
    if name in (None, "pomdp"):
        raise ValueError("dtqn/Pomdp-v0 needs path=: the .pomdp file to load")
    if pairs is not None:
        if name != "memory-cards":
            raise ValueError(f"pairs= sizes Memory Cards, not {name}")
        return f"memory-cards-{int(pairs)}"
    if delay is not None:
        if name != "cue-corridor":
            raise ValueError(f"delay= sizes the cue corridor, not {name}")
        return f"cue-corridor-{int(delay)}"
    return name


class DtqnEnv(gymnasium.Env):
    """A domain of the DTQN paper, stepped in Rust (``dtqn-envs``).

    Build it with ``gymnasium.make("dtqn/HeavenHell-v0")`` (``dtqn_envs.ids()`` lists every
    id). Observations: an ``int`` for ``Discrete`` spaces (HeavenHell, Hallway, ``.pomdp``
    files), an ``int64`` array for ``MultiDiscrete`` (Gridverse, Memory Cards), a ``float32``
    array for ``Box`` (Car Flag). The time limit is the one ``dtqn`` trains with (Gridverse
    500, Car Flag 200, Memory Cards 50, none for the POMDPs): the last step of a limited
    episode has ``truncated=True``. ``info["is_success"]`` is set where the original sets it
    (Car Flag, Memory Cards).

    Args:
        name: a dtqn-envs registry name or alias (set by the registered id).
        path: a ``.pomdp`` file (``dtqn/Pomdp-v0``).
        time_limit: steps per episode; ``None`` keeps the domain's default, ``0`` removes it.
        render_mode: ``"ansi"`` (text) everywhere, ``"rgb_array"`` for Gridverse.
        pairs: number of card pairs (Memory Cards only).
        delay: blank steps between cue and choice (cue corridor only).
    """

    # What Gymnasium reads before building one; an instance lists only what its domain draws.
    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        name: Optional[str] = None,
        path: Optional[str] = None,
        time_limit: Optional[int] = None,
        render_mode: Optional[str] = None,
        pairs: Optional[int] = None,
        delay: Optional[int] = None,
        *,
        _core_env: Optional[_core.Env] = None,
    ) -> None:
        self._core = _core_env or _core.Env(registry_name(name, path, pairs, delay), time_limit)
        modes = ["ansi", "rgb_array"] if self._core.has_rgb else ["ansi"]
        self.metadata = {"render_modes": modes, "render_fps": 4}
        if render_mode is not None and render_mode not in modes:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported by {self._core.name}: use one of {modes}"
            )
        self.render_mode = render_mode
        self.observation_space = observation_space(self._core)
        self.action_space = spaces.Discrete(self._core.n_actions)
        self._seeded = False
        # `step` is the core's own method: no Python frame between the caller and Rust (the
        # class's `step` below documents it and is what a subclass overrides).
        if type(self).step is DtqnEnv.step:
            self.step = self._core.step  # type: ignore[method-assign]

    @property
    def max_episode_steps(self) -> Optional[int]:
        """The time limit this environment applies (``None``: none)."""
        return self._core.max_episode_steps

    @property
    def name(self) -> str:
        """The dtqn-envs registry name."""
        return self._core.name

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None
    ) -> tuple[Any, dict[str, Any]]:
        """Starts an episode. ``seed`` reseeds the environment; without one the first reset
        draws a seed from ``self.np_random`` and later ones continue the stream."""
        super().reset(seed=seed)
        if seed is None and not self._seeded:
            seed = int(self.np_random.integers(0, 2**63))
        self._seeded = True
        return self._core.reset(seed), {}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """One step: ``(observation, reward, terminated, truncated, info)``."""
        return self._core.step(action)

    def render(self) -> Any:
        """``ansi``: the state as text; ``rgb_array``: a ``uint8[H, W, 3]`` picture."""
        if self.render_mode == "rgb_array":
            return self._core.render_rgb()
        if self.render_mode == "ansi":
            return self._core.render()
        return None

    def get_state(self) -> str:
        """The whole dynamic state (random generator included) as JSON text."""
        return self._core.get_state()

    def set_state(self, state: str) -> None:
        """Restores a state from ``get_state``."""
        self._core.set_state(state)

    @classmethod
    def recorded(cls, episode_json: str, render_mode: Optional[str] = None) -> "DtqnEnv":
        """A replay of the domain a recorded conformance episode ran on (for tests: see
        ``restore_recorded`` and ``expect_step``)."""
        return cls(render_mode=render_mode, _core_env=_core.Env.recorded(episode_json))

    def restore_recorded(self, state_json: str) -> tuple[Any, dict[str, Any]]:
        """Replays only: starts an episode in a recorded start state."""
        return self._core.restore_recorded(state_json), {}

    def expect_step(self, record_json: str) -> None:
        """Replays only: the next step takes this record's random outcome."""
        self._core.expect_step(record_json)
