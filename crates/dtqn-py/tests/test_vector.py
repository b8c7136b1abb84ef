"""The vector form: N sub-environments stepped in Rust, equal to N single environments."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import dtqn_envs
from dtqn_envs import DtqnVectorEnv, ResetNeeded

IDS = [e["gymnasium_id"] for e in dtqn_envs.list_envs()]


def make_vec(env_id: str, n: int, **kw) -> DtqnVectorEnv:
    return gymnasium.make_vec(
        f"dtqn/{env_id}", num_envs=n, vectorization_mode="vector_entry_point", **kw
    )


@pytest.mark.parametrize("env_id", IDS)
def test_the_vector_form_equals_single_environments_with_next_step_autoreset(env_id: str) -> None:
    n, steps = 4, 300
    vec = make_vec(env_id, n)
    assert isinstance(vec, DtqnVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    singles = [gymnasium.make(f"dtqn/{env_id}") for _ in range(n)]
    obs, infos = vec.reset(seed=40)
    assert obs in vec.observation_space and infos == {}
    single_obs = [e.reset(seed=40 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.array(single_obs))
    rng = np.random.default_rng(0)
    autoreset = np.zeros(n, dtype=bool)
    for t in range(steps):
        actions = rng.integers(0, vec.single_action_space.n, size=n)
        obs, reward, term, trunc, infos = vec.step(actions)
        assert obs.dtype == vec.single_observation_space.dtype
        assert obs in vec.observation_space
        for i, env in enumerate(singles):
            if autoreset[i]:
                # Gymnasium's NEXT_STEP: this step resets, ignores the action, reward 0.
                o, r, te, tr, info = env.reset()[0], 0.0, False, False, {}
            else:
                o, r, te, tr, info = env.step(int(actions[i]))
            np.testing.assert_array_equal(obs[i], o, err_msg=f"{env_id} t={t} env {i}")
            assert (reward[i], term[i], trunc[i]) == (r, te, tr), (env_id, t, i)
            if "is_success" in info:
                assert infos["_is_success"][i] and infos["is_success"][i] == info["is_success"]
            elif "_is_success" in infos:
                assert not infos["_is_success"][i]
        autoreset = term | trunc


def test_shapes_dtypes_and_seeds() -> None:
    vec = DtqnVectorEnv(8, name="heavenhell")
    obs, _ = vec.reset(seed=[1, 2, 3, 4, 5, 6, 7, 8])
    assert obs.shape == (8,) and obs.dtype == np.int64
    grid = DtqnVectorEnv(3, name="gv-memory-7x7")
    assert grid.reset(seed=0)[0].shape == (3, 6)
    car = DtqnVectorEnv(5, name="car-flag")
    o, _ = car.reset(seed=0)
    assert o.shape == (5, 3) and o.dtype == np.float32
    # A list of seeds is a seed per sub-environment; `seed=s` is s, s+1, …
    a = DtqnVectorEnv(3, name="gv-memory-four-rooms-7x7").reset(seed=[5, 6, 7])[0]
    b = DtqnVectorEnv(3, name="gv-memory-four-rooms-7x7").reset(seed=5)[0]
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="2 seeds for 3 environments"):
        DtqnVectorEnv(3, name="heavenhell").reset(seed=[1, 2])


def test_bad_input_is_an_exception_and_moves_no_sub_environment() -> None:
    vec = DtqnVectorEnv(3, name="memory-cards")
    with pytest.raises(ResetNeeded):
        vec.step(np.zeros(3, dtype=np.int64))
    vec.reset(seed=0)
    state = [vec._core.render(i) for i in range(3)]
    with pytest.raises(ValueError, match="environment 2: action 10 is out of range"):
        vec.step(np.array([0, 1, 10]))
    with pytest.raises(ValueError, match="2 actions for 3 environments"):
        vec.step(np.array([0, 1]))
    with pytest.raises(TypeError, match="actions are integers"):
        vec.step(np.array([0.5, 1.0, 2.0]))
    assert [vec._core.render(i) for i in range(3)] == state
    # The refused calls changed nothing: the next step is a fresh twin's.
    twin = DtqnVectorEnv(3, name="memory-cards")
    twin.reset(seed=0)
    a = np.array([0, 1, 2])
    for x, y in zip(vec.step(a)[:4], twin.step(a)[:4]):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match="num_envs must be at least 1"):
        DtqnVectorEnv(0, name="heavenhell")
