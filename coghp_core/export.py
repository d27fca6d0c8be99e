"""Export a trained CoGHP run as a self-contained policy directory for deployment.

POLICY_DIR/weights.safetensors holds the acting networks only (for CoGHP: goal representation,
policy, subgoal decoder; for the baselines: every network but the targets); POLICY_DIR/policy.json holds what a controller needs to use them: env name,
dimensions, H, k, feature_dim, action bounds, the goal template that turns an (x, y) target into
a full goal for navigation, the config, format version and the training commit. policy.json is
written last, so a directory with it is complete. `coghp_core.runtime.Policy` loads it.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from safetensors.torch import save as safetensors_save

from coghp_core.checkpoint import atomic_write_bytes, build_agent, load_checkpoint, write_json
from coghp_core.presets import NAVIGATION, parse_env

POLICY_FORMAT_VERSION = 1
WEIGHTS_NAME = "weights.safetensors"
META_NAME = "policy.json"


def goal_template(env_name: str) -> tuple[list[float], list[int] | None, list[float], list[float]]:
    """(a full goal state, its x/y indices or None, action low, action high) read from the env itself.

    The template is evaluation task 1's goal state after a fully seeded reset (seed 0, as
    `reset_env` seeds it), so exporting twice gives the same template. Navigation: the robot's pose
    at a goal; for the ant its torso height, orientation, joint angles and velocities come from it
    and x, y are replaced by each target."""
    from coghp_core.envs import make_env, reset_env

    env = make_env(env_name)
    saved = np.random.get_state()  # reset_env seeds NumPy's global generator: put the caller's back
    try:
        _, info = reset_env(env, 0, dict(task_id=1, render_goal=False))
    finally:
        np.random.set_state(saved)
    low, high = env.action_space.low.astype(float).tolist(), env.action_space.high.astype(float).tolist()
    env.close()
    xy = [0, 1] if parse_env(env_name)[0] in NAVIGATION else None
    return np.asarray(info["goal"], dtype=float).tolist(), xy, low, high


def acting_modules(agent, agent_name: str) -> dict[str, Any]:
    """The modules acting needs: CoGHP's lean set (phi, mixer policy, decoder), or for any other
    agent every module but the target networks."""
    if agent_name == "coghp":
        return {"goal_rep": agent.value.goal_rep, "policy": agent.policy, "decoder": agent.decoder}
    return {k: m for k, m in agent.modules().items() if not k.startswith("target")}


def acting_state(agent, agent_name: str = "coghp") -> dict[str, Any]:
    """The tensors the runtime needs, prefixed by module (contiguous copies, as safetensors requires)."""
    return {f"{prefix}.{k}": v.detach().contiguous().clone()
            for prefix, module in acting_modules(agent, agent_name).items() for k, v in module.state_dict().items()}


def subgoal_shape(agent, obs_dim: int) -> tuple[int, int]:
    """(number of subgoals, latent width) that the agent's `act` returns (CoGHP: H, HIQL: 1, flat: 0)."""
    import torch

    zeros = torch.zeros(1, obs_dim)
    latents = agent.act(zeros, zeros)["latents"]
    return int(latents.shape[1]), int(latents.shape[2])


def export(run_path: str | Path, out_dir: str | Path) -> Path:
    """Write POLICY_DIR for the run (any agent); returns the directory."""
    payload = load_checkpoint(run_path)
    agent = build_agent(payload, with_optimizers=False)
    env_name = payload["env_name"]
    template, xy, low, high = goal_template(env_name)
    h, latent_dim = subgoal_shape(agent, payload["obs_dim"])
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / META_NAME).unlink(missing_ok=True)  # the directory is incomplete until policy.json is back
    weights = safetensors_save(acting_state(agent, payload["agent"]))
    atomic_write_bytes(out / WEIGHTS_NAME, lambda f: f.write(weights))
    run_dir = Path(run_path) if Path(run_path).is_dir() else Path(run_path).parent
    commit = "unknown"
    if (run_dir / "config.json").exists():
        commit = json.loads((run_dir / "config.json").read_text()).get("commit", "unknown")
    meta = {
        "format_version": POLICY_FORMAT_VERSION, "agent": payload["agent"], "env_name": env_name,
        "obs_dim": payload["obs_dim"], "goal_dim": payload["obs_dim"], "action_dim": payload["action_dim"],
        "num_subgoals": h, "subgoal_steps": int(getattr(agent.cfg, "subgoal_steps", 0)), "feature_dim": latent_dim,
        "action_low": low, "action_high": high,
        "goal_template": template, "xy_indices": xy, "normalization": "none",
        "subgoal_order": "far_to_near", "config": agent.cfg.to_dict(), "training_step": int(payload["step"]),
        "training_commit": commit, "exported_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    write_json(out / META_NAME, meta)
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_path", metavar="RUN", help="run directory (or its checkpoint.pt) made by coghp train")
    p.add_argument("--out", required=True, metavar="POLICY_DIR", help="directory to write the policy into")


def run(args: argparse.Namespace) -> int:
    out = export(args.run_path, args.out)
    size = sum(f.stat().st_size for f in out.iterdir()) / 1e6
    print(f"exported {args.run_path} -> {out} ({size:.1f} MB)")
    return 0


