"""A benchmark suite (TOML) and its cells: what runs, where its results live, and when it is finished.

A suite is a grid of (env x method x seed); each method is an agent with a preset and config
overrides, or (`from = "LABEL"`) a re-evaluation of LABEL's runs with Gaussian noise of std
`eval_subgoal_noise` on every generated subgoal (hierarchical agents only). A cell is finished when
its result file holds the cell's exact spec.
"""
from __future__ import annotations

import hashlib
import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coghp_core.agents import agent_entry, hierarchical_names
from coghp_core.errors import ConfigError

RESULT_NAME = "result.json"
_SUITE_KEYS = {"name", "note", "dataset_dir", "envs", "seeds", "steps", "eval_episodes", "curve_every",
               "curve_episodes", "threads", "overrides", "methods", "log_every", "ckpt_every"}
_METHOD_KEYS = {"label", "agent", "preset", "overrides", "from", "eval_subgoal_noise"}


@dataclass(frozen=True)
class Method:
    label: str
    agent: str = "coghp"
    preset: str = "paper"
    overrides: dict[str, Any] = field(default_factory=dict)
    source: str | None = None  # label of the method whose runs this one re-evaluates
    eval_subgoal_noise: float = 0.0


@dataclass
class Suite:
    name: str
    envs: list[str]
    seeds: list[int]
    steps: int
    methods: list[Method]
    note: str = ""
    dataset_dir: str = "data"
    eval_episodes: int = 50
    curve_every: int = 0
    curve_episodes: int = 10
    threads: int = 1
    log_every: int = 100
    ckpt_every: int = 5000
    path: str = ""


def load_suite(path: str | Path) -> Suite:
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"no suite file at {p}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p} is not valid TOML: {exc}") from None
    unknown = sorted(set(raw) - _SUITE_KEYS)
    if unknown:
        raise ConfigError(f"{p}: unknown suite keys {', '.join(unknown)}")
    for key in ("name", "envs", "seeds", "steps", "methods"):
        if key not in raw:
            raise ConfigError(f"{p}: missing required key {key!r}")
    common = raw.get("overrides", {})
    methods = []
    for m in raw["methods"]:
        bad = sorted(set(m) - _METHOD_KEYS)
        if bad or "label" not in m:
            raise ConfigError(f"{p}: method {m.get('label', '?')!r} has unknown keys {bad} or no label")
        methods.append(Method(label=m["label"], agent=m.get("agent", "coghp"), preset=m.get("preset", "paper"),
                              overrides={**common, **m.get("overrides", {})}, source=m.get("from"),
                              eval_subgoal_noise=float(m.get("eval_subgoal_noise", 0.0))))
    labels = [m.label for m in methods]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"{p}: method labels must be unique, got {labels}")
    by_label = {m.label: m for m in methods}
    for m in methods:
        if m.source is not None:
            src = by_label.get(m.source)
            if src is None or src.source is not None:
                raise ConfigError(f"{p}: method {m.label!r} re-evaluates {m.source!r}, which is not a training method")
            if m.eval_subgoal_noise and not agent_entry(src.agent).hierarchical:
                raise ConfigError(f"{p}: subgoal noise needs a hierarchical agent ({hierarchical_names()}), "
                                  f"{m.source!r} is {src.agent}")
    suite = Suite(name=raw["name"], envs=list(raw["envs"]), seeds=[int(s) for s in raw["seeds"]],
                  steps=int(raw["steps"]), methods=methods, path=str(p),
                  **{k: raw[k] for k in ("note", "dataset_dir", "eval_episodes", "curve_every", "curve_episodes",
                                          "threads", "log_every", "ckpt_every") if k in raw})
    return suite


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_")


@dataclass(frozen=True)
class Cell:
    env: str
    method: Method
    seed: int
    suite: Suite

    @property
    def trains(self) -> bool:
        return self.method.source is None

    @property
    def run_method(self) -> Method:
        """The method whose training run this cell uses."""
        if self.trains:
            return self.method
        return next(m for m in self.suite.methods if m.label == self.method.source)

    def run_dir(self, out: Path) -> Path:
        return out / "runs" / self.env / slug(self.run_method.label) / f"seed{self.seed}"

    def result_path(self, out: Path) -> Path:
        name = RESULT_NAME if self.trains else f"result-{slug(self.method.label)}.json"
        return self.run_dir(out) / name

    def train_spec(self) -> dict[str, Any]:
        s, m = self.suite, self.run_method
        return {"env": self.env, "agent": m.agent, "preset": m.preset, "overrides": m.overrides, "seed": self.seed,
                "steps": s.steps, "dataset_dir": s.dataset_dir, "curve_every": s.curve_every,
                "curve_episodes": s.curve_episodes}

    def spec(self) -> dict[str, Any]:
        """Everything that decides this cell's result; a finished cell must match it exactly."""
        return {**self.train_spec(), "label": self.method.label, "eval_episodes": self.suite.eval_episodes,
                "eval_subgoal_noise": self.method.eval_subgoal_noise}

    def key(self) -> str:
        return hashlib.sha256(json.dumps(self.spec(), sort_keys=True).encode()).hexdigest()[:16]


def cells(suite: Suite) -> list[Cell]:
    """Seed-major order, so a grid cut short still has every method on the first seeds."""
    return [Cell(env, m, seed, suite) for env in suite.envs for seed in suite.seeds for m in suite.methods]


def finished(cell: Cell, out: Path) -> dict[str, Any] | None:
    p = cell.result_path(out)
    if not p.exists():
        return None
    try:
        res = json.loads(p.read_text())
    except json.JSONDecodeError:
        return None
    return res if res.get("cell_key") == cell.key() else None


def train_key(cell: Cell, steps: int | None = None) -> str:
    """What identifies a cell's training run, its budget aside: a suite whose `steps` grows resumes its runs
    (`coghp train --resume --steps`) rather than training them afresh. `steps` gives the key this project
    wrote before (the budget included), so that runs made then still resume."""
    spec = cell.train_spec()
    if steps is None:
        del spec["steps"]
    else:
        spec["steps"] = steps
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]
