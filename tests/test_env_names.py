"""OGBench names are parsed in one place (coghp_core/env_names.py), the way OGBench maps them."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from coghp_core.env_names import EnvName, parse_env, parse_env_name
from coghp_core.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name, parts, env_id, stem", [
    ("pointmaze-medium-navigate-v0", ("pointmaze", "medium", "navigate"), "pointmaze-medium-v0",
     "pointmaze-medium-navigate-v0"),
    ("antmaze-large-navigate-oraclerep-v0", ("antmaze", "large", "navigate"), "antmaze-large-v0",
     "antmaze-large-navigate-v0"),
    ("cube-double-play-singletask-task2-v0", ("cube", "double", "play"), "cube-double-singletask-task2-v0",
     "cube-double-play-v0"),
    ("scene-noisy-v0", ("scene", None, "noisy"), "scene-v0", "scene-noisy-v0"),
    ("puzzle-4x4-play-v0", ("puzzle", "4x4", "play"), "puzzle-4x4-v0", "puzzle-4x4-play-v0"),
    ("visual-antmaze-medium-stitch-v0", ("antmaze", "medium", "stitch"), "visual-antmaze-medium-v0",
     "visual-antmaze-medium-stitch-v0"),
    ("pointmaze-giant-v0", ("pointmaze", "giant", None), "pointmaze-giant-v0", "pointmaze-giant-v0"),
])
def test_dataset_names_and_env_ids(name, parts, env_id, stem):
    n = parse_env_name(name)
    assert (n.domain, n.size, n.kind) == parts
    assert n.env_id == env_id and n.dataset_stem == stem
    assert parse_env(name) == parts[:2]


def test_flags_and_families():
    n = parse_env_name("visual-cube-single-play-singletask-v0")
    assert n == EnvName("cube", "single", "play", "v0", visual=True, singletask="singletask")
    assert n.manipulation and not n.navigation and parse_env_name("humanoidmaze-giant-navigate-v0").navigation
    assert parse_env_name("antmaze-medium-navigate-oraclerep-v0").oraclerep
    assert parse_env_name("nonsense").env_id == "nonsense"  # unknown shapes round-trip


def test_the_users_agree():
    """Dataset files, presets, the demo's env check and the sim all read names through the parser."""
    from coghp_core import presets
    from coghp_core.data.dataset import dataset_file_name
    from coghp_core.data.procedures import PROCEDURES

    assert dataset_file_name("cube-double-play-singletask-task2-v0") == "cube-double-play-v0"
    assert dataset_file_name("antmaze-large-navigate-oraclerep-v0") == "antmaze-large-navigate-v0"
    # A single-task name is still "play" data: OGBench's play coefficients (was: kind "task2", an error).
    assert presets.resolve("gciql", "cube-double-play-singletask-task2-v0", "paper") == {"alpha": 1.0}
    assert presets.resolve("gciql", "visual-antmaze-medium-navigate-v0", "paper") == {"alpha": 0.3}
    assert PROCEDURES["antmaze-medium-navigate-v0"].needs_expert and not PROCEDURES["cube-single-play-v0"].needs_expert


def test_no_other_module_splits_env_names():
    """The ad-hoc `name.split("-")` parsers are gone from the package code."""
    pattern = re.compile(r"""(env|name|env_id)\w*\.split\(["']-["']\)""")
    offenders = [str(p.relative_to(REPO)) for d in ("coghp_core", "coghp_ros", "sim_bridge")
                 for p in (REPO / d).rglob("*.py") if p.name != "env_names.py" and pattern.search(p.read_text())]
    assert offenders == []


def test_the_table_of_ogbench_envs_is_ogbenchs_registry():
    import gymnasium
    import ogbench  # noqa: F401 - registers its environments

    from coghp_core.env_names import ogbench_env_ids

    registered = {k for k in gymnasium.registry if "singletask" not in k and k.split("-")[0] in
                  {"pointmaze", "antmaze", "humanoidmaze", "antsoccer", "cube", "scene", "puzzle", "powderworld",
                   "visual"}}
    assert set(ogbench_env_ids()) == registered


@pytest.mark.parametrize("name", ["pointmaze-medium-navigate-v0", "pointmaze-medium-v0", "scene-noisy-v0",
                                  "cube-double-play-singletask-task2-v0", "cube-double-singletask-v0",
                                  "antmaze-large-navigate-oraclerep-v0", "visual-antmaze-medium-stitch-v0",
                                  "antmaze-teleport-explore-v0", "puzzle-4x6-play-v0"])
def test_ogbench_names_pass(name):
    from coghp_core.env_names import check_env_name

    assert check_env_name(name) == name


@pytest.mark.parametrize("name, problem", [
    ("pointmaze-medium-navigate", "'pointmaze-medium-navigate' lacks its version: OGBench names end in -v0; "
                                  "did you mean pointmaze-medium-navigate-v0?"),
    ("cube-double-play-singletask-task2", "lacks its version: OGBench names end in -v0; did you mean "
                                          "cube-double-play-singletask-task2-v0?"),  # beyond difflib's list
    ("antmaze-medum-navigate-v0", "did you mean antmaze-medium-navigate-v0?"),
    ("cube-single-nosy-v0", "did you mean cube-single-noisy-v0?"),
    ("pointmaze-medium-navigate-v1", "did you mean pointmaze-medium-navigate-v0?"),
    ("antmaze-giant-explore-v0", "is not an OGBench environment or dataset name"),  # OGBench has none
    ("cube-single-play-singletask-task9-v0", "is not an OGBench environment"),
    ("nonsense", "dataset names look like pointmaze-medium-navigate-v0"),
])
def test_other_names_get_a_did_you_mean(name, problem):
    from coghp_core.env_names import check_env_name
    from coghp_core.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        check_env_name(name)
    assert problem in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("argv, fixed", [
    (["demo", "--env", "antmaze-medum-navigate-v0"], "coghp demo --env antmaze-medium-navigate-v0"),
    (["train", "--env=pointmaze-medium-navigate", "--steps", "3"],
     "coghp train --env=pointmaze-medium-navigate-v0 --steps 3"),
    (["datagen", "--env", "cube-single-nosy-v0", "--out", "d"], "coghp datagen --env cube-single-noisy-v0 --out d"),
    (["eval", "pointmaze-medium-navigate", "--env", "pointmaze-medum-v0"],
     "coghp eval pointmaze-medium-navigate --env pointmaze-medium-v0"),
])
def test_the_cli_checks_every_env_before_the_command_runs_and_prints_the_fixed_command(argv, fixed, capsys):
    from coghp_core.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"Run: {fixed}") and len(err.splitlines()) == 1


def test_the_python_training_api_gets_the_did_you_mean_before_reading_any_data(tmp_path):
    from coghp_core.train import TrainSpec, train

    with pytest.raises(ConfigError, match="antmaze-medium-navigate-v0"):
        train(TrainSpec(env_name="antmaze-medum-navigate-v0", dataset_dir=str(tmp_path / "nowhere"), steps=1,
                        out=str(tmp_path / "run")))
    assert not (tmp_path / "run").exists()
