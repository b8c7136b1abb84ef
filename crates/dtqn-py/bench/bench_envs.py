"""Steps per second of the dtqn_envs domains from Python, beside POPGym's numpy environments.

Usage: python crates/dtqn-py/bench/bench_envs.py [--quick] [--json OUT]

Measured in one process, one thread, side by side:
- one environment through ``env.step`` (``gymnasium.make``'d, so with Gymnasium's usual
  wrappers, and unwrapped), against a bare no-op ``gymnasium.Env`` called the same two ways;
- the vector form (``DtqnVectorEnv``) at N = 1, 64, 1024;
- POPGym's environments of the same kind (Repeat Previous, Count Recall, Concentration: its
  memory-cards game), single and as ``gymnasium.vector.SyncVectorEnv`` at the same N.
Each figure is the median over repeats of a timed block of steps (resets on episode ends
included); actions are drawn before the clock starts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium
import numpy as np

import dtqn_envs
from dtqn_envs import DtqnVectorEnv

DOMAINS = ["GridverseMemory7x7-v0", "HeavenHell-v0", "CarFlag-v0", "MemoryCards-v0"]
NS = [1, 64, 1024]


class NoOp(gymnasium.Env):
    """The cheapest environment Gymnasium allows: constant observation, never ends."""

    observation_space = gymnasium.spaces.Discrete(2)
    action_space = gymnasium.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        return 0, 0.0, False, False, {}


if "NoOp-v0" not in gymnasium.registry:
    gymnasium.register("NoOp-v0", entry_point=NoOp)


def median_rate(fn, steps: int, repeats: int) -> float:
    """Median steps per second of ``fn(steps)`` over ``repeats`` timed calls (one warm-up)."""
    fn(min(steps, 1000))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(steps)
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def single(env, steps: int, repeats: int) -> float:
    env.reset(seed=0)
    n = env.action_space.n
    actions = np.random.default_rng(0).integers(0, n, size=steps).tolist()

    def run(k: int) -> None:
        step, reset = env.step, env.reset
        for a in actions[:k]:
            _, _, term, trunc, _ = step(a)
            if term or trunc:
                reset()

    return median_rate(run, steps, repeats)


def vector(env, n_envs: int, env_steps: int, repeats: int) -> float:
    """Environment steps per second (batch steps × N)."""
    env.reset(seed=0)
    batches = max(1, env_steps // n_envs)
    acts = np.random.default_rng(0).integers(0, env.single_action_space.n, size=(batches, n_envs))

    def run(k: int) -> None:
        for i in range(max(1, k // n_envs)):
            env.step(acts[i % batches])

    return median_rate(run, batches * n_envs, repeats)


def popgym_envs() -> dict:
    from popgym.envs.concentration import Concentration
    from popgym.envs.count_recall import CountRecall
    from popgym.envs.repeat_previous import RepeatPrevious

    return {"popgym RepeatPrevious": RepeatPrevious, "popgym CountRecall": CountRecall,
            "popgym Concentration": Concentration}


def markdown(rows: list, noop: dict) -> str:
    """The figures as a Markdown table: one row per environment and form, N across."""
    forms = {}
    for r in rows:
        forms.setdefault((r["env"], r["form"]), {})[r["n"]] = r["steps_per_s"]
    head = "| environment | form | N = 1 | N = 64 | N = 1,024 | × no-op |\n|---|---|---:|---:|---:|---:|\n"
    lines = []
    for (env, form), by_n in forms.items():
        cells = [f"{by_n[n] / 1e6:.2f} M" if n in by_n else "" for n in NS]
        ratio = f"{noop[form] / by_n[1]:.2f}" if form in noop and env != "no-op gymnasium.Env" else ""
        lines.append(f"| {env} | {form} | " + " | ".join(cells) + f" | {ratio} |")
    return head + "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke check)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ap.add_argument("--markdown", help="also write the figures as a Markdown table to this file")
    args = ap.parse_args()
    steps, repeats = (3_000, 3) if args.quick else (50_000, 7)
    batches = 200 if args.quick else 2_000  # timed batch steps per repeat (at most 2M env steps)
    rows = []

    def add(what: str, kind: str, n: int, rate: float) -> None:
        rows.append({"env": what, "form": kind, "n": n, "steps_per_s": rate})
        print(f"{what:32} {kind:24} N={n:<5} {rate:>14,.0f} steps/s", flush=True)

    # The floor: a bare Gymnasium call on a no-op environment.
    add("no-op gymnasium.Env", "env.step (make)", 1, single(gymnasium.make("NoOp-v0"), steps, repeats))
    add("no-op gymnasium.Env", "env.step (unwrapped)", 1, single(NoOp(), steps, repeats))
    for d in DOMAINS:
        env_id = f"dtqn/{d}"
        add(d, "env.step (make)", 1, single(gymnasium.make(env_id), steps, repeats))
        add(d, "env.step (unwrapped)", 1, single(gymnasium.make(env_id).unwrapped, steps, repeats))
        name = gymnasium.spec(env_id).kwargs["name"]
        for n in NS:
            vsteps = min(n * batches, 2_000_000)
            add(d, "DtqnVectorEnv", n, vector(DtqnVectorEnv(n, name=name), n, vsteps, repeats))
    for what, cls in popgym_envs().items():
        add(what, "env.step", 1, single(cls(), steps, repeats))
        for n in NS:
            sync = gymnasium.vector.SyncVectorEnv([cls for _ in range(n)])
            add(what, "SyncVectorEnv", n, vector(sync, n, max(n * 20, steps), 3))
    noop = {r["form"]: r["steps_per_s"] for r in rows if r["env"] == "no-op gymnasium.Env"}
    print("\ncost of one env.step relative to the no-op environment called the same way:")
    for r in rows:
        if r["env"] in DOMAINS and r["form"].startswith("env.step"):
            print(f"  {r['env']:28} {r['form']:22} {noop[r['form']] / r['steps_per_s']:.2f}x")
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(markdown(rows, noop))
    if args.json:
        meta = {"python": sys.version.split()[0], "machine": platform.processor() or platform.machine(),
                "gymnasium": gymnasium.__version__, "numpy": np.__version__,
                "dtqn_envs": dtqn_envs.__version__, "steps": steps, "repeats": repeats}
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
