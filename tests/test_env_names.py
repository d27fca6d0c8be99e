"""OGBench names are parsed in one place (coghp_core/env_names.py), the way OGBench maps them."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from coghp_core.env_names import EnvName, parse_env, parse_env_name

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
