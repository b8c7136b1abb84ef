"""What action repeat does to HeavenHell's random-walk data (docs/BENCHMARKS.md, "HeavenHell").

Walks the domain's transition table (crates/dtqn-envs/data/heavenhell_3.pomdp) with the preset's
behaviour policy (every action random, 200-step time limit) for 300,000 steps and counts, per
stored window of k = 50 with tail windows:
  - the share of windows that hold the priest's answer and, after it, the episode's reward;
  - the share of steps whose last 10 observations are all the same (the windows a greedy loop makes).
Usage: python3 random_walk_windows.py [REPEAT ...]   (default: 0 0.3 0.5 0.75 0.9)
"""
import pathlib
import random
import re
import sys

POMDP = pathlib.Path(__file__).resolve().parents[4] / "crates/dtqn-envs/data/heavenhell_3.pomdp"
ACTIONS = "NSEW"
N_STATES = 28
END_REWARD = {6: 1, 9: -1, 20: -1, 23: 1}  # a step from these ends the episode with this reward
PRIEST = (13, 27)


def transitions():
    text = POMDP.read_text()
    t = {(a, s): s for a in range(4) for s in range(N_STATES)}  # `T: a identity` by default
    for m in re.finditer(r"^T: (\w): (\d+): (\d+) 1\.0", text, re.M):
        t[(ACTIONS.index(m[1]), int(m[2]))] = int(m[3])
    return t


def observation(s):
    """States 14-26 mirror 0-12; 13 and 27 are the priest's two answers."""
    if s in PRIEST:
        return s
    return s if s < 13 else s - 14


def walk(repeat, steps=300_000, k=50, limit=200, seed=0):
    t, rng = transitions(), random.Random(seed)
    step = both = windows = in_repeat = episodes = 0
    while step < steps:
        s, seen, prev = rng.choice([0, 14]), [], None
        episodes += 1
        for _ in range(limit):
            a = prev if prev is not None and rng.random() < repeat else rng.randrange(4)
            prev = a
            step += 1
            windows += 1
            if s in END_REWARD:
                # The reward transition is in k windows (tail windows); those that also hold
                # the priest's answer are the ones the memory is learned from.
                heard = [i for i, o in enumerate(seen) if o in PRIEST]
                if heard:
                    both += max(0, k - (len(seen) - heard[-1]))
                windows += k - 1
                break
            s = t[(a, s)]
            seen.append(observation(s))
            if len(seen) >= 10 and len(set(seen[-10:])) == 1:
                in_repeat += 1
    return 100 * both / windows, 100 * in_repeat / step, step / episodes


if __name__ == "__main__":
    for p in [float(x) for x in sys.argv[1:]] or [0, 0.3, 0.5, 0.75, 0.9]:
        share, rep, length = walk(p)
        print(f"repeat {p}: priest then reward in {share:.2f} % of windows, "
              f"10 equal observations in {rep:.2f} % of steps, {length:.0f} steps an episode")
