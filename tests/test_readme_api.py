"""The README's "Python API" snippets run as written (on a tiny dataset, with fewer steps and episodes)."""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
# What the test shrinks, and to what: each must stand in the README exactly once.
SHRINK = {"steps=2_000": "steps=4", "episodes=50)": "episodes=1)"}


def python_api_blocks() -> list[str]:
    text = (REPO / "README.md").read_text()
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_the_python_api_section_has_the_three_snippets():
    blocks = python_api_blocks()
    assert len(blocks) == 3
    joined = "\n".join(blocks)
    assert "Policy.load(" in blocks[0] and ".act(" in blocks[0]
    assert "TrainSpec(" in blocks[1] and "train(spec)" in blocks[1] and "export(" in blocks[1]
    assert "evaluate(" in blocks[2]
    for literal in SHRINK:
        assert joined.count(literal) == 1, literal


def test_the_snippets_run(tiny_pointmaze, tmp_path, monkeypatch, capsys):
    (tmp_path / "data").mkdir()
    for f in tiny_pointmaze.glob("*.npz"):
        shutil.copy(f, tmp_path / "data" / f.name)
    (tmp_path / "policies").mkdir()
    shipped = REPO / "policies" / "pointmaze-medium-navigate"
    (tmp_path / "policies" / shipped.name).symlink_to(shipped)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in python_api_blocks():
        for literal, small in SHRINK.items():
            block = block.replace(literal, small)
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - the README's own code

    out = namespace["out"]
    assert out.action.shape == (2,) and np.all(np.abs(out.action) <= 1.0)
    assert out.subgoals.shape == (namespace["policy"].num_subgoals, 2)
    run_dir = Path(namespace["run_dir"])
    assert run_dir == Path("runs/api-example") and (tmp_path / run_dir / "checkpoint.pt").is_file()
    assert (tmp_path / namespace["policy_dir"] / "policy.json").is_file()
    result = namespace["result"]
    assert sorted(result["tasks"]) == [1, 2, 3, 4, 5] and result["episodes_per_task"] == 1
    assert 0.0 <= result["overall"] <= 1.0
    printed = capsys.readouterr().out
    assert "all" in printed and "task  success" in printed
