"""Export a trained run as a self-contained policy directory for deployment.

POLICY_DIR/weights.safetensors holds the acting networks only (for CoGHP: goal representation,
policy, subgoal decoder; for the baselines: every network but the targets); POLICY_DIR/policy.json
holds what a controller needs to use them (see `coghp_core.policy_format`, which owns the format)
and POLICY_DIR/README.md is a short policy card: env, agent, preset, update scheme, steps, measured
success if the run was evaluated at that step, and the commands that made it. POLICY_DIR/
warm_start.safetensors holds the rest of the agent's networks (value, targets, critics) in bf16, so
that `coghp train --warm-start POLICY_DIR` continues training from the policy (`warm_start_agent`).
The directory is built aside and renamed into place, so a failed export leaves the previous policy intact.
`coghp_core.runtime.Policy` loads it; `coghp eval POLICY_DIR` and `coghp plot POLICY_DIR` use it.
"""
from __future__ import annotations

import argparse
import csv
import json
import shlex
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from coghp_core.agents import agent_entry
from coghp_core.checkpoint import build_agent, load_checkpoint
from coghp_core.errors import CheckpointError
from coghp_core.policy_format import FORMAT_VERSION, PolicyMeta, write_policy
from coghp_core.env_names import NAVIGATION, parse_env


def goal_template(env_name: str) -> tuple[list[float], list[int] | None, list[float], list[float], int]:
    """(a full goal state, its x/y indices or None, action low, action high, observation size) read
    from the env itself.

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
    obs_size = int(np.prod(env.observation_space.shape))
    env.close()
    xy = [0, 1] if parse_env(env_name)[0] in NAVIGATION else None
    return np.asarray(info["goal"], dtype=float).tolist(), xy, low, high, obs_size


def acting_modules(agent, agent_name: str) -> dict[str, Any]:
    """The modules acting needs: CoGHP's lean set (phi, mixer policy, decoder), or for any other
    agent every module but the target networks."""
    if agent_entry(agent_name).lean_export:
        return {"goal_rep": agent.value.goal_rep, "policy": agent.policy, "decoder": agent.decoder}
    return {k: m for k, m in agent.modules().items() if not k.startswith("target")}


def acting_state(agent, agent_name: str = "coghp") -> dict[str, Any]:
    """The tensors the runtime needs, prefixed by module (contiguous copies, as safetensors requires)."""
    return {f"{prefix}.{k}": v.detach().contiguous().clone()
            for prefix, module in acting_modules(agent, agent_name).items() for k, v in module.state_dict().items()}


def warm_start_state(agent, agent_name: str) -> dict[str, torch.Tensor]:
    """Every tensor of the agent's networks that `acting_state` does not hold, named `module.tensor` as
    `agent.modules()` names them: with the acting weights, the whole agent but its optimiser state."""
    acting = {t.data_ptr() for m in acting_modules(agent, agent_name).values() for t in m.state_dict().values()}
    return {f"{name}.{k}": v.detach().contiguous().clone() for name, module in agent.modules().items()
            for k, v in module.state_dict().items() if v.data_ptr() not in acting}


def warm_start_agent(policy_dir: str | Path, overrides: dict[str, Any], device: str = "cpu", seed: int = 0):
    """The agent exported to `policy_dir`, whole again (acting weights exact, the rest from the bf16 snapshot),
    at the policy's training step, with its config plus `overrides` and a fresh optimiser."""
    from coghp_core.agents import get_agent
    from coghp_core.policy_format import read_warm_start

    meta, acting_weights, warm = read_warm_start(policy_dir)
    agent_cls, cfg_cls = get_agent(meta.agent)
    agent = agent_cls(meta.obs_dim, meta.action_dim, cfg_cls.from_dict({**meta.config, **overrides}), device=device,
                      seed=seed)
    loaded = 0
    try:
        for prefix, module in acting_modules(agent, meta.agent).items():
            part = {k[len(prefix) + 1:]: v for k, v in acting_weights.items() if k.startswith(prefix + ".")}
            module.load_state_dict(part)
            loaded += len(part)
        acting = {t.data_ptr() for m in acting_modules(agent, meta.agent).values() for t in m.state_dict().values()}
        for name, module in agent.modules().items():
            own = module.state_dict()
            part = {k[len(name) + 1:]: v for k, v in warm.items() if k.startswith(name + ".")}
            needed = {k for k, v in own.items() if v.data_ptr() not in acting}
            if set(part) != needed:
                raise RuntimeError(f"{name} needs {len(needed)} tensors, the snapshot has {len(part)}")
            module.load_state_dict({**own, **part})
            loaded += len(part)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0][:200]
        raise CheckpointError(f"{policy_dir}'s weights do not fit its config with these --set values ({first}); "
                              "warm-start with the policy's own architecture") from None
    if loaded != len(acting_weights) + len(warm):
        raise CheckpointError(f"{policy_dir} holds tensors this {meta.agent} agent has no place for: re-export it")
    agent.step = meta.training_step
    return agent, meta


def subgoal_shape(agent, obs_dim: int) -> tuple[int, int]:
    """(number of subgoals, latent width) that the agent's `act` returns (CoGHP: H, HIQL: 1, flat: 0)."""
    zeros = torch.zeros(1, obs_dim)
    latents = agent.act(zeros, zeros)["latents"]
    return int(latents.shape[1]), int(latents.shape[2])


def run_record(run_path: str | Path) -> dict[str, Any]:
    """The run's config.json (spec, commit), or {} for a bare checkpoint file."""
    run_dir = Path(run_path) if Path(run_path).is_dir() else Path(run_path).parent
    try:
        return json.loads((run_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError, RecursionError):
        return {}


def measured_success(run_dir: Path, step: int) -> dict[str, Any] | None:
    """Success per task measured at `step`: RUN/eval.json (`coghp eval RUN --json RUN/eval.json`) if it
    evaluated this step, else RUN/eval.csv's row for it (`--eval-every`); None if neither did."""
    try:
        res = json.loads((run_dir / "eval.json").read_text())
        if int(res.get("step", -1)) == step:
            return {"tasks": {int(t): v["success"] for t, v in res["tasks"].items()}, "overall": res["overall"],
                    "episodes": res["episodes_per_task"], "source": "eval.json"}
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError):
        pass
    try:
        with (run_dir / "eval.csv").open() as f:
            rows = [r for r in csv.DictReader(f) if r.get("step") == str(step)]
        if rows:
            row = rows[-1]
            return {"tasks": {int(k[4:]): float(v) for k, v in row.items() if k.startswith("task")},
                    "overall": float(row["overall"]), "episodes": None, "source": "eval.csv"}
    except (OSError, ValueError, KeyError):
        pass
    return None


def policy_card(meta: PolicyMeta, success: dict[str, Any] | None, out: Path, record: dict[str, Any],
                chosen: str = "") -> str:
    """README.md of a policy directory: what it is, how it was made and how well it did, every fact read
    from the checkpoint and the run's own config.json (`record`), so the card cannot drift from the run."""
    prov, spec = meta.provenance, record.get("spec", {})
    choice = record.get("precision_choice")
    precision = meta.config.get("precision", "fp32 (this agent trains in fp32 only)")
    dataset = (f"{spec['env_name']}.npz in {spec.get('dataset_dir', '?')}, {record.get('dataset_size', '?')} "
               f"transitions" + (f", SHA-256 {record['dataset_sha256'][:16]}" if record.get("dataset_sha256") else "")
               if spec else "unknown (a bare checkpoint: no run record)")
    warm = record.get("warm_start")
    lines = [f"# {meta.agent} policy for {meta.env_name}", "",
             f"- env: {meta.env_name} (observation {meta.obs_dim}, action {meta.action_dim})",
             f"- agent: {meta.agent}" + (f" (H = {meta.num_subgoals}, k = {meta.subgoal_steps})"
                                         if meta.num_subgoals else ""),
             f"- preset: {prov.get('preset', 'unknown')}",
             f"- update scheme: {meta.config.get('update_scheme', 'n/a (this agent has one update)')}",
             f"- precision: {precision}" + (f" (--precision auto: {choice['reason']})" if choice else ""),
             f"- training steps: {meta.training_step}" + (f" (budget {spec['steps']})" if spec.get("steps") else ""),
             f"- seed: {spec.get('seed', 'unknown')}",
             f"- dataset: {dataset}",
             *([f"- warm-started from {warm['policy']} at step {warm['step']}"] if warm else []),
             *([f"- chosen: {chosen}"] if chosen else []),
             f"- training commit: {meta.training_commit}", ""]
    if success:
        count = success["episodes"] or (spec.get("eval_episodes") if success["source"] == "eval.csv" else None)
        episodes = f", {count} episode(s) per task" if count else ""
        lines += [f"Measured success at step {meta.training_step} ({success['source']}{episodes}):", "",
                  "| task | success |", "|---|---|"]
        lines += [f"| {t} | {100 * v:.1f} % |" for t, v in sorted(success["tasks"].items())]
        lines += [f"| all | {100 * success['overall']:.1f} % |", ""]
    else:
        lines += ["Not evaluated at this step yet.", ""]
    lines += ["Evaluate it (OGBench's protocol):", "", "```", f"coghp eval {shlex.quote(str(out))} --episodes 50",
              "```", "", "Made with:", "", "```"]
    lines.append(record.get("datagen_command") or "# the dataset's command was not recorded (made elsewhere, or "
                 "before coghp datagen recorded it)")
    if prov.get("train_command"):
        lines.append(prov["train_command"])
    lines += [prov.get("export_command", ""), "```", ""]
    return "\n".join(lines)


def export(run_path: str | Path, out_dir: str | Path) -> Path:
    """Write POLICY_DIR for the run (any agent); returns the directory."""
    from coghp_core.train import train_command

    payload = load_checkpoint(run_path)
    agent = build_agent(payload, with_optimizers=False)
    env_name = payload["env_name"]
    template, xy, low, high, obs_size = goal_template(env_name)
    if len(low) != payload["action_dim"] or obs_size != payload["obs_dim"]:
        raise CheckpointError(f"{run_path} was trained on {payload['obs_dim']}-D observations and "
                              f"{payload['action_dim']}-D actions, but {env_name} has {obs_size} and {len(low)}: "
                              "its dataset does not belong to this env; retrain on data made for it")
    h, latent_dim = subgoal_shape(agent, payload["obs_dim"])
    record = run_record(run_path)
    spec = record.get("spec", {})
    out = Path(out_dir)
    meta = PolicyMeta(
        format_version=FORMAT_VERSION, agent=payload["agent"], env_name=env_name, obs_dim=payload["obs_dim"],
        goal_dim=payload["obs_dim"], action_dim=payload["action_dim"], num_subgoals=h,
        subgoal_steps=int(getattr(agent.cfg, "subgoal_steps", 0)), feature_dim=latent_dim,
        action_low=tuple(low), action_high=tuple(high), goal_template=tuple(template),
        xy_indices=tuple(xy) if xy else None, config=agent.cfg.to_dict(), training_step=int(payload["step"]),
        training_commit=record.get("commit", "unknown"),
        exported_at=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        provenance={"preset": spec.get("preset", "unknown"), "train_command": train_command(spec) if spec else "",
                    "export_command": f"coghp export {shlex.quote(str(run_path))} --out {shlex.quote(str(out))}"})
    run_dir = Path(run_path) if Path(run_path).is_dir() else Path(run_path).parent
    chosen = (f"the best of the run's periodic evaluations (every {spec.get('eval_every', '?')} steps, "
              f"{spec.get('eval_episodes', '?')} episodes per task) of a run with a budget of "
              f"{spec.get('steps', '?')} steps" if "best_overall" in payload else "")
    card = policy_card(meta, measured_success(run_dir, meta.training_step), out, record, chosen)
    name = payload["agent"]
    return write_policy(out, meta, acting_state(agent, name), card, warm_start_state(agent, name))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_path", metavar="RUN", help="run directory (or its checkpoint.pt) made by coghp train")
    p.add_argument("--out", required=True, metavar="POLICY_DIR", help="directory to write the policy into")
    p.add_argument("--onnx", action="store_true",
                   help="also write POLICY_DIR/policy.onnx for the onnxruntime backend (CoGHP, temperature 0), "
                        "checked against the torch runtime before it is written")
    p.add_argument("--onnx-int8", action="store_true",
                   help="also write POLICY_DIR/policy.int8.onnx, the same graph with int8 weights (backend "
                        "onnx-int8, the fastest paced); measure its success with coghp eval POLICY_DIR --backend "
                        "onnx-int8")


def run(args: argparse.Namespace) -> int:
    from coghp_core.onnx_backend import GRAPHS, export_onnx  # onnxruntime itself only if a graph is written

    out = export(args.run_path, args.out)
    # A graph left from an earlier export would sit beside new weights: rewrite it too (it is refused by checksum).
    for backend, asked in (("onnx", args.onnx), ("onnx-int8", args.onnx_int8)):
        if asked or (out / GRAPHS[backend]).exists():
            export_onnx(out, int8=backend == "onnx-int8")
    size = sum(f.stat().st_size for f in out.iterdir()) / 1e6
    print(f"exported {args.run_path} -> {out} ({size:.1f} MB)")
    return 0


