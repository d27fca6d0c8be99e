"""Every command the CLI suggests (coghp_core/suggest.py) runs as printed, given a tiny budget."""
from __future__ import annotations

import shlex

import pytest

from coghp_core.cli import main
from coghp_core.errors import ConfigError
from coghp_core.suggest import pipeline_commands

ENV = "pointmaze-medium-navigate-v0"
# The budget each command gets on top of what it prints (its own flags stay as printed).
TINY = {"datagen": ["--episodes", "2"], "eval": ["--tasks", "1"], "plot": ["--tasks", "1"],
        "demo": ["--episodes", "1", "--max-steps", "2", "--camera-every", "0"]}


def _argv(command: str) -> list[str]:
    return shlex.split(command.split("  #")[0])


def test_suggestions_carry_a_budget_the_thread_policy_and_a_checked_env():
    commands = pipeline_commands(ENV, "data", "runs/medium", "policies/medium")
    train = next(_argv(c) for c in commands if c.startswith("coghp train"))
    assert train[train.index("--steps") + 1] == "25000" and train[train.index("--threads") + 1] == "0"
    assert train[train.index("--env") + 1] == ENV
    for sub in ("eval", "plot"):
        argv = next(_argv(c) for c in commands if c.startswith(f"coghp {sub}"))
        assert argv[argv.index("--threads") + 1] == "0"
    assert [_argv(c)[:2] for c in commands] == [["coghp", "datagen"], ["coghp", "train"], ["tensorboard", "--logdir"],
                                                ["coghp", "eval"], ["coghp", "plot"], ["coghp", "export"],
                                                ["coghp", "demo"]]
    with pytest.raises(ConfigError, match="did you mean antmaze-medium-navigate-v0"):
        pipeline_commands("antmaze-medum-navigate-v0", "data", "runs/x", "policies/x")


def test_each_suggested_command_runs_as_printed(ros_env, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    commands = pipeline_commands(ENV, "data", "runs/medium", "policies/medium", steps=2, episodes=1, threads=1)
    ran = []
    for command in commands:
        argv = _argv(command)
        if argv[0] == "tensorboard":  # a server, not a job: its folder is what the test can check
            assert argv == ["tensorboard", "--logdir", "runs"]
            continue
        assert argv[0] == "coghp", command
        extra = TINY.get(argv[1], [])
        if argv[1] == "demo":
            extra = extra + ["--rrd", str(tmp_path / "demo.rrd"), "--domain-id", ros_env["ROS_DOMAIN_ID"]]
        assert main(argv[1:] + extra) == 0, command
        ran.append(argv[1])
    assert ran == ["datagen", "train", "eval", "plot", "export", "demo"]
    run = tmp_path / "runs" / "medium"
    assert (run / "eval.json").is_file() and (run / "plots" / "rollout_task1.png").is_file()
    assert (tmp_path / "policies/medium/policy.json").is_file() and (tmp_path / "demo.rrd").is_file()
