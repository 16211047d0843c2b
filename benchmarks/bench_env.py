"""Environment steps per second: the batched torch environment stepping N traces at once against
the gymnasium single-trace environment (the same step code with N = 1).

Both use a paper-size regressor; the ratio is printed last.

Usage: .venv/bin/python benchmarks/bench_env.py"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import torch

from aa_viz.config import REGRESSOR_PRESETS
from aa_viz.control.env import BatchedCarFollowingEnv, CarFollowingEnv
from aa_viz.data.batches import batch_traces
from aa_viz.predictors.regressor import FEATURES, Regressor
from aa_viz.predictors.synthetic_traces import idm_tags

N_ENVS, BATCHED_STEPS, GYM_STEPS = 256, 200, 3000


def regressor() -> Regressor:
    """An untrained regressor of Table I's normal-style size (its cost per call is what matters
    here)."""
    return Regressor(
        REGRESSOR_PRESETS["normal"], torch.zeros(len(FEATURES)), torch.ones(len(FEATURES))
    )


def gym_steps_per_second(env: CarFollowingEnv) -> float:
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(GYM_STEPS):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-4, 4, size=1))
        if terminated or truncated:
            env.reset()
    return GYM_STEPS / (time.perf_counter() - start)


def batched_steps_per_second(env: BatchedCarFollowingEnv) -> float:
    env.reset()
    start = time.perf_counter()
    for _ in range(BATCHED_STEPS):
        res = env.step(torch.rand(env.n, dtype=torch.float64) * 8 - 4)
        done = res.terminated | res.truncated
        if bool(done.any()):
            env.reset(done)
    return BATCHED_STEPS * env.n / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args(argv)
    torch.manual_seed(0)
    tags, _ = idm_tags(n_traces=60, steps=250)
    traces, model = batch_traces(tags), regressor()
    gym = max(gym_steps_per_second(CarFollowingEnv(traces, model)) for _ in range(2))
    batched = max(
        batched_steps_per_second(BatchedCarFollowingEnv(traces, model, N_ENVS)) for _ in range(2)
    )
    print(f"torch threads: {torch.get_num_threads()}; {traces.n} traces of {traces.steps} steps")
    print(f"gymnasium CarFollowingEnv (N = 1):   {gym:12,.0f} steps/s")
    print(f"BatchedCarFollowingEnv (N = {N_ENVS}):  {batched:12,.0f} steps/s (transitions)")
    print(f"{batched / gym:.1f}x")


if __name__ == "__main__":
    main(sys.argv[1:])
