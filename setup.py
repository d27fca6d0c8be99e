"""coghp_ros: CoGHP (Chain-of-Goals Hierarchical Policy) training and ROS 2 deployment."""
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "coghp_ros"
HERE = Path(__file__).resolve().parent


def _requirements() -> list[str]:
    lines = (HERE / "requirements.txt").read_text().splitlines()
    return [ln.strip() for ln in lines if ln.strip() and not ln.startswith("#")]


def _files(folder: str, pattern: str) -> list[str]:
    return [str(p.relative_to(HERE)) for p in sorted((HERE / folder).glob(pattern)) if p.is_file()]


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["coghp_core*", "coghp_ros*", "sim_bridge*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", _files("config", "*.yaml")),
        ("share/" + PACKAGE + "/launch", _files("launch", "*.launch.py")),
        # Shipped policies, so an installed package runs without its source tree.
        *((f"share/{PACKAGE}/{d.relative_to(HERE)}", _files(str(d.relative_to(HERE)), "*"))
          for d in sorted((HERE / "policies").iterdir()) if d.is_dir()),
    ],
    package_data={"coghp_core": ["py.typed"]},
    install_requires=_requirements(),
    python_requires=">=3.11",
    zip_safe=True,
    maintainer="coghp_ros developers",
    maintainer_email="coghp-ros@example.com",
    description="CoGHP offline goal-conditioned RL (PyTorch) and its ROS 2 policy node and MuJoCo sim bridge",
    license="MIT",
    entry_points={
        "console_scripts": [
            "coghp = coghp_core.cli:main",
            "policy_node = coghp_ros.policy_node:main",
            "sim_node = sim_bridge.sim_node:main",
        ],
    },
)
