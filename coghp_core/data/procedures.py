"""OGBench's dataset generation procedures (its `data_gen_scripts` commands), as data: which
environment collects each dataset, how many episodes of how many steps, and the action noise.
Read by `coghp datagen` and by the dataset loader (to say how to regenerate a missing file)."""
from __future__ import annotations

from dataclasses import dataclass

from coghp_core.env_names import parse_env_name
from coghp_core.errors import DatasetError


@dataclass(frozen=True)
class Procedure:
    """How OGBench builds one dataset (its `data_gen_scripts` commands)."""

    env_id: str  # gymnasium id of the environment that collects the data
    kind: str  # 'navigate' / 'stitch' / 'explore' (mazes), 'play' / 'noisy' (manipulation)
    episodes: int  # train episodes; validation gets a tenth
    episode_steps: int
    noise: float = 0.0  # std of the Gaussian action noise of maze datasets

    @property
    def needs_expert(self) -> bool:
        return parse_env_name(self.env_id).domain == "antmaze"


def _procedures() -> dict[str, Procedure]:
    table: dict[str, Procedure] = {}
    for size in ("medium", "large", "giant"):
        env_id = f"pointmaze-{size}-v0"
        navigate = (500, 2001) if size == "giant" else (1000, 1001)
        table[f"pointmaze-{size}-navigate-v0"] = Procedure(env_id, "navigate", *navigate, MAZE_ACTION_NOISE)
        table[f"pointmaze-{size}-stitch-v0"] = Procedure(env_id, "stitch", 5000, 201, MAZE_ACTION_NOISE)
        ant_id = f"antmaze-{size}-v0"
        table[f"antmaze-{size}-navigate-v0"] = Procedure(ant_id, "navigate", *navigate, ANT_ACTION_NOISE)
        table[f"antmaze-{size}-stitch-v0"] = Procedure(ant_id, "stitch", 5000, 201, ANT_ACTION_NOISE)
        if size != "giant":  # OGBench has no antmaze-giant-explore
            table[f"antmaze-{size}-explore-v0"] = Procedure(ant_id, "explore", 10000, 501, ANT_EXPLORE_NOISE)
    cube_episodes = {"single": 1000, "double": 1000, "triple": 3000, "quadruple": 5000}
    for count, episodes in cube_episodes.items():
        for kind in ("play", "noisy"):
            table[f"cube-{count}-{kind}-v0"] = Procedure(f"cube-{count}-v0", kind, episodes, 1001)
    for kind in ("play", "noisy"):
        table[f"scene-{kind}-v0"] = Procedure("scene-v0", kind, 1000, 1001)
    puzzle_episodes = {"3x3": 1000, "4x4": 1000, "4x5": 3000, "4x6": 5000}
    for grid, episodes in puzzle_episodes.items():
        for kind in ("play", "noisy"):
            table[f"puzzle-{grid}-{kind}-v0"] = Procedure(f"puzzle-{grid}-v0", kind, episodes, 1001)
    return table


MAZE_ACTION_NOISE = 0.5
ANT_ACTION_NOISE, ANT_EXPLORE_NOISE = 0.2, 1.0
PROCEDURES = _procedures()
SUPPORTED = tuple(PROCEDURES)


def procedure(env_name: str) -> Procedure:
    """OGBench's generation procedure for a dataset name; DatasetError if it is not generatable."""
    try:
        return PROCEDURES[env_name]
    except KeyError:
        raise DatasetError(
            f"cannot generate {env_name!r}: supported datasets are {', '.join(SUPPORTED)}"
        ) from None
