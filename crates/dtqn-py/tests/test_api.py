"""The Gymnasium API of every domain: ids, spaces, seeding, time limits, rendering, errors."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dtqn_envs
from dtqn_envs import DtqnEnv, ResetNeeded

# Every domain `dtqn envs` lists, with its space and time limit as the originals declare them.
DOMAINS = {
    "Hallway-v0": ("hallway", gymnasium.spaces.Discrete(22), 5, None),
    "HeavenHell-v0": ("heavenhell", gymnasium.spaces.Discrete(16), 4, None),
    "GridverseMemory5x5-v0": ("gv-memory-5x5", gymnasium.spaces.MultiDiscrete([21] * 6), 6, 500),
    "GridverseMemory7x7-v0": ("gv-memory-7x7", gymnasium.spaces.MultiDiscrete([21] * 6), 6, 500),
    "GridverseMemory9x9-v0": ("gv-memory-9x9", gymnasium.spaces.MultiDiscrete([21] * 6), 6, 500),
    "GridverseFourRooms7x7-v0": (
        "gv-memory-four-rooms-7x7",
        gymnasium.spaces.MultiDiscrete([21] * 6),
        6,
        500,
    ),
    "CarFlag-v0": (
        "car-flag",
        gymnasium.spaces.Box(
            np.array([-1.1, -0.07, -1.0], dtype=np.float32),
            np.array([1.1, 0.07, 1.0], dtype=np.float32),
            dtype=np.float32,
        ),
        3,
        200,
    ),
    "MemoryCards-v0": ("memory-cards", gymnasium.spaces.MultiDiscrete([7] * 10), 10, 50),
    "CueCorridor-v0": ("cue-corridor", gymnasium.spaces.Discrete(4), 2, None),
}
GRIDVERSE = [k for k in DOMAINS if k.startswith("Gridverse")]

TWO_STATE_POMDP = (
    "discount: 0.95\nstates: 2\nactions: a b\nobservations: 2\n"
    "T: * uniform\nO: * uniform\nR: a : * : * : * 1.0\n"
)


def test_every_domain_of_the_registry_has_an_id_and_the_reference_names_are_aliases() -> None:
    listed = {e["gymnasium_id"]: e["name"] for e in dtqn_envs.list_envs()}
    assert listed == {k: v[0] for k, v in DOMAINS.items()}
    for env_id in dtqn_envs.ids():
        assert env_id in gymnasium.registry, env_id
    for alias in [
        "POMDP-heavenhell_3-episodic-v0",
        "POMDP-hallway-episodic-v0",
        "DiscreteCarFlag-v0",
        "Memory-5-v0",
        "gv_memory.5x5.yaml",
        "gv_memory_four_rooms.7x7.yaml",
        "heavenhell",
    ]:
        env = gymnasium.make(f"dtqn/{alias}")
        assert env.unwrapped.name in listed.values()


@pytest.mark.parametrize("env_id", sorted(DOMAINS))
def test_spaces_are_the_originals(env_id: str) -> None:
    name, obs_space, n_actions, limit = DOMAINS[env_id]
    env = gymnasium.make(f"dtqn/{env_id}")
    assert env.observation_space == obs_space
    assert env.action_space == gymnasium.spaces.Discrete(n_actions)
    assert env.unwrapped.max_episode_steps == limit
    obs, info = env.reset(seed=3)
    assert obs in obs_space and info == {}
    if isinstance(obs_space, gymnasium.spaces.Discrete):
        assert type(obs) is int
    else:
        assert obs.dtype == obs_space.dtype and obs.shape == obs_space.shape


@pytest.mark.parametrize("env_id", sorted(DOMAINS) + ["POMDP-heavenhell_3-episodic-v0"])
def test_check_env_passes_without_warnings(env_id: str) -> None:
    env = gymnasium.make(f"dtqn/{env_id}").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)


def test_check_env_passes_for_a_pomdp_file(tmp_path) -> None:
    path = tmp_path / "two.pomdp"
    path.write_text(TWO_STATE_POMDP)
    env = gymnasium.make("dtqn/Pomdp-v0", path=str(path)).unwrapped
    assert env.observation_space == gymnasium.spaces.Discrete(3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


@pytest.mark.parametrize("env_id", sorted(DOMAINS))
def test_a_seed_fixes_the_episode_and_no_seed_continues_the_stream(env_id: str) -> None:
    def play(env, seed):
        obs, _ = env.reset(seed=seed)
        out = [np.asarray(obs).tolist()]
        env.action_space.seed(7)
        for _ in range(30):
            obs, r, term, trunc, _ = env.step(env.action_space.sample())
            out.append((np.asarray(obs).tolist(), r, term, trunc))
            if term or trunc:
                out.append(np.asarray(env.reset()[0]).tolist())
        return out

    a, b = gymnasium.make(f"dtqn/{env_id}"), gymnasium.make(f"dtqn/{env_id}")
    assert play(a, 11) == play(b, 11)
    # Unseeded resets continue the seeded stream: the same on both.
    assert [np.asarray(a.reset()[0]).tolist() for _ in range(5)] == [
        np.asarray(b.reset()[0]).tolist() for _ in range(5)
    ]


def test_unseeded_environments_differ() -> None:
    firsts = {tuple(gymnasium.make("dtqn/GridverseFourRooms7x7-v0").reset()[0]) for _ in range(8)}
    assert len(firsts) > 1


def test_truncation_comes_from_the_time_limit_dtqn_applies() -> None:
    # Memory Cards: picking the revealed card itself is always wrong, so only the limit ends it.
    env = gymnasium.make("dtqn/MemoryCards-v0")
    obs, _ = env.reset(seed=0)
    for t in range(1, 51):
        shown = int(np.flatnonzero((obs >= 1) & (obs <= 5))[0])
        obs, r, term, trunc, info = env.step(shown)
        assert r == -1.0 and not term
        assert trunc == (t == 50), t
    with pytest.raises(ResetNeeded):
        env.step(0)
    # time_limit= overrides it; 0 removes it.
    short = gymnasium.make("dtqn/GridverseMemory5x5-v0", time_limit=3)
    short.reset(seed=0)
    flags = [short.step(4)[3] for _ in range(3)]  # turning never ends an episode
    assert flags == [False, False, True]
    assert gymnasium.make("dtqn/CarFlag-v0", time_limit=0).unwrapped.max_episode_steps is None


def test_info_is_success_where_the_original_sets_it() -> None:
    car = gymnasium.make("dtqn/CarFlag-v0")
    car.reset(seed=0)
    assert car.step(1)[4] == {"is_success": False}
    hh = gymnasium.make("dtqn/HeavenHell-v0")
    hh.reset(seed=0)
    assert hh.step(0)[4] == {}


def test_sizes_and_files_through_keywords(tmp_path) -> None:
    cards = gymnasium.make("dtqn/MemoryCards-v0", pairs=3)
    assert cards.action_space.n == 6 and cards.unwrapped.name == "memory-cards-3"
    path = tmp_path / "two.pomdp"
    path.write_text(TWO_STATE_POMDP)
    env = gymnasium.make("dtqn/Pomdp-v0", path=str(path))
    assert env.reset(seed=0)[0] == 2  # the initial-observation token
    assert env.step(0)[1] == 1.0


@pytest.mark.parametrize("env_id", sorted(DOMAINS))
def test_ansi_rendering_everywhere_and_rgb_for_gridverse(env_id: str) -> None:
    env = gymnasium.make(f"dtqn/{env_id}", render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    assert isinstance(text, str) and text
    if env_id in GRIDVERSE:
        rgb = gymnasium.make(f"dtqn/{env_id}", render_mode="rgb_array")
        rgb.reset(seed=0)
        a = rgb.render()
        assert a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3
        rgb.step(4)  # a turn changes the picture
        assert not np.array_equal(a, rgb.render())
    else:
        with pytest.raises(ValueError, match="rgb_array"):
            gymnasium.make(f"dtqn/{env_id}", render_mode="rgb_array")


def test_bad_actions_are_python_exceptions() -> None:
    env = gymnasium.make("dtqn/HeavenHell-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action 4 is out of range: this environment has 4"):
        env.step(4)
    with pytest.raises(ValueError, match="action -1 is out of range"):
        env.step(-1)
    with pytest.raises(TypeError, match="an action is an integer"):
        env.step(1.5)
    with pytest.raises(TypeError, match="an action is an integer"):
        env.step("up")
    assert env.step(np.int64(0))[0] is not None  # numpy integers are actions
    assert env.step(np.array(1))[0] is not None


def test_a_step_after_the_end_or_before_reset_needs_a_reset() -> None:
    env = gymnasium.make("dtqn/CueCorridor-v0").unwrapped
    with pytest.raises(ResetNeeded, match="call reset first"):
        env.step(0)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(0)
        done = term or trunc
    with pytest.raises(ResetNeeded):
        env.step(0)
    assert issubclass(ResetNeeded, RuntimeError)
    env.reset()
    env.step(0)  # fine again after a reset


def test_unknown_ids_and_names_and_bad_seeds() -> None:
    with pytest.raises(gymnasium.error.NameNotFound):
        gymnasium.make("dtqn/NoSuchDomain-v0")
    with pytest.raises(ValueError, match="unknown environment `no-such-env`"):
        DtqnEnv(name="no-such-env")
    with pytest.raises(ValueError, match="needs path="):
        gymnasium.make("dtqn/Pomdp-v0")
    with pytest.raises(ValueError, match="invalid environment configuration"):
        gymnasium.make("dtqn/MemoryCards-v0", pairs=0)
    with pytest.raises(ValueError, match="pairs= sizes Memory Cards"):
        gymnasium.make("dtqn/HeavenHell-v0", pairs=3)


def test_a_malformed_pomdp_file_is_an_error_naming_the_line(tmp_path) -> None:
    bad = tmp_path / "bad.pomdp"
    bad.write_text("discount: 0.95\nstates: 2\nactions: 1\nobservations: 2\nT: 0 : 0 : 5 1.0\n")
    with pytest.raises(ValueError, match="line 5"):
        gymnasium.make("dtqn/Pomdp-v0", path=str(bad))
    with pytest.raises(ValueError, match="cannot read"):
        gymnasium.make("dtqn/Pomdp-v0", path=str(tmp_path / "missing.pomdp"))
    huge = tmp_path / "huge.pomdp"
    huge.write_text("discount: 0.95\nstates: 18446744073709551615\nactions: 2\nobservations: 2\n")
    with pytest.raises(ValueError):
        gymnasium.make("dtqn/Pomdp-v0", path=str(huge))


def test_state_round_trips_and_a_bad_state_is_refused() -> None:
    env = gymnasium.make("dtqn/Hallway-v0").unwrapped
    env.reset(seed=5)
    saved = env.get_state()
    a = [env.step(i % 5)[:4] for i in range(10)]
    env.set_state(saved)
    assert [env.step(i % 5)[:4] for i in range(10)] == a
    with pytest.raises(ValueError, match="not a saved state"):
        env.set_state("{")
    with pytest.raises(ValueError, match="invalid environment state"):
        env.set_state('{"s": 3}')
