"""Policy node latency: observation -> action round trip, and the highest sustained event-mode rate.

Starts the installed `policy_node` as its own process (loopback-only DDS, a private domain id),
then from this process (a plain rclpy client):
  1. ping-pong: publish one observation, wait for its action, repeat; report p50 / p99 / max;
  2. sustained: publish observations at a fixed rate for a few seconds and count the actions; the
     highest rate at which every observation got its action (none dropped) is reported.

    .venv/bin/python benchmarks/policy_node_latency.py --policy POLICY_DIR [--out results.md]

Targets on the project's 2-core machine: p50 <= 1 ms, p99 <= 3 ms, >= 500 actions/s sustained.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from coghp_ros.policy_node import GOAL_QOS, STREAM_QOS

RATES = (100, 200, 300, 400, 500, 600, 800, 1000, 1250, 1500, 2000, 2500, 3000)


class Client(Node):
    def __init__(self) -> None:
        super().__init__("policy_node_latency_client")
        self.actions = 0
        self.diagnostics: DiagnosticArray | None = None
        self.obs_pub = self.create_publisher(Float32MultiArray, "/coghp/observation", STREAM_QOS)
        self.goal_pub = self.create_publisher(Float32MultiArray, "/coghp/goal", GOAL_QOS)
        self.action_sub = self.create_subscription(Float32MultiArray, "/coghp/action", self._on_action, STREAM_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)

    def _on_action(self, msg: Float32MultiArray) -> None:
        self.actions += 1

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        if msg.status and msg.status[0].name == "policy_node: policy":
            self.diagnostics = msg

    def spin_until(self, cond, timeout: float, executor) -> bool:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                return False
            executor.spin_once(timeout_sec=0.01)
        return True

    def values(self) -> dict[str, str]:
        return {kv.key: kv.value for kv in self.diagnostics.status[0].values}

    def expected_lengths(self) -> tuple[int, int]:
        values = self.values()
        return int(values["expected observation length"]), int(values["expected goal length"])


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc), robust to other load on the machine."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _msg(vec: np.ndarray) -> Float32MultiArray:
    return Float32MultiArray(data=vec.astype(np.float32).tolist())


def round_trips(client: Client, executor, observations: list[Float32MultiArray]) -> np.ndarray:
    times = []
    for obs in observations:
        before = client.actions
        start = time.perf_counter()
        client.obs_pub.publish(obs)
        while client.actions == before:
            executor.spin_once(timeout_sec=0.1)
        times.append(time.perf_counter() - start)
    return np.asarray(times) * 1e3


def sustained(client: Client, executor, observations: list[Float32MultiArray], rate: float,
              seconds: float) -> tuple[int, int, float]:
    """(sent, answered, achieved send rate) for `seconds` of observations at `rate` per second."""
    n = int(rate * seconds)
    before = client.actions
    period = 1.0 / rate
    start = time.perf_counter()
    for i in range(n):
        due = start + i * period
        while (now := time.perf_counter()) < due:
            executor.spin_once(timeout_sec=max(0.0, due - now))
        client.obs_pub.publish(observations[i % len(observations)])
    achieved = n / (time.perf_counter() - start)
    client.spin_until(lambda: client.actions - before >= n, 2.0, executor)
    return n, client.actions - before, achieved


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", required=True, help="exported policy directory")
    parser.add_argument("--executable", default=str(Path(sys.prefix) / "bin" / "policy_node"),
                        help="the node command (e.g. install/coghp_ros/lib/coghp_ros/policy_node)")
    parser.add_argument("--round-trips", type=int, default=3000)
    parser.add_argument("--seconds", type=float, default=3.0, help="duration of each sustained-rate step")
    parser.add_argument("--domain-id", type=int, default=180 + os.getpid() % 40)
    parser.add_argument("--out", type=Path, help="write a markdown summary here")
    args = parser.parse_args()

    load_before = os.getloadavg()[0]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain_id))
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain_id))
    node_cmd = [*shlex.split(args.executable), "--ros-args", "-p", f"policy_path:={args.policy}"]
    proc = subprocess.Popen(node_cmd, env=env)
    rclpy.init()
    client = Client()
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(client)
    try:
        if not client.spin_until(lambda: client.diagnostics is not None and client.diagnostics.status[0].values
                                 and client.obs_pub.get_subscription_count()
                                 and client.action_sub.get_publisher_count(), 30.0, executor):
            raise SystemExit("policy_node did not come up (no diagnostics / endpoints within 30 s)")
        obs_dim, goal_dim = client.expected_lengths()
        rng = np.random.default_rng(0)
        observations = [_msg(rng.uniform(-1, 1, obs_dim)) for _ in range(1000)]
        client.goal_pub.publish(_msg(rng.uniform(-1, 1, goal_dim)))
        # The goal travels on its own topic: ping until the node acts, then start measuring.
        if not client.spin_until(lambda: (client.obs_pub.publish(observations[0]) or client.actions > 0),
                                 10.0, executor):
            raise SystemExit("policy_node never answered an observation")
        round_trips(client, executor, observations[:200])  # warm-up
        cpu_before = cpu_seconds(proc.pid)
        rt = round_trips(client, executor, (observations * (args.round_trips // 1000 + 1))[:args.round_trips])
        node_cpu_ms = (cpu_seconds(proc.pid) - cpu_before) / len(rt) * 1e3
        p50, p99 = np.percentile(rt, [50, 99])
        # The node's own timing of Policy.act over its last 1000 calls (all inside the round trips).
        seen = client.diagnostics
        client.spin_until(lambda: client.diagnostics is not seen, 3.0, executor)
        inference = {k: float(client.values()[f"inference {k} ms"]) for k in ("p50", "p99")}
        print(f"round trip over {len(rt)}: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {rt.max():.3f} ms; "
              f"node CPU {node_cpu_ms:.3f} ms per action; Policy.act alone p50 {inference['p50']:.3f} ms, "
              f"p99 {inference['p99']:.3f} ms")
        best, rows = 0.0, []
        for rate in RATES:
            sent, got, achieved = sustained(client, executor, observations, rate, args.seconds)
            rows.append((rate, achieved, sent, got))
            print(f"rate {rate}/s (sent at {achieved:.0f}/s): {got}/{sent} answered")
            if got != sent or achieved < 0.98 * rate:
                break
            best = achieved
        print(f"highest sustained rate with no dropped observation: {best:.0f} actions/s")
        if args.out:
            _write(args.out, args, rt, node_cpu_ms, inference, rows, best, (load_before, os.getloadavg()[0]))
    finally:
        client.destroy_node()
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return 0


def _cpu() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def _policy_line(policy: str) -> str:
    meta = json.loads((Path(policy) / "policy.json").read_text())
    cfg = meta["config"]
    return (f"Policy: {meta['env_name']}, CoGHP H = {meta['num_subgoals']}, feature_dim {meta['feature_dim']}, "
            f"MLPs {'x'.join(str(d) for d in cfg['hidden_dims'])}, backbone {cfg['backbone']}, "
            f"observation {meta['obs_dim']}, action {meta['action_dim']}; node defaults (event mode, 1 thread).")


def _write(path: Path, args, rt: np.ndarray, node_cpu_ms: float, inference: dict[str, float], rows,
           best: float, load: tuple[float, float]) -> None:
    p50, p99 = np.percentile(rt, [50, 99])
    lines = [
        "# policy_node latency",
        "",
        f"Command: `.venv/bin/python benchmarks/policy_node_latency.py --policy {args.policy}`  ",
        f"Machine: {_cpu()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}; node and client share the cores, loopback DDS (Fast DDS); "
        f"1-minute load average {load[0]:.1f} before, {load[1]:.1f} after (other work on the machine counts).  ",
        _policy_line(args.policy),
        "",
        f"Round trip (client publishes an observation, waits for the action), {len(rt)} samples:",
        "",
        "| p50 | p99 | max | node CPU per action | Policy.act in the node p50 / p99 |",
        "| --- | --- | --- | --- | --- |",
        f"| {p50:.3f} ms | {p99:.3f} ms | {rt.max():.3f} ms | {node_cpu_ms:.3f} ms | "
        f"{inference['p50']:.3f} / {inference['p99']:.3f} ms |",
        "",
        f"Sustained event mode, {args.seconds:g} s per rate (reliable QoS, depth 100):",
        "",
        "| target rate | achieved send rate | observations | actions |",
        "| --- | --- | --- | --- |",
        *[f"| {r}/s | {a:.0f}/s | {s} | {g} |" for r, a, s, g in rows],
        "",
        f"Highest sustained rate with no dropped observation: **{best:.0f} actions/s**.",
        "",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
