"""The ROS 2 package: package.xml metadata, and a real `colcon build` that installs every node."""
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NODES = ("policy_node", "sim_node")


def test_package_xml_is_format_3_ament_python_with_real_exec_depends():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "coghp_ros"
    assert root.find("export/build_type").text == "ament_python"
    deps = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "std_msgs", "geometry_msgs", "sensor_msgs", "visualization_msgs", "diagnostic_msgs",
            "std_srvs"} <= deps


def test_requirements_pin_torch_exactly():
    reqs = (REPO / "requirements.txt").read_text().splitlines()
    torch_lines = [r for r in reqs if r.split("=")[0].split("[")[0].strip() == "torch"]
    assert torch_lines == ["torch==2.13.0"]
    pinned = [r for r in reqs if r and not r.startswith("#")]
    assert all("==" in r for r in pinned), "every runtime dependency is pinned"


def test_colcon_build_installs_every_executable(tmp_path):
    colcon = Path(sys.executable).parent / "colcon"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([str(colcon), "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(REPO),
                           "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
                          cwd=tmp_path, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    lib = tmp_path / "install" / "coghp_ros" / "lib" / "coghp_ros"
    for name in (*NODES, "coghp"):
        exe = lib / name
        assert exe.exists() and os.access(exe, os.X_OK), f"{exe} missing"
    share = tmp_path / "install" / "coghp_ros" / "share"
    assert (share / "coghp_ros" / "package.xml").exists()
    assert (share / "ament_index" / "resource_index" / "packages" / "coghp_ros").exists()
    assert (share / "coghp_ros" / "config" / "policy_node.yaml").exists()
    # What `ros2 run coghp_ros coghp` would execute, with the overlay's site-packages first.
    site = next((tmp_path / "install" / "coghp_ros" / "lib").glob("python3*/site-packages"))
    run = subprocess.run([str(lib / "coghp"), "--help"], capture_output=True, text=True, timeout=120,
                         env=dict(env, PYTHONPATH=str(site)))
    assert run.returncode == 0 and "datagen" in run.stdout
