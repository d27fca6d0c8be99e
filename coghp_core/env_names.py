"""OGBench environment and dataset names, parsed in one place (pure string work: no MuJoCo, no gymnasium).

A dataset name is `[visual-]DOMAIN[-SIZE]-KIND[-singletask[-taskN]][-oraclerep]-vN`, e.g.
`pointmaze-medium-navigate-v0`, `cube-single-play-v0`, `scene-noisy-v0`, `puzzle-3x3-play-v0`,
`cube-double-play-singletask-task2-v0`, `antmaze-large-navigate-oraclerep-v0`; an environment id
drops the kind (`pointmaze-medium-v0`, `scene-v0`, `cube-double-singletask-task2-v0`), as OGBench's
`make_env_and_datasets` maps one to the other.
"""
from __future__ import annotations

from dataclasses import dataclass

NAVIGATION = ("pointmaze", "antmaze", "humanoidmaze")
MANIPULATION = ("cube", "scene", "puzzle")
DOMAINS = NAVIGATION + MANIPULATION
DATASET_KINDS = ("navigate", "stitch", "explore", "play", "noisy")


@dataclass(frozen=True)
class EnvName:
    domain: str  # pointmaze, antmaze, humanoidmaze, cube, scene, puzzle (or whatever the name starts with)
    size: str | None  # medium / large / giant, single / double / ..., 3x3 / ...; None for scene
    kind: str | None  # navigate, stitch, explore, play, noisy; None for an environment id
    version: str  # "v0"
    visual: bool = False
    singletask: str | None = None  # "singletask" or "singletask-task2"
    oraclerep: bool = False

    @property
    def navigation(self) -> bool:
        return self.domain in NAVIGATION

    @property
    def manipulation(self) -> bool:
        return self.domain in MANIPULATION

    def _join(self, *middle: str | None) -> str:
        words = ["visual" if self.visual else None, self.domain, self.size, *middle, self.version]
        return "-".join(w for w in words if w)

    @property
    def env_id(self) -> str:
        """The environment the name runs in (kind and oraclerep dropped)."""
        return self._join(self.singletask)

    @property
    def dataset_stem(self) -> str:
        """The file stem of the dataset OGBench loads for it (single-task and oracle-rep variants share files)."""
        return self._join(self.kind)


def parse_env_name(name: str) -> EnvName:
    """Split an OGBench dataset name or environment id into its parts (unknown shapes keep their words)."""
    parts = name.split("-")
    version = parts.pop() if len(parts) > 1 and parts[-1][:1] == "v" and parts[-1][1:].isdigit() else ""
    visual = bool(parts) and parts[0] == "visual"
    if visual:
        parts = parts[1:]
    oraclerep = "oraclerep" in parts
    parts = [p for p in parts if p != "oraclerep"]
    singletask = None
    if "singletask" in parts:
        pos = parts.index("singletask")
        singletask = "-".join(parts[pos:])
        parts = parts[:pos]
    kind = parts.pop() if len(parts) > 1 and parts[-1] in DATASET_KINDS else None
    domain = parts[0] if parts else ""
    size = "-".join(parts[1:]) or None
    return EnvName(domain, size, kind, version, visual, singletask, oraclerep)


def parse_env(name: str) -> tuple[str, str | None]:
    """(domain, size): ('pointmaze', 'medium') for 'pointmaze-medium-navigate-v0', ('scene', None) for scenes."""
    n = parse_env_name(name)
    return n.domain, n.size
