"""The README's "Python API" snippets run as written right after `coghp quickstart` (with a shrunk
budget), from a folder outside the checkout, against a non-editable install of the package."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# What the test shrinks, and to what: each must stand in the README exactly once.
SHRINK = {"steps=200,": "steps=3,", "episodes=10,": "episodes=1, tasks=[1],"}
# What `pip install .` needs of the tree (setup.py reads requirements.txt and the folders' files).
SOURCES = ("setup.py", "setup.cfg", "requirements.txt", "package.xml", "resource", "config", "launch", "policies",
           "coghp_core", "coghp_ros", "sim_bridge")
# Runs the snippets in order in one namespace, then prints what the test checks.
DRIVER = """
import json, sys
namespace = {}
for block in json.load(open(sys.argv[1])):
    exec(compile(block, "README.md", "exec"), namespace)
import coghp_core
from pathlib import Path
print("RESULT " + json.dumps({
    "coghp_core": coghp_core.__file__,
    "shipped": {k: str(v) for k, v in coghp_core.shipped_policies().items()},
    "action": namespace["out"].action.tolist(), "subgoals": list(namespace["out"].subgoals.shape),
    "run_dir": str(namespace["run_dir"]), "policy_dir": str(namespace["policy_dir"]),
    "tasks": sorted(namespace["result"]["tasks"]), "episodes": namespace["result"]["episodes_per_task"],
    "overall": namespace["result"]["overall"]}))
"""


def python_api_blocks() -> list[str]:
    text = (REPO / "README.md").read_text()
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """A non-editable install of the package (its wheel unpacked into a prefix, as pip lays it out):
    PREFIX/lib/pythonX.Y/site-packages and PREFIX/share/coghp_ros. `pip wheel` never touches the
    venv's own (editable) install, which `pip install --prefix` would uninstall."""
    root = tmp_path_factory.mktemp("install")
    src = root / "src"
    src.mkdir()
    for name in SOURCES:
        (shutil.copytree if (REPO / name).is_dir() else shutil.copy)(
            REPO / name, src / name, **({"ignore": shutil.ignore_patterns("__pycache__")}
                                        if (REPO / name).is_dir() else {}))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                    str(root / "wheel"), str(src)], check=True, capture_output=True, timeout=300)
    prefix = root / "prefix"
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    with zipfile.ZipFile(next((root / "wheel").glob("coghp_ros-*.whl"))) as wheel:
        wheel.extractall(site)
    data = next(site.glob("coghp_ros-*.data")) / "data"
    shutil.copytree(data, prefix, dirs_exist_ok=True)  # share/...: the wheel's data files go under the prefix
    shutil.rmtree(data.parent)
    return site


def test_the_python_api_section_has_the_three_snippets():
    blocks = python_api_blocks()
    assert len(blocks) == 3
    joined = "\n".join(blocks)
    assert 'Policy.load("pointmaze-medium-navigate")' in blocks[0] and "shipped_policies()" in blocks[0]
    assert "TrainSpec(" in blocks[1] and "train(spec)" in blocks[1] and "export(" in blocks[1]
    assert "evaluate(" in blocks[2] and "threads=" in blocks[2]
    assert joined.count("runs/quickstart/") == 2  # the quickstart's dataset and run, nothing else assumed
    for literal in SHRINK:
        assert joined.count(literal) == 1, literal


def test_the_snippets_run_after_the_quickstart_outside_the_checkout(installed, tiny_pointmaze, tiny_policy_dir,
                                                                    tmp_path):
    # What `coghp quickstart` leaves in the folder it ran in: runs/quickstart/{data,run}.
    work = tmp_path / "newcomer"
    shutil.copytree(tiny_pointmaze, work / "runs" / "quickstart" / "data")
    shutil.copytree(tiny_policy_dir.parent / "run", work / "runs" / "quickstart" / "run")
    blocks = python_api_blocks()
    for literal, small in SHRINK.items():
        blocks = [b.replace(literal, small) for b in blocks]
    (tmp_path / "blocks.json").write_text(json.dumps(blocks))
    env = {**os.environ, "PYTHONPATH": str(installed), "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", DRIVER, str(tmp_path / "blocks.json")], cwd=work, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(next(ln for ln in done.stdout.splitlines() if ln.startswith("RESULT "))[7:])
    # Imported from the install, and the shipped policies found in its share directory.
    assert Path(result["coghp_core"]).is_relative_to(installed)
    share = installed.parents[2] / "share" / "coghp_ros" / "policies"
    assert result["shipped"]["pointmaze-medium-navigate"] == str(share / "pointmaze-medium-navigate")
    assert len(result["action"]) == 2 and max(abs(a) for a in result["action"]) <= 1.0
    assert result["subgoals"] == [1, 2]  # H = 1 for the shipped policy; pointmaze states are x, y
    assert (work / result["run_dir"] / "checkpoint.pt").is_file()
    assert (work / result["policy_dir"] / "policy.json").is_file()
    assert result["tasks"] == [1] and result["episodes"] == 1 and 0.0 <= result["overall"] <= 1.0
    assert "task  success" in done.stdout and "pointmaze-medium-navigate" in done.stdout
