"""The recorded episodes of the original Python environments, replayed through the Python API.

Each episode (one line of ``crates/dtqn-envs/tests/data/*.jsonl.gz``, the files the Rust tests
replay) is put in its recorded start state; every step goes through ``DtqnEnv.step`` with the
recorded action (and, for the stochastic domains, the recorded random outcome), and the
observation, reward, both flags and ``info["is_success"]`` must equal the recording exactly,
in the dtype of the declared space. The time limit is the environment's own.
"""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

from conftest import DATA, SHARED
from dtqn_envs import DtqnEnv, ResetNeeded

FILES = {
    "gv_memory_5x5": 100,
    "gv_memory_7x7": 100,
    "gv_memory_9x9": 100,
    "gv_memory_four_rooms_7x7": 100,
    "heavenhell_3": 104,
    "hallway": 104,
    "car_flag": 96,
    "memory_cards_5": 120,
}


def episodes(name: str) -> list[str]:
    with gzip.open(DATA / f"{name}.jsonl.gz", "rt") as f:
        return [line for line in f if line.strip()]


def expected_obs(env: DtqnEnv, value):
    """A recorded observation in the dtype of the environment's space."""
    space = env.observation_space
    if space.shape == ():
        return int(value)
    return np.asarray(value, dtype=space.dtype)


def same(got, want) -> bool:
    if isinstance(want, int):
        return type(got) is int and got == want
    return isinstance(got, np.ndarray) and got.dtype == want.dtype and np.array_equal(got, want)


def replay(line: str) -> None:
    """Replays one recorded episode; raises AssertionError naming the step and field."""
    ep = json.loads(line)
    env = DtqnEnv.recorded(line)
    obs, info = env.restore_recorded(json.dumps(ep["init"]["state"]))
    want = expected_obs(env, ep["init"]["obs"])
    assert same(obs, want), f"init.obs: expected {want!r}, got {obs!r}"
    assert obs in env.observation_space
    total = 0.0
    for i, rec in enumerate(ep["steps"]):
        env.expect_step(json.dumps(rec))
        obs, reward, terminated, truncated, info = env.step(rec["a"])
        want = expected_obs(env, rec["obs"])
        assert same(obs, want), f"step {i}: obs: expected {want!r}, got {obs!r}"
        assert obs in env.observation_space, f"step {i}: obs outside the space"
        assert reward == rec["r"], f"step {i}: r: expected {rec['r']}, got {reward}"
        assert terminated is rec["terminal"], f"step {i}: terminated"
        assert truncated is rec["truncated"], f"step {i}: truncated"
        assert info.get("is_success") == rec["info_success"], f"step {i}: info {info}"
        total += reward
        if terminated or truncated:
            assert i + 1 == len(ep["steps"]), f"step {i}: ended but the recording goes on"
            with pytest.raises(ResetNeeded):
                env.step(rec["a"])
    assert total == ep["summary"]["return"]


@pytest.mark.parametrize("name", sorted(FILES))
def test_every_recorded_episode_replays(name: str) -> None:
    lines = episodes(name)
    assert len(lines) == FILES[name]
    for k, line in enumerate(lines):
        try:
            replay(line)
        except AssertionError as e:
            raise AssertionError(f"{name} episode {k}: {e}") from None
    full = SHARED / f"{name}.jsonl"
    if full.exists():  # the full recorded set, where it sits beside the checkout
        for k, line in enumerate(full.read_text().splitlines()):
            if line.strip():
                replay(line)


def test_a_tampered_recording_fails_and_names_the_field() -> None:
    line = episodes("heavenhell_3")[0].replace('"r":0.0', '"r":0.5', 1)
    with pytest.raises(AssertionError, match="step 0: r: expected 0.5, got 0.0"):
        replay(line)
    # A recorded outcome the model gives probability zero is refused, not taken.
    ep = json.loads(episodes("hallway")[0])
    ep["steps"][0]["state"]["s_sampled"] = 59
    ep["steps"][0]["state"]["s"] = 59
    with pytest.raises(ValueError, match="next state 59 is impossible from state 36"):
        replay(json.dumps(ep))


def test_a_car_flag_observation_is_the_float32_of_the_recorded_double() -> None:
    line = episodes("car_flag")[0]
    ep = json.loads(line)
    env = DtqnEnv.recorded(line)
    obs, _ = env.restore_recorded(json.dumps(ep["init"]["state"]))
    assert obs.dtype == np.float32
    assert obs[0] == np.float32(ep["init"]["obs"][0])
