"""The command lines the CLI suggests to a user, built in one place: each names a checked OGBench env,
a training budget (`--steps`: the default 1 M updates takes days on a CPU) and the thread policy
(`--threads`, coghp_core.threads), so that it runs as printed (tests/test_suggested_commands.py runs them).
"""
from __future__ import annotations

import shlex
from pathlib import Path

from coghp_core.env_names import check_env_name

STEPS = 25_000  # the budget the suggestions train for: DESIGN.md's calibration point, about an hour on 2 cores
EPISODES = 50  # evaluation episodes per task (OGBench's protocol)


def pipeline_commands(env_name: str, dataset_dir: str | Path, run_dir: str | Path, policy_dir: str | Path,
                      steps: int = STEPS, episodes: int = EPISODES, threads: int = 0) -> list[str]:
    """datagen -> train -> TensorBoard -> eval -> plot -> export -> demo for `env_name`, comments after '#'."""
    from coghp_core.data.dataset import datagen_command  # imports ogbench: only when a suggestion is made

    check_env_name(env_name)
    q = shlex.quote
    run, policy = q(str(run_dir)), q(str(policy_dir))
    return [f"{datagen_command(env_name, dataset_dir)}     # OGBench's procedure and full size",
            f"coghp train --env {q(env_name)} --dataset-dir {q(str(dataset_dir))} --steps {steps} "
            + (f"--eval-every {steps // 5} " if steps >= 5 else "")  # five points on the success curve
            + f"--threads {threads} --out {run}",
            f"tensorboard --logdir {q(str(Path(run_dir).parent))}     # the curves, live while the run trains",
            f"coghp eval {run} --episodes {episodes} --threads {threads} --json {q(str(Path(run_dir) / 'eval.json'))}",
            f"coghp plot {run} --threads {threads}",
            f"coghp export {run} --out {policy}",
            f"coghp demo --policy {policy}     # the policy in the ROS 2 loop with the MuJoCo sim_node"]
