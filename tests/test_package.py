"""The ROS 2 package: a manifest colcon accepts, a `colcon build` that `ros2 run` can find (ament
index) and run under a namespace with the installed params file, the launch file and YAML files."""
import ast
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from catkin_pkg.package import parse_package

REPO = Path(__file__).resolve().parents[1]
NODES = ("policy_node", "sim_node")
# Imported ROS interface packages that are not messages of their own (rclpy is the client library).
ROS_IMPORT = re.compile(r"^\s*(?:from|import) (\w+)\.(?:msg|srv|action)\b", re.M)


def _ros_imports() -> set[str]:
    found = set()
    for folder in ("coghp_ros", "sim_bridge"):
        for path in (REPO / folder).glob("*.py"):
            found |= set(ROS_IMPORT.findall(path.read_text()))
    return found


# Runtime requirements that rosdep has no key for (rosdistro's rosdep/python.yaml): pip only, and said so in
# package.xml and docs/install-apt-ros.md.
NO_ROSDEP_KEY = {"ogbench", "rerun-sdk", "safetensors"}


def _pins(name: str) -> dict[str, str]:
    """{distribution: pinned line} of a requirements file (comments and blank lines skipped)."""
    lines = [ln.strip() for ln in (REPO / name).read_text().splitlines()]
    return {re.split(r"[\[=<>]", ln)[0]: ln for ln in lines if ln and not ln.startswith("#")}


def test_manifest_parses_with_catkin_pkg_and_declares_exactly_what_the_nodes_import():
    pkg = parse_package(REPO)  # what colcon does: an invalid manifest (e.g. an @localhost email) raises here
    assert (pkg.name, pkg.package_format) == ("coghp_ros", 3)
    assert pkg.get_build_type() == "ament_python"
    deps = {d.name for d in pkg.exec_depends if not d.name.startswith("python3-")}
    imported = _ros_imports() | {"rclpy"}
    assert imported <= deps, f"used but not declared: {sorted(imported - deps)}"
    assert deps - imported == set(), f"declared but unused: {sorted(deps - imported)}"


def test_manifest_declares_every_python_requirement_by_its_rosdep_key():
    """rosdep's convention: python3-NAME for the distribution's package, python3-NAME-pip for a pip install."""
    declared = {d.name for d in parse_package(REPO).exec_depends if d.name.startswith("python3-")}
    keyed = set(_pins("requirements.txt")) - NO_ROSDEP_KEY
    assert {k.removeprefix("python3-").removesuffix("-pip") for k in declared} == keyed
    doc = (REPO / "docs" / "install-apt-ros.md").read_text()
    assert all(f"`{name}`" in doc for name in NO_ROSDEP_KEY), "the apt-ROS page names what rosdep cannot install"


def test_requirements_pin_torch_exactly():
    reqs = _pins("requirements.txt")
    assert reqs["torch"] == "torch==2.13.0"
    assert all("==" in r for r in reqs.values()), "every runtime dependency is pinned"


def test_package_metadata_needs_no_ros_wheel_and_run_sh_still_installs_them(tmp_path):
    """Beside apt's ROS 2, `pip install .` must not pull a second rclpy; the PyPI-only set-up still gets it."""
    proc = subprocess.run([sys.executable, "setup.py", "-q", "egg_info", "--egg-base", str(tmp_path)], cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    requires = (tmp_path / "coghp_ros.egg-info" / "requires.txt").read_text().split()
    assert sorted(requires) == sorted(_pins("requirements.txt").values())  # install_requires is requirements.txt
    assert not [r for r in requires if r.startswith("ros-")], requires
    ros = _pins("requirements-ros.txt")
    assert ros == {"ros-jazzy-rclpy": "ros-jazzy-rclpy[fastrtps]==7.1.6",
                   "ros-jazzy-common-interfaces": "ros-jazzy-common-interfaces==5.3.6"}
    installs = [ln for ln in (REPO / "scripts" / "run.sh").read_text().splitlines()
                if "pip install" in ln and not ln.lstrip().startswith("#")]
    assert any("-r requirements-ros.txt" in ln and "-r requirements-test.txt" in ln for ln in installs), installs


def _parameters(node: str) -> set[str]:
    if node == "policy_node":
        from coghp_ros.policy_node import PARAMETERS
    else:
        from sim_bridge.sim_node import PARAMETERS
    return set(PARAMETERS) | {"use_sim_time"}


@pytest.mark.parametrize("node", NODES)
def test_params_files_apply_under_any_namespace_and_name_real_parameters(node):
    data = yaml.safe_load((REPO / "config" / f"{node}.yaml").read_text())
    assert list(data) == ["/**"]  # a `policy_node:` key would not match /robot1/policy_node
    params = data["/**"]["ros__parameters"]
    assert set(params) <= _parameters(node), set(params) - _parameters(node)


def _call_name(call: ast.Call) -> str:
    return call.func.id if isinstance(call.func, ast.Name) else getattr(call.func, "attr", "")


def _literal_args(call: ast.Call) -> list[str]:
    return [a.value for a in call.args if isinstance(a, ast.Constant)]


def test_launch_file_names_real_executables_nodes_parameters_and_arguments():
    """Parsed, not run (launch_ros is not on PyPI): what it uses must exist."""
    tree = ast.parse((REPO / "launch" / "closed_loop.launch.py").read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]
    declared = {_literal_args(c)[0] for c in calls if _call_name(c) == "DeclareLaunchArgument"}
    used = {_literal_args(c)[0] for c in calls if _call_name(c) == "LaunchConfiguration"}
    assert used == declared, (used ^ declared)
    defaults = {_literal_args(c)[0]: k.value.value for c in calls if _call_name(c) == "DeclareLaunchArgument"
                for k in c.keywords if k.arg == "default_value" and isinstance(k.value, ast.Constant)}
    # RViz's 2D Goal Pose publishes the absolute /goal_pose: a relative default would miss it under a namespace.
    assert (defaults["goal_pose_topic"], defaults["clock_topic"]) == ("/goal_pose", "/clock")
    scripts = re.findall(r'"(\w+) = [\w.]+:main"', (REPO / "setup.py").read_text())
    nodes = [c for c in calls if _call_name(c) == "Node"]
    assert len(nodes) == 2
    for call in nodes:
        kw = {k.arg: k.value for k in call.keywords}
        executable, name = kw["executable"].value, kw["name"].value
        assert kw["package"].value == "coghp_ros" and executable in scripts and name == executable
        keys = {k.value for d in ast.walk(kw["parameters"]) if isinstance(d, ast.Dict) for k in d.keys}
        assert keys and keys <= _parameters(executable), keys - _parameters(executable)
    # Every installed file it points at exists in the source tree (and so in share/coghp_ros).
    for call in calls:
        if _call_name(call) == "join" and len(call.args) == 3 and isinstance(call.args[0], ast.Name):
            assert (REPO / _literal_args(call)[0] / _literal_args(call)[1]).exists(), ast.unparse(call)


def test_colcon_build_installs_a_package_ros2_run_finds_and_runs_under_a_namespace(tmp_path, ros_env):
    colcon = Path(sys.executable).parent / "colcon"
    proc = subprocess.run([str(colcon), "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(REPO),
                           "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
                          cwd=tmp_path, capture_output=True, text=True, env=ros_env, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Invalid email" not in proc.stderr
    # What `ros2 run coghp_ros X` does: source the overlay, look the package up in the ament index,
    # run lib/coghp_ros/X.
    probe = ("from ament_index_python.packages import get_package_prefix, get_package_share_directory as s; "
             "print(get_package_prefix('coghp_ros')); print(s('coghp_ros'))")
    found = subprocess.run(["bash", "-c", f'. "{tmp_path}/install/setup.bash" && "{sys.executable}" -c "{probe}" '
                            '&& echo "$PYTHONPATH"'],
                           capture_output=True, text=True, env=ros_env, timeout=120)
    assert found.returncode == 0, found.stderr
    prefix, share, pythonpath = found.stdout.split()
    assert Path(prefix) == tmp_path / "install" / "coghp_ros"
    share = Path(share)
    for name in (*NODES, "coghp"):
        exe = Path(prefix) / "lib" / "coghp_ros" / name
        assert exe.exists() and os.access(exe, os.X_OK), f"{exe} missing"
    for rel in ("package.xml", "config/policy_node.yaml", "config/sim_node.yaml", "launch/closed_loop.launch.py",
                "policies/pointmaze-medium-navigate/policy.json",
                "policies/pointmaze-medium-navigate/weights.safetensors"):
        assert (share / rel).is_file(), rel
    env = dict(ros_env, PYTHONPATH=pythonpath)
    run = subprocess.run([str(Path(prefix) / "lib" / "coghp_ros" / "coghp"), "--help"], capture_output=True,
                         text=True, timeout=120, env=env)
    assert run.returncode == 0 and "datagen" in run.stdout

    # The installed node, in a namespace, with the installed params file and the installed policy.
    policy = share / "policies" / "pointmaze-medium-navigate"
    node = subprocess.Popen([str(Path(prefix) / "lib" / "coghp_ros" / "policy_node"), "--ros-args",
                             "-r", "__ns:=/robot1", "--params-file", str(share / "config" / "policy_node.yaml"),
                             "-p", f"policy_path:={policy}"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        status = _first_status(node, "/robot1/policy_node: policy")
    finally:
        node.terminate()
        out = node.communicate(timeout=60)[0]
    assert status is not None, out
    assert (status.message, status.hardware_id) == ("waiting for goal", str(policy))
    assert node.returncode == 0 and "Traceback" not in out


def _first_status(proc: subprocess.Popen, name: str, timeout: float = 60.0):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context)
    try:
        client = rclpy.create_node("package_probe", context=context)
        got = []
        client.create_subscription(DiagnosticArray, "/diagnostics",
                                   lambda m: got.extend(s for s in m.status if s.name == name), 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(client)
        end = time.monotonic() + timeout
        while not got and time.monotonic() < end and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        return got[0] if got else None
    finally:
        rclpy.shutdown(context=context)
