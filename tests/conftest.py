"""Shared fixtures. Every process that touches DDS gets loopback-only discovery and its own domain id."""
from __future__ import annotations

import os
import zlib
from pathlib import Path

import pytest

# In-process rclpy (and anything spawned without an explicit env) stays on loopback too.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
# Offscreen MuJoCo rendering (camera tests) needs its GL backend chosen before anything imports mujoco.
os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def ros_env(request) -> dict[str, str]:
    """Environment for a test that starts ROS nodes: loopback discovery and a test-unique domain id.

    The id is derived from the test's node id (stable, spread over 1..100) and is also set in this
    process, so an in-process rclpy context and the spawned nodes meet on the same private domain.
    """
    domain = 1 + zlib.crc32(f"{request.node.nodeid}:{os.getpid()}".encode()) % 100
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    yield env
    os.environ["ROS_DOMAIN_ID"] = old if old is not None else ""


@pytest.fixture(scope="session")
def tiny_pointmaze(tmp_path_factory) -> Path:
    """A tiny pointmaze-medium-navigate dataset generated with OGBench's procedure (shared by tests)."""
    from coghp_core.data.generate import generate

    out = tmp_path_factory.mktemp("data")
    generate("pointmaze-medium-navigate-v0", out, episodes=6, seed=0, show_progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_policy_dir(tiny_pointmaze, tmp_path_factory) -> Path:
    """A real exported CoGHP policy (H = 2, small networks, 3 updates) for controller and node tests."""
    from coghp_core.export import export
    from coghp_core.train import TrainSpec, train

    out = tmp_path_factory.mktemp("policy")
    small = {"hidden_dims": [32, 32], "decoder_hidden_dims": [16], "batch_size": 32, "num_subgoals": 2}
    run = train(TrainSpec(env_name="pointmaze-medium-navigate-v0", steps=3, dataset_dir=str(tiny_pointmaze),
                          out=str(out / "run"), overrides=small, log_every=10, ckpt_every=10, threads=1),
                show_progress=False)
    return export(run, out / "policy")


@pytest.fixture(scope="session")
def random_ant_expert(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An untrained (randomly initialised) SAC ant actor saved as an expert directory: stands in
    for experts/ant where only the plumbing is under test."""
    from coghp_core.expert.policy import ExpertPolicy
    from coghp_core.expert.sac import SAC, SACConfig

    out = tmp_path_factory.mktemp("ant-expert")
    ExpertPolicy.save(out, SAC(29, 8, SACConfig(), seed=0), {"robot": "ant", "note": "untrained, for tests"})
    return out
