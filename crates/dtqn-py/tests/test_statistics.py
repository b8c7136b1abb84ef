"""The stochastic domains' distributions through the Python API equal the originals'.

The counts in ``crates/dtqn-envs/tests/data/stats/`` were sampled from the Python
environments; the Rust tests (``crates/dtqn-envs/tests/statistics.rs``) compare the Rust
samplers with them, and these tests make the same comparisons with samples drawn through
``reset``, ``step`` and ``get_state``/``set_state`` from Python: a two-sample chi-square test of
homogeneity, cells whose smaller expected count is below 5 pooled, judged at a family-wise 1 %
with a Bonferroni correction over the tests of a file. Fixed seeds: the tests are deterministic.
"""

from __future__ import annotations

import json
from collections import Counter

import gymnasium
import numpy as np
import pytest
from scipy.stats import chi2

from conftest import DATA

ALPHA = 0.01


def stats(name: str) -> dict:
    return json.loads((DATA / "stats" / f"{name}.json").read_text())


def homogeneity_p(a: list[float], b: list[float]) -> float:
    na, nb = sum(a), sum(b)
    n = na + nb
    cells, pool = [], [0.0, 0.0]
    for x, y in zip(a, b):
        if (x + y) * min(na, nb) / n < 5:
            pool[0] += x
            pool[1] += y
        else:
            cells.append((x, y))
    if pool[0] + pool[1] > 0:
        cells.append(tuple(pool))
    if len(cells) < 2:
        return 1.0
    stat = 0.0
    for x, y in cells:
        for obs, tot in ((x, na), (y, nb)):
            exp = (x + y) * tot / n
            if exp > 0:
                stat += (obs - exp) ** 2 / exp
    return float(chi2.sf(stat, len(cells) - 1))


def keyed(rows) -> Counter:
    return Counter({",".join(str(v) for v in r[:-1]): r[-1] for r in rows})


def compare(what: str, ours: Counter, theirs: Counter, n_tests: int) -> None:
    keys = sorted(set(ours) | set(theirs))
    p = homogeneity_p([ours.get(k, 0) for k in keys], [theirs.get(k, 0) for k in keys])
    assert p > ALPHA / n_tests, f"{what}: p = {p:.2e}\nours   {dict(ours)}\ntheirs {dict(theirs)}"


def test_the_test_rejects_different_distributions() -> None:
    assert homogeneity_p([500, 500], [600, 400]) < 1e-4
    assert homogeneity_p([500, 500], [505, 495]) > 0.5


def inner(state: dict) -> dict:
    """The domain's own state inside a time limit's."""
    return state.get("inner", state)


@pytest.mark.parametrize(
    "env_id,name", [("HeavenHell-v0", "heavenhell_3"), ("Hallway-v0", "hallway")]
)
def test_pomdp_resets_and_transitions_match(env_id: str, name: str) -> None:
    st = stats(f"{name}.transition_stats")
    env = gymnasium.make(f"dtqn/{env_id}").unwrapped
    pairs = st["state_action"]
    n_tests = 1 + 3 * len(pairs)
    env.reset(seed=123)
    ours = Counter()
    for _ in range(st["n_resets"]):
        env.reset()
        ours[str(json.loads(env.get_state())["s"])] += 1
    compare(f"{name} reset states", ours, keyed(st["reset_state_counts"]), n_tests)
    state = json.loads(env.get_state())
    for pair in pairs:
        s, a = pair["s"], pair["a"]
        nxt, obs, joint = Counter(), Counter(), Counter()
        terminal = False
        for _ in range(pair["n"]):
            state["s"] = s
            env.set_state(json.dumps(state))
            o, _, term, _, _ = env.step(a)
            state = json.loads(env.get_state())
            obs[str(o)] += 1
            terminal = term
            if not term:  # after a terminal step the state is gone; its draw is not observable
                nxt[str(state["s"])] += 1
                joint[f"{state['s']},{o}"] += 1
        what = f"{name} s={s} a={a}"
        compare(f"{what} observation", obs, keyed(pair["obs_counts"]), n_tests)
        if not terminal:
            compare(f"{what} next state", nxt, keyed(pair["next_state_counts"]), n_tests)
            compare(f"{what} joint", joint, keyed(pair["joint_counts"]), n_tests)


@pytest.mark.parametrize(
    "env_id,name",
    [
        ("GridverseMemory5x5-v0", "gv_memory_5x5"),
        ("GridverseMemory7x7-v0", "gv_memory_7x7"),
        ("GridverseMemory9x9-v0", "gv_memory_9x9"),
        ("GridverseFourRooms7x7-v0", "gv_memory_four_rooms_7x7"),
    ],
)
def test_gridverse_resets_match(env_id: str, name: str) -> None:
    st = stats(f"{name}.reset_stats")
    keys = ["pair_color_counts", "good_exit_x_counts", "agent_orientation_counts"]
    objects = ["agent", "beacon", "good_exit", "bad_exit"]
    four_rooms = "passage_layout_counts" in st
    n_tests = len(keys) + len(objects) + int(four_rooms)
    env = gymnasium.make(f"dtqn/{env_id}").unwrapped
    ours = {k: Counter() for k in keys + objects + ["passage"]}
    env.reset(seed=77)
    for i in range(st["n"]):
        if i > 0:
            env.reset()
        g = inner(json.loads(env.get_state()))
        h, w = g["grid"]["height"], g["grid"]["width"]
        types = np.array(g["grid"]["types"]).reshape(h, w)
        colours = np.array(g["grid"]["colours"]).reshape(h, w)
        beacon = g["beacon_colour"]
        exits = [(y, x, colours[y, x]) for y, x in zip(*np.nonzero(types == 4))]
        for y, x in zip(*np.nonzero(types == 10)):
            ours["beacon"][f"{y},{x}"] += 1
        good = next(e for e in exits if e[2] == beacon)
        bad = next(e for e in exits if e[2] != beacon)
        ours["pair_color_counts"][f"{beacon},{bad[2]}"] += 1
        ours["good_exit_x_counts"][f"{good[1]}"] += 1
        agent = g["agent"]
        ours["agent_orientation_counts"][f"{agent['orientation']}"] += 1
        ours["agent"][f"{agent['y']},{agent['x']}"] += 1
        ours["good_exit"][f"{good[0]},{good[1]}"] += 1
        ours["bad_exit"][f"{bad[0]},{bad[1]}"] += 1
        if four_rooms:
            openings = sorted(
                f"{y},{x}"
                for y in range(1, h - 1)
                for x in range(1, w - 1)
                if (y == 3 or x == 3) and types[y, x] != 3
            )
            ours["passage"][",".join(openings)] += 1
    for k in keys:
        compare(f"{name} {k}", ours[k], keyed(st[k]), n_tests)
    for k in objects:
        compare(f"{name} {k} position", ours[k], keyed(st["position_counts"][k]), n_tests)
    if four_rooms:
        theirs = Counter(
            {
                ",".join(f"{c[0]},{c[1]}" for c in zip(r[0][::2], r[0][1::2])): r[1]
                for r in st["passage_layout_counts"]
            }
        )
        compare(f"{name} passages", ours["passage"], theirs, n_tests)


def test_car_flag_resets_match() -> None:
    st = stats("car_flag.reset_stats")
    edges = st["initial_position_hist_bins"]
    env = gymnasium.make("dtqn/CarFlag-v0").unwrapped
    heaven, hist = Counter(), [0] * (len(edges) - 1)
    env.reset(seed=9)
    for i in range(st["n"]):
        if i > 0:
            env.reset()
        car = inner(json.loads(env.get_state()))["car"]
        heaven[repr(float(car["heaven"]))] += 1
        pos = car["pos"]
        b = next((j for j in range(len(edges) - 1) if edges[j] <= pos < edges[j + 1]), len(edges) - 2)
        hist[b] += 1
    theirs = Counter({repr(float(r[0])): r[1] for r in st["heaven_position_counts"]})
    compare("car-flag heaven side", heaven, theirs, 2)
    p = homogeneity_p(hist, st["initial_position_hist_counts"])
    assert p > ALPHA / 2, f"car-flag initial position: p = {p:.2e}"


def test_memory_cards_resets_match() -> None:
    st = stats("memory_cards_5.reveal_stats")
    env = gymnasium.make("dtqn/MemoryCards-v0").unwrapped
    revealed = [0] * 10
    values = [[0] * 5 for _ in range(10)]
    obs, _ = env.reset(seed=5)
    for i in range(st["n"]):
        if i > 0:
            obs, _ = env.reset()
        state = inner(json.loads(env.get_state()))
        shown = int(np.flatnonzero(obs)[0])  # the one face-up card, as the agent sees it
        assert shown == state["current"]
        revealed[shown] += 1
        for pos, v in enumerate(state["cards"]):
            values[pos][v - 1] += 1
    n_tests = 11
    p = homogeneity_p(revealed, st["initial_revealed_index_counts"])
    assert p > ALPHA / n_tests, f"revealed index: p = {p:.2e}"
    for pos in range(10):
        p = homogeneity_p(values[pos], st["initial_position_value_counts"][pos])
        assert p > ALPHA / n_tests, f"values at position {pos}: p = {p:.2e}"
