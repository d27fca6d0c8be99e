"""Run the closed loop: an exported CoGHP policy (policy_node) drives the MuJoCo simulation (sim_node).

Both nodes start as separate processes from their installed executables, on a private ROS domain
with discovery kept on loopback. The simulation steps in lockstep with the policy through the 5
OGBench evaluation tasks (--episodes each, seeded as `coghp eval` seeds its episodes), prints one
line per episode and a summary, and leaves a Rerun recording of the run (replay: rerun FILE.rrd).
Ctrl-C stops both nodes cleanly; the recording keeps what ran. An episode that makes no progress
(sim_node waits STALL_S seconds for an action at one step: every action refused, or none sent)
ends the demo with policy_node's own last warning as the reason, instead of waiting forever.

Which env and which policy: `--policy DIR` alone runs the policy in the env it was trained in;
`--env ENV` alone runs the shipped policy for ENV (policies/<ENV without -v0>, e.g.
policies/pointmaze-medium-navigate); neither runs pointmaze-medium-navigate-v0 with its shipped
policy; both must name the same OGBench environment (a stitch- and a navigate-trained policy share
one maze, e.g. antmaze-medium-v0), otherwise the demo stops with a one-line error.

Shipped policies are installed with the package (share/coghp_ros/policies, by `colcon build` or
`pip install .`); an editable install or a source checkout reads them from the tree's policies/.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from coghp_core import shipped
from coghp_core.env_names import parse_env_name
from coghp_core.errors import CheckpointError, CoGHPError, ConfigError
from coghp_core.suggest import pipeline_commands

PACKAGE = "coghp_ros"
DEFAULT_ENV = "pointmaze-medium-navigate-v0"
STOP_TIMEOUT_S = 15.0
CAMERA_EVERY = 25  # steps between camera frames in the recording (0.3-0.6 s each to render on a 2-core CPU)
# sim_node warns (at most every 5 s) while a lockstep step waits for its action; the same step still
# waiting this long is a stall, not a slow machine (a loaded 2-core CPU answers within a second).
STALL_S = 10.0
_WAITING = re.compile(r"lockstep: no action for step (\d+)")
_NODE_WARNING = re.compile(r"^\[(?:WARN|ERROR)\] \[[^]]*\] \[[^]]*\]: (.*)$")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", type=Path, default=None, metavar="DIR",
                   help="exported policy directory (coghp export RUN --out DIR) or a shipped policy's name, e.g. "
                        "pointmaze-medium-navigate-h3 (default: the shipped policy for --env, policies/<ENV "
                        "without -v0>)")
    p.add_argument("--env", dest="env_name",
                   help=f"OGBench dataset name of the env to run, e.g. antmaze-medium-navigate-v0 (default: the "
                        f"policy's own; without --policy: {DEFAULT_ENV})")
    p.add_argument("--episodes", type=int, default=1, help="episodes per evaluation task (5 tasks)")
    p.add_argument("--rrd", type=Path, default=Path("coghp-demo.rrd"), metavar="PATH",
                   help="Rerun recording to write")
    p.add_argument("--seed", type=int, default=0, help="base seed, as coghp eval --seed")
    p.add_argument("--max-steps", type=int, default=0, metavar="N",
                   help="cut each episode at N steps for a quick smoke run (0: the env's own limit)")
    p.add_argument("--camera-every", type=int, default=CAMERA_EVERY, metavar="N",
                   help="record MuJoCo's camera image every N steps and at each episode start (0: no images)")
    p.add_argument("--camera-size", type=int, nargs=2, default=(240, 240), metavar=("W", "H"),
                   help="camera image width and height in pixels")
    p.add_argument("--domain-id", type=int, default=None, metavar="ID",
                   help="ROS domain for the two nodes (default: one derived from this process, not yours)")


def policy_env(policy_dir: Path) -> str:
    meta = policy_dir / "policy.json"
    if not meta.is_file():
        raise CheckpointError(f"{policy_dir} is not an exported policy (no policy.json); make one with "
                              "`coghp train ...` then `coghp export RUN --out DIR`, and pass --policy DIR")
    try:
        return str(json.loads(meta.read_text())["env_name"])
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError, RecursionError) as exc:
        raise CheckpointError(f"{meta} is unreadable ({type(exc).__name__}: {str(exc)[:80]}); "
                              "re-export the policy") from None


def ogbench_env(name: str) -> str:
    """The OGBench environment a dataset name runs in: antmaze-medium-navigate-v0 -> antmaze-medium-v0
    (as `ogbench.make_env_and_datasets` maps it); an env id stays as it is."""
    return parse_env_name(name).env_id


def shipped_policy(env_name: str) -> Path:
    """The shipped policy directory for `env_name` (the first root that has one, else the first root's)."""
    name = env_name.removesuffix("-v0")
    roots = shipped.policy_roots()
    return next((r / name for r in roots if (r / name / "policy.json").is_file()), roots[0] / name)


def choose(env_arg: str | None, policy_arg: Path | None) -> tuple[str, Path]:
    """(env to simulate, policy directory) for --env / --policy, or a one-line error if they do not fit."""
    if policy_arg is None:
        env_name = env_arg or DEFAULT_ENV
        policy_dir = shipped_policy(env_name)
        if not (policy_dir / "policy.json").is_file():
            name = env_name.removesuffix("-v0")
            make = " && ".join(c.split("  #")[0].strip() for c in
                               pipeline_commands(env_name, "data", f"runs/{name}", f"policies/{name}")
                               if c.startswith(("coghp datagen", "coghp train", "coghp export")))
            raise ConfigError(f"no shipped policy for {env_name}: make one with `{make}`, "
                              f"then pass --policy policies/{name}")
    else:
        policy_dir = shipped.shipped_or_path(policy_arg).resolve()  # a shipped name works from any folder
    trained_on = policy_env(policy_dir)
    env_name = env_arg or trained_on
    if ogbench_env(env_name) != ogbench_env(trained_on):
        raise ConfigError(f"policy {policy_dir} was trained on {trained_on}, not in {env_name}'s environment "
                          f"({ogbench_env(env_name)}): pass --policy DIR exported from a run on {env_name}, or drop "
                          "--env to run the policy's own")
    return env_name, policy_dir


def executable(name: str) -> str:
    """The installed entry point: beside this Python (a venv), else on PATH (e.g. a sourced ROS install)."""
    here = Path(sys.executable).with_name(name)
    found = str(here) if here.exists() else shutil.which(name)
    if not found:
        raise ConfigError(f"cannot find the `{name}` executable; install the package (pip install -e .) "
                          "or source the colcon install (. install/setup.bash)")
    return found


def node_env(domain: int | None = None) -> dict[str, str]:
    """Loopback-only discovery on a domain id of our own (not the caller's), unbuffered output."""
    env = dict(os.environ)
    if domain is None:
        domain = 1 + os.getpid() % 100
        if str(domain) == env.get("ROS_DOMAIN_ID", ""):
            domain = 1 + domain % 100
    if not 0 <= domain <= 101:  # the ids Fast DDS maps to valid ports with the default port base
        raise ConfigError(f"--domain-id {domain} out of range 0..101")
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    return env


def _tail(path: Path, lines: int = 15) -> str:
    text = path.read_text(errors="replace").strip().splitlines() if path.exists() else []
    return "\n".join(text[-lines:])


def _stop(proc: subprocess.Popen) -> None:
    """SIGINT (the nodes' clean shutdown), then SIGKILL if it does not exit in time."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class StallWatch:
    """Spots an episode that makes no progress from sim_node's log: its warning that a lockstep step is
    still waiting for an action, for the same step STALL_S apart with no episode line printed between."""

    def __init__(self, sim_log: Path, stall_s: float):
        self.sim_log, self.stall_s = sim_log, stall_s
        self._read, self._episode_lines = 0, 0
        self._first_wait: dict[int, float] = {}

    def stalled_step(self, episode_lines: int, now: float) -> int | None:
        """The step stuck for STALL_S or more, else None (`episode_lines`: sim_node's stdout lines so far)."""
        if episode_lines != self._episode_lines:  # an episode ended: steps count from 1 again
            self._episode_lines, self._first_wait = episode_lines, {}
        try:
            with self.sim_log.open(errors="replace") as f:
                f.seek(self._read)
                text = f.read()
        except FileNotFoundError:
            return None
        complete = text[:text.rfind("\n") + 1]  # a line still being written is read next time
        self._read += len(complete.encode())
        for match in _WAITING.finditer(complete):
            step = int(match.group(1))
            first = self._first_wait.setdefault(step, now)
            if now - first >= self.stall_s:
                return step
        return None


def node_reason(log: Path) -> str:
    """policy_node's last warning or error, without the ROS prefix (why it sent no action), or a hint."""
    lines = log.read_text(errors="replace").splitlines() if log.exists() else []
    for line in reversed(lines):
        found = _NODE_WARNING.match(line.strip())
        if found:
            return found.group(1)
    return ("policy_node logged no warning: it never received the observation or the goal (both nodes must "
            "share one ROS domain and loopback discovery)")


def _echo(stream, out: list[str]) -> None:
    for line in stream:
        print(line, end="", flush=True)
        out.append(line)


def run(args: argparse.Namespace) -> int:
    env_name, policy_dir = choose(args.env_name, args.policy)
    if args.episodes < 1 or args.max_steps < 0 or args.camera_every < 0 or min(args.camera_size) < 1:
        raise ConfigError("--episodes must be at least 1, --max-steps and --camera-every at least 0, and "
                          "--camera-size W H at least 1 pixel each")
    rrd = args.rrd.expanduser().resolve()
    env = node_env(args.domain_id)
    print(f"demo: {env_name}, policy {policy_dir}, {args.episodes} episode(s) on each of the 5 evaluation "
          f"tasks, lockstep; ROS domain {env['ROS_DOMAIN_ID']} on loopback", flush=True)

    # Own sessions: a terminal Ctrl-C reaches only this process, which then stops the nodes in order
    # (the simulation first, so it prints its summary and closes the recording).
    popen = dict(env=env, start_new_session=True, text=True)
    lines: list[str] = []
    with tempfile.TemporaryDirectory(prefix="coghp-demo-") as tmp:
        policy_log, sim_log = Path(tmp) / "policy_node.log", Path(tmp) / "sim_node.log"
        # Ctrl-C and SIGTERM stop cleanly, also when SIGINT came in ignored (a background job of a
        # non-interactive shell starts so, and Python then never raises KeyboardInterrupt).
        previous = {sig: signal.signal(sig, signal.default_int_handler) for sig in (signal.SIGINT, signal.SIGTERM)}
        procs: list[subprocess.Popen] = []
        echo: threading.Thread | None = None
        try:
            with open(policy_log, "w") as plog, open(sim_log, "w") as slog:
                policy = subprocess.Popen(
                    [executable("policy_node"), "--ros-args", "-p", f"policy_path:={policy_dir}",
                     # lockstep: the simulation waits for each action, so a slow step (a camera frame) is a
                     # pause by design, not stale input; the demo's own stall check ends a loop that hangs
                     "-p", "command_timeout:=0.0"],
                    stdout=plog, stderr=subprocess.STDOUT, **popen)
                procs.append(policy)
                params = dict(env=env_name, task_id=-1, episodes=args.episodes, mode="lockstep", seed=args.seed,
                              max_steps=args.max_steps, rrd_path=rrd, camera_every=args.camera_every,
                              camera_width=args.camera_size[0], camera_height=args.camera_size[1])
                sim = subprocess.Popen([executable("sim_node"), "--ros-args",
                                        *(a for k, v in params.items() for a in ("-p", f"{k}:={v}"))],
                                       stdout=subprocess.PIPE, stderr=slog, **popen)
                procs.append(sim)
                echo = threading.Thread(target=_echo, args=(sim.stdout, lines), daemon=True)
                echo.start()
                watch = StallWatch(sim_log, STALL_S)
                while sim.poll() is None:
                    if policy.poll() is not None:
                        _stop(sim)
                        echo.join(timeout=5)
                        raise CoGHPError(f"policy_node exited with status {policy.returncode} before the run "
                                         f"finished:\n{_tail(policy_log)}")
                    stuck = watch.stalled_step(len(lines), time.monotonic())
                    if stuck is not None:
                        episode = len(lines) + 1  # before sim_node's summary line at its stop
                        _stop(sim)
                        echo.join(timeout=5)
                        raise CoGHPError(f"episode {episode} made no progress: step {stuck} got no action "
                                         f"for {STALL_S:g} s; policy_node says: {node_reason(policy_log)}")
                    try:
                        sim.wait(timeout=0.5)
                    except subprocess.TimeoutExpired:
                        pass
                echo.join(timeout=5)
                _stop(policy)
            if sim.returncode != 0:
                raise CoGHPError(f"sim_node exited with status {sim.returncode}:\n{_tail(sim_log)}")
        except KeyboardInterrupt:
            for proc in reversed(procs):  # the simulation first: it writes the summary and the recording
                _stop(proc)
            if echo is not None:
                echo.join(timeout=5)
            print("demo: interrupted; both nodes stopped", file=sys.stderr)
            _print_recording(rrd)
            return 130
        finally:
            for proc in procs:
                _stop(proc)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    if not any(line.startswith("summary:") for line in lines):
        raise CoGHPError("sim_node finished without a summary")
    _print_recording(rrd)
    return 0


def _print_recording(rrd: Path) -> None:
    if rrd.exists():
        print(f"recording: {rrd}  (replay: rerun {rrd})", flush=True)
