"""benchmarks/policy_node_latency.py runs end to end at tiny sizes; its checks hold, its numbers are not asserted."""
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "policy_node_latency.py"


def test_latency_benchmark_matches_every_reply_in_both_setups(ros_env, tiny_policy_dir, tmp_path):
    out = tmp_path / "latency.md"
    args = ["--policy", str(tiny_policy_dir), "--round-trips", "40", "--seconds", "0.25", "--rates", "40,80",
            "--domain-id", ros_env["ROS_DOMAIN_ID"], "--out", str(out)]
    proc = subprocess.run([sys.executable, str(BENCH), *args], env=ros_env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "matched no pending observation" not in proc.stdout  # every reply belongs to a sent observation
    text = out.read_text()
    assert "## no visualisation subscribers" in text and "## RViz-like subscriber on subgoals and markers" in text
    assert "Load average (1/5/15 min)" in text
    # The summary's command reruns this very measurement: every argument as given, none dropped.
    assert f"Command: `{shlex.join(['.venv/bin/python', 'benchmarks/policy_node_latency.py', *args])}` (" in text
    # At 40 and 80 observations/s every one is answered, and each answer's latency was measured.
    rows = re.findall(r"\| (\d+)/s \| \d+/s \| (\d+) \| (\d+) \| ([0-9.]+) ms \| ([0-9.]+) ms \|", text)
    assert [r[0] for r in rows] == ["40", "80", "40", "80"]
    assert all(sent == got and float(p99) >= float(p50) > 0 for _, sent, got, p50, p99 in rows)


@pytest.mark.parametrize("backend, weights", [("onnx", "fp32"), ("onnx-int8", "int8 weights")])
def test_latency_benchmark_drives_the_onnx_backends_and_matches_their_replies(ros_env, tiny_policy_dir, tmp_path,
                                                                             backend, weights):
    # Replies are matched by their bytes: the known actions must come from the node's own backend.
    out = tmp_path / "latency.md"
    args = ["--policy", str(tiny_policy_dir), "--backend", backend, "--round-trips", "30", "--seconds", "0.25",
            "--rates", "40", "--domain-id", ros_env["ROS_DOMAIN_ID"], "--out", str(out)]
    proc = subprocess.run([sys.executable, str(BENCH), *args], env=ros_env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "matched no pending observation" not in proc.stdout
    text = out.read_text()
    assert f"backend {backend}, {weights}" in text
    assert not list(tiny_policy_dir.glob("*.onnx"))  # the graph went to a temporary copy
    rows = re.findall(r"\| (\d+)/s \| \d+/s \| (\d+) \| (\d+) \|", text)
    assert [r[0] for r in rows] == ["40", "40"] and all(sent == got for _, sent, got in rows)
