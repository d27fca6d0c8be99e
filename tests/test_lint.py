"""The linter CI runs: pinned, configured, run by `scripts/run.sh test` before pytest, and effective."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RUFF = Path(sys.executable).parent / "ruff"


def test_ruff_is_pinned_and_runs_before_the_tests():
    pins = [ln for ln in (REPO / "requirements-test.txt").read_text().splitlines() if ln.startswith("ruff")]
    assert len(pins) == 1 and pins[0].startswith("ruff==")
    script = (REPO / "scripts" / "run.sh").read_text()
    test_branch = script.split("  test)", 1)[1].split(";;", 1)[0]
    assert test_branch.index(".venv/bin/ruff check") < test_branch.index("pytest")


def test_the_config_catches_what_it_selects(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n\n\ndef f(x):\n    return undefined_name + x  " + "#" * 100 + "\n")
    proc = subprocess.run([str(RUFF), "check", "--config", str(REPO / "ruff.toml"), "--no-cache",
                           "--output-format", "concise", str(bad)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    codes = {line.split()[1] for line in proc.stdout.splitlines() if line.startswith(str(bad))}
    assert codes == {"F401", "F821", "E501"}
