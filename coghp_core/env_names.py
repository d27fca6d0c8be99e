"""OGBench environment and dataset names, parsed in one place (pure string work: no MuJoCo, no gymnasium).

A dataset name is `[visual-]DOMAIN[-SIZE]-KIND[-singletask[-taskN]][-oraclerep]-vN`, e.g.
`pointmaze-medium-navigate-v0`, `cube-single-play-v0`, `scene-noisy-v0`, `puzzle-3x3-play-v0`,
`cube-double-play-singletask-task2-v0`, `antmaze-large-navigate-oraclerep-v0`; an environment id
drops the kind (`pointmaze-medium-v0`, `scene-v0`, `cube-double-singletask-task2-v0`), as OGBench's
`make_env_and_datasets` maps one to the other.

`check_env_name` is the one check of a name against OGBench's environments, with a did-you-mean
(difflib, and the "-v0" a name needs); the CLI runs it on every --env before a command starts.
"""
from __future__ import annotations

import difflib
import re
from dataclasses import dataclass

from coghp_core.errors import ConfigError

NAVIGATION = ("pointmaze", "antmaze", "humanoidmaze")
MANIPULATION = ("cube", "scene", "puzzle")
DOMAINS = NAVIGATION + MANIPULATION
DATASET_KINDS = ("navigate", "stitch", "explore", "play", "noisy")
VERSION = "v0"  # every OGBench environment's
# OGBench's registered environments (ogbench 1.x's gymnasium ids, less the singletask variants) as
# (domain, sizes, dataset kinds, has visual- variants); tests/test_env_names.py checks them against the registry.
OGBENCH_ENVS = (
    ("pointmaze", ("medium", "large", "giant", "teleport"), ("navigate", "stitch"), False),
    ("antmaze", ("medium", "large", "giant", "teleport"), ("navigate", "stitch"), True),
    ("antmaze", ("medium", "large", "teleport"), ("explore",), True),
    ("humanoidmaze", ("medium", "large", "giant", "teleport"), ("navigate", "stitch"), True),
    ("antsoccer", ("arena", "medium"), ("navigate", "stitch"), False),
    ("cube", ("single", "double", "triple", "quadruple"), ("play", "noisy"), True),
    ("cube", ("octuple",), ("play", "noisy"), False),
    ("scene", (None,), ("play", "noisy"), True),
    ("puzzle", ("3x3", "4x4", "4x5", "4x6"), ("play", "noisy"), True),
    ("powderworld", ("easy", "medium", "hard"), ("play",), False),
)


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


def _join(*words: str | None) -> str:
    return "-".join(w for w in words if w)


def ogbench_env_ids() -> list[str]:
    """Every OGBench environment id, visual- variants included (no singletask variants)."""
    ids = [_join(prefix, domain, size, VERSION) for domain, sizes, _, visual in OGBENCH_ENVS for size in sizes
           for prefix in ((None, "visual") if visual else (None,))]
    return list(dict.fromkeys(ids))


def ogbench_dataset_names() -> list[str]:
    """Every OGBench dataset name of the shape DOMAIN[-SIZE]-KIND-v0, visual- variants included."""
    return [_join(prefix, domain, size, kind, VERSION) for domain, sizes, kinds, visual in OGBENCH_ENVS
            for size in sizes for kind in kinds for prefix in ((None, "visual") if visual else (None,))]


def is_ogbench_name(name: str) -> bool:
    """Whether `name` is an OGBench dataset name or environment id (singletask and oraclerep forms too)."""
    n = parse_env_name(name)
    known = ogbench_dataset_names() if n.kind else ogbench_env_ids()
    return (n.dataset_stem in known
            and (n.singletask is None or re.fullmatch(r"singletask(-task[1-5])?", n.singletask) is not None))


def suggest_env_name(name: str) -> str | None:
    """The OGBench name `name` most likely meant: with the missing "-v0", else the closest by difflib."""
    if is_ogbench_name(f"{name}-{VERSION}"):
        return f"{name}-{VERSION}"
    close = difflib.get_close_matches(name, ogbench_dataset_names() + ogbench_env_ids(), n=1, cutoff=0.75)
    return close[0] if close else None


def env_name_problem(name: str) -> str | None:
    """None for an OGBench name, else what is wrong with it and the name it likely meant."""
    if is_ogbench_name(name):
        return None
    best = suggest_env_name(name)
    if best == f"{name}-{VERSION}":
        return f"{name!r} lacks its version: OGBench names end in -{VERSION}; did you mean {best}?"
    hint = (f"did you mean {best}?" if best else
            "dataset names look like pointmaze-medium-navigate-v0 or cube-single-noisy-v0, env ids like "
            "pointmaze-medium-v0")
    return f"{name!r} is not an OGBench environment or dataset name; {hint}"


def check_env_name(name: str) -> str:
    """`name` if OGBench knows it, else a one-line ConfigError with the name it likely meant."""
    problem = env_name_problem(name)
    if problem:
        raise ConfigError(problem)
    return name
