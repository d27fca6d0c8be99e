"""Policy node latency: observation -> action round trips, alone and under sustained load.

Starts the installed `policy_node` as its own process (loopback-only DDS, a private domain id) and
drives it from this process (rclpy, EventsExecutor). Every reply is matched to the observation it
answers: the policy is deterministic, so each of the distinct test observations has a known action
(computed here with `Policy.act` beforehand), and a reply is identified by its bytes.

  1. ping-pong: one observation, wait for its action, repeat; p50 / p99 / max;
  2. sustained: observations at a fixed rate for a few seconds; how many were answered, and the
     latency percentiles of the answers measured during that run; rates rise until one drops.

Both run twice: without visualisation subscribers, and with an RViz-like subscriber on the
subgoals and the markers (which makes the node decode and publish the chain).

    .venv/bin/python benchmarks/policy_node_latency.py --policy POLICY_DIR [--backend onnx] [--out results.md]

`--backend onnx` (or `onnx-int8`) runs the node with `-p backend:=onnx` (`onnx-int8`) on a temporary copy
of the policy directory with that ONNX graph exported (`export_onnx` checks it against the torch runtime
first).

Targets (issues 16 and 33, quiet machine): p50 <= 1.5 ms and p99 <= 2.5 ms with the visualisation
subscriber, >= 500 actions/s sustained with percentiles from the sustained run.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray
from visualization_msgs.msg import MarkerArray

from coghp_core.machine import cpu_summary
from coghp_core.backends import BACKENDS
from coghp_ros import interfaces as io

WEIGHTS = {"torch": "fp32", "onnx": "fp32", "onnx-int8": "int8 weights"}
RATES = (200, 300, 400, 500, 600, 800, 1000, 1250, 1500, 2000)
STATUS = "policy_node: policy"


class Client(Node):
    """Sends observations by index and timestamps the matched reply of each."""

    def __init__(self, known: dict[bytes, int]) -> None:
        super().__init__("policy_node_latency_client")
        self.known = known
        self.sent: dict[int, float] = {}
        self.latency: dict[int, float] = {}
        self.unmatched = 0
        self.diagnostics: DiagnosticArray | None = None
        self.obs_pub = self.create_publisher(Float32MultiArray, io.OBSERVATION, io.OBSERVATION_QOS)
        self.goal_pub = self.create_publisher(Float32MultiArray, io.GOAL, io.GOAL_QOS)
        self.action_sub = self.create_subscription(Float32MultiArray, io.ACTION, self._on_action, io.STREAM_QOS)
        self.create_subscription(DiagnosticArray, io.DIAGNOSTICS, self._on_diagnostics, 10)

    def _on_action(self, msg: Float32MultiArray) -> None:
        now = time.perf_counter()
        i = self.known.get(np.asarray(msg.data, np.float32).tobytes())
        if i is None or i not in self.sent or i in self.latency:
            self.unmatched += 1
            return
        self.latency[i] = now - self.sent[i]

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        if msg.status and msg.status[0].name.endswith(STATUS):  # "/policy_node: policy" (older nodes: no "/")
            self.diagnostics = msg

    def send(self, i: int, msg: Float32MultiArray) -> None:
        self.latency.pop(i, None)
        self.sent[i] = time.perf_counter()
        self.obs_pub.publish(msg)

    def values(self) -> dict[str, str]:
        return {kv.key: kv.value for kv in self.diagnostics.status[0].values}


class Viewer(Node):
    """What RViz does: subscribe to the subgoals and the markers (and deserialise them)."""

    def __init__(self) -> None:
        super().__init__("policy_node_latency_viewer")
        self.messages = 0
        self.create_subscription(Float32MultiArray, io.SUBGOALS, self._count, io.STREAM_QOS)
        self.create_subscription(MarkerArray, io.MARKERS, self._count, 10)

    def _count(self, msg) -> None:
        self.messages += 1


def spin_until(executor, cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        executor.spin_once(timeout_sec=0.005)
    return True


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def round_trips(client: Client, executor, msgs: list[Float32MultiArray], n: int) -> np.ndarray:
    out = []
    for k in range(n):
        i = k % len(msgs)
        client.send(i, msgs[i])
        if not spin_until(executor, lambda: i in client.latency, 5.0):
            raise SystemExit(f"no answer to observation {i} within 5 s")
        out.append(client.latency[i])
    return np.asarray(out) * 1e3


def sustained(client: Client, executor, msgs: list[Float32MultiArray], rate: float, seconds: float):
    """(sent, answered, achieved send rate, latencies in ms of the answers) for `seconds` at `rate`."""
    n = min(int(rate * seconds), len(msgs))  # each index once, so every reply is unambiguous
    client.sent.clear()
    client.latency.clear()
    period = 1.0 / rate
    start = time.perf_counter()
    for i in range(n):
        due = start + i * period
        while (now := time.perf_counter()) < due:
            executor.spin_once(timeout_sec=max(0.0, due - now))
        client.send(i, msgs[i])
    achieved = n / (time.perf_counter() - start)
    spin_until(executor, lambda: len(client.latency) >= n, 2.0)
    return n, len(client.latency), achieved, np.asarray(list(client.latency.values())) * 1e3


def _distinct_observations(policy_dir: str, count: int, backend: str
                           ) -> tuple[list[np.ndarray], np.ndarray, dict[bytes, int]]:
    """`count` observations with pairwise different actions for one goal, and those actions (computed by the
    node's backend: the two backends' actions differ in the last bits, and replies are matched by their bytes)."""
    from coghp_core.runtime import Policy

    policy = Policy.load(policy_dir, num_threads=1, backend=backend)
    rng = np.random.default_rng(0)
    goal = (np.asarray(policy.meta.goal_template, np.float32)
            + rng.uniform(-1, 1, policy.meta.goal_dim).astype(np.float32))
    obs, known = [], {}
    for _ in range(50 * count):
        if len(obs) == count:
            break
        o = rng.uniform(-1, 1, policy.obs_dim).astype(np.float32)
        key = policy.act(o, goal).action.tobytes()
        if key not in known:
            known[key] = len(obs)
            obs.append(o)
    if len(obs) < count:
        raise SystemExit(f"only {len(obs)} observations with distinct actions found, {count} needed")
    return obs, goal, known


def _msg(vec: np.ndarray) -> Float32MultiArray:
    return Float32MultiArray(data=vec.astype(np.float32).tolist())


def _percentiles(ms: np.ndarray) -> tuple[float, float, float]:
    if not len(ms):
        return float("nan"), float("nan"), float("nan")
    p50, p99 = np.percentile(ms, [50, 99])
    return float(p50), float(p99), float(ms.max())


def measure(client: Client, executor, msgs, args, proc) -> dict:
    round_trips(client, executor, msgs, min(300, args.round_trips))  # warm-up
    spin_until(executor, lambda: False, 0.2)  # late duplicates of the priming pings, then count afresh
    client.unmatched = 0
    cpu0 = cpu_seconds(proc.pid)
    rt = round_trips(client, executor, msgs, args.round_trips)
    cpu_ms = (cpu_seconds(proc.pid) - cpu0) / len(rt) * 1e3
    seen = client.diagnostics
    spin_until(executor, lambda: client.diagnostics is not seen, 3.0)
    inference = {k: float(client.values().get(f"inference {k} ms", "nan")) for k in ("p50", "p99")}
    rows, best = [], 0.0
    for rate in args.rates:
        sent, got, achieved, lat = sustained(client, executor, msgs, rate, args.seconds)
        rows.append((rate, achieved, sent, got, *_percentiles(lat)))
        print(f"  rate {rate}/s (sent at {achieved:.0f}/s): {got}/{sent} answered; latency p50 "
              f"{rows[-1][4]:.3f} p99 {rows[-1][5]:.3f} ms", flush=True)
        if got != sent or achieved < 0.98 * rate:
            break
        best = achieved
    return dict(rt=rt, cpu_ms=cpu_ms, inference=inference, rows=rows, best=best)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", required=True, help="exported policy directory")
    parser.add_argument("--executable", default=str(Path(sys.prefix) / "bin" / "policy_node"),
                        help="the node command (e.g. install/coghp_ros/lib/coghp_ros/policy_node)")
    parser.add_argument("--round-trips", type=int, default=3000)
    parser.add_argument("--seconds", type=float, default=3.0, help="duration of each sustained-rate step")
    parser.add_argument("--rates", type=lambda v: [int(r) for r in v.split(",")], default=list(RATES),
                        help="comma-separated sustained rates to try, rising (default: %(default)s)")
    parser.add_argument("--backend", choices=BACKENDS, default="torch",
                        help="the node's inference backend (default: %(default)s, the node's default)")
    parser.add_argument("--domain-id", type=int, default=180 + os.getpid() % 40)
    parser.add_argument("--out", type=Path, help="write a markdown summary here")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        policy = args.policy if args.backend == "torch" else _with_onnx(args.policy, tmp, args.backend)
        return _run(args, argv, policy)


def _run(args, argv: list[str], policy: str) -> int:
    obs, goal, known = _distinct_observations(policy, max(int(max(args.rates) * args.seconds), 1000), args.backend)
    msgs = [_msg(o) for o in obs]
    load_before = os.getloadavg()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain_id))
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain_id))
    # command_timeout 0: the pauses between phases would otherwise end in the fail-safe's stop action, a reply to
    # no observation; the round trip is what is measured here, the stop path has its own tests.
    proc = subprocess.Popen([*shlex.split(args.executable), "--ros-args", "-p", f"policy_path:={policy}",
                             "-p", f"backend:={args.backend}", "-p", "command_timeout:=0.0"], env=env)
    rclpy.init()
    client = Client(known)
    executor = EventsExecutor()
    executor.add_node(client)
    results = {}
    try:
        if not spin_until(executor, lambda: client.diagnostics is not None and client.obs_pub.get_subscription_count()
                          and client.action_sub.get_publisher_count(), 60.0):
            raise SystemExit("policy_node did not come up (no diagnostics / endpoints within 60 s)")
        client.goal_pub.publish(_msg(goal))
        if not spin_until(executor, lambda: (client.send(0, msgs[0]), executor.spin_once(timeout_sec=0.02),
                                             0 in client.latency)[-1], 10.0):
            raise SystemExit("policy_node never answered an observation")
        for label in ("no visualisation subscribers", "RViz-like subscriber on subgoals and markers"):
            viewer = None
            if label.startswith("RViz"):
                viewer = Viewer()
                executor.add_node(viewer)
                spin_until(executor, lambda: viewer.messages > 0 or (client.send(0, msgs[0]), False)[-1], 10.0)
            print(f"{label}:", flush=True)
            r = measure(client, executor, msgs, args, proc)
            r["unmatched"] = client.unmatched
            p50, p99, mx = _percentiles(r["rt"])
            print(f"  round trip over {len(r['rt'])}: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {mx:.3f} ms; node CPU "
                  f"{r['cpu_ms']:.3f} ms per action; highest sustained rate {r['best']:.0f}/s", flush=True)
            if viewer is not None:
                r["viewer_messages"] = viewer.messages
            results[label] = r
        for label, r in results.items():
            if r["unmatched"]:  # a reply that came after its sustained step gave up on it
                print(f"warning: {label}: {r['unmatched']} replies matched no pending observation", flush=True)
        if args.out:
            _write(args.out, args, argv, results, (load_before, os.getloadavg()))
    finally:
        client.destroy_node()
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return 0


def _with_onnx(policy: str, tmp: str, backend: str) -> str:
    """A copy of the policy directory with the ONNX graph of `backend` (onnx or onnx-int8)."""
    from coghp_core.onnx_backend import export_onnx

    copy = Path(tmp) / Path(policy).name
    shutil.copytree(policy, copy)
    export_onnx(copy, int8=backend == "onnx-int8")
    return str(copy)


def _policy_line(policy: str, backend: str) -> str:
    meta = json.loads((Path(policy) / "policy.json").read_text())
    cfg = meta["config"]
    return (f"Policy: {meta['env_name']}, CoGHP H = {meta['num_subgoals']}, feature_dim {meta['feature_dim']}, "
            f"MLPs {'x'.join(str(d) for d in cfg['hidden_dims'])}, observation {meta['obs_dim']}, action "
            f"{meta['action_dim']}; backend {backend}, {WEIGHTS[backend]}; otherwise node defaults (event mode, "
            "1 thread, EventsExecutor).")


def _write(path: Path, args, argv: list[str], results: dict, load: tuple) -> None:
    """The markdown summary; its command line is this run's own, every argument as given."""
    (b1, b5, b15), (a1, a5, a15) = load
    lines = [
        "# policy_node latency",
        "",
        f"Command: `{shlex.join(['.venv/bin/python', 'benchmarks/policy_node_latency.py', *argv])}` "
        f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})  ",
        f"Machine: {cpu_summary()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, Python "
        f"{platform.python_version()}; node and client share the cores, loopback DDS (Fast DDS).  ",
        f"Load average (1/5/15 min) {b1:.2f} / {b5:.2f} / {b15:.2f} before, {a1:.2f} / {a5:.2f} / {a15:.2f} after: "
        "anything above ~0.5 means other work shared the two cores.  ",
        _policy_line(args.policy, args.backend),
        "",
        "Every reply is matched to its observation (distinct observations with known actions).",
        "",
    ]
    for label, r in results.items():
        p50, p99, mx = _percentiles(r["rt"])
        lines += [
            f"## {label}",
            "",
            f"Ping-pong round trip, {len(r['rt'])} samples:",
            "",
            "| p50 | p99 | max | node CPU per action | Policy.act in the node p50 / p99 |",
            "| --- | --- | --- | --- | --- |",
            f"| {p50:.3f} ms | {p99:.3f} ms | {mx:.3f} ms | {r['cpu_ms']:.3f} ms | "
            f"{r['inference']['p50']:.3f} / {r['inference']['p99']:.3f} ms |",
            "",
            f"Sustained, {args.seconds:g} s per rate; latency of the answers during that run:",
            "",
            "| target rate | achieved send rate | observations | answered | p50 | p99 | max |",
            "| --- | --- | --- | --- | --- | --- | --- |",
            *[f"| {rate}/s | {a:.0f}/s | {s} | {g} | {q50:.3f} ms | {q99:.3f} ms | {qmax:.3f} ms |"
              for rate, a, s, g, q50, q99, qmax in r["rows"]],
            "",
            f"Highest sustained rate with every observation answered: **{r['best']:.0f} actions/s**.",
            "",
        ]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)


if __name__ == "__main__":
    sys.exit(main())
