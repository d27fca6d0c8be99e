"""Evaluating a manipulation env on a machine without a display prints no GLFW/X11 or gymnasium warnings."""
from __future__ import annotations

import os
import subprocess
import sys

PROBE = "from coghp_core.evaluate import make_quiet_env; make_quiet_env('cube-single-noisy-v0').reset(seed=0)"


def test_making_an_arm_env_headless_is_silent(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    done = subprocess.run([sys.executable, "-W", "default", "-c", PROBE], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "GLFW" not in done.stderr and "DISPLAY" not in done.stderr
    assert "precision lowered" not in done.stderr
