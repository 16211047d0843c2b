"""Fig. rewardtrend: the human-similarity reward against the acceleration error and the 4PL comfort
reward against jerk, with the reward parameters the run's agents were trained with."""

from __future__ import annotations

import sys
from pathlib import Path

from aa_viz.driving.rewards import RewardConfig
from aa_viz.runs import Run
from aa_viz.sinks import figures
from gallery._script import run_script

NAME = "reward_components"


def make(run: Run) -> list[Path]:
    return run.write_figure(figures.reward_components(RewardConfig()), NAME)


if __name__ == "__main__":
    sys.exit(run_script(make))
