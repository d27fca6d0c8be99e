"""Load OGBench's JAX HIQL parameters (`ogbench_hiql.py`'s params.npz) into this project's HIQLAgent.

Writes a run directory whose checkpoint `coghp eval` and `benchmarks/branch_diagnostic.py` read, so
a network trained by OGBench's code is evaluated and diagnosed by ours: if our evaluation of their
weights gives their success rate, our evaluation is cleared, and the diagnostic shows how their
value ranks the task-4 branch against ours. Runs in this project's environment; no JAX needed.

    .venv/bin/python benchmarks/reference/hiql_from_jax.py /tmp/jax-hiql/seed1/params.npz --out runs/jax-hiql-seed1
    .venv/bin/coghp eval runs/jax-hiql-seed1 --episodes 50

The decoder (ours only, for showing subgoals) keeps its initialisation. LayerNorm's eps stays
torch's 1e-5 (Flax: 1e-6).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from torch import nn

from coghp_core.agents.hiql import HIQLAgent, HIQLConfig
from coghp_core.checkpoint import CHECKPOINT_NAME, save_checkpoint


def _layers(params: dict[str, np.ndarray], prefix: str, kind: str) -> list[dict[str, np.ndarray]]:
    """Flax's `prefix/{kind}_i/{name}` arrays as a list ordered by i."""
    out: dict[int, dict[str, np.ndarray]] = {}
    for key, value in params.items():
        if key.startswith(prefix + "/") and key[len(prefix) + 1:].startswith(kind + "_"):
            layer, name = key[len(prefix) + 1:].split("/")
            out.setdefault(int(layer.split("_")[1]), {})[name] = value
    return [out[i] for i in sorted(out)]


def _load_mlp(module: nn.Module, dense: list[dict[str, np.ndarray]], norms: list[dict[str, np.ndarray]]) -> None:
    """Copy Flax Dense / LayerNorm layers into a torch module's Linear / LayerNorm layers, in order."""
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    lns = [m for m in module.modules() if isinstance(m, nn.LayerNorm)]
    if len(linears) != len(dense) or len(lns) != len(norms):
        raise SystemExit(f"layer counts differ: torch {len(linears)} Linear / {len(lns)} LayerNorm, "
                         f"Flax {len(dense)} Dense / {len(norms)} LayerNorm")
    with torch.no_grad():
        for lin, d in zip(linears, dense):
            lin.weight.copy_(torch.as_tensor(d["kernel"].T))
            lin.bias.copy_(torch.as_tensor(d["bias"]))
        for ln, d in zip(lns, norms):
            ln.weight.copy_(torch.as_tensor(d["scale"]))
            ln.bias.copy_(torch.as_tensor(d["bias"]))


def _load_ensemble(heads: nn.Module, dense: list[dict[str, np.ndarray]], norms: list[dict[str, np.ndarray]]) -> None:
    """Flax's vmapped value MLP (kernels (E, in, out)) into an EnsembleMLP (biases and LN as (E, 1, d))."""
    with torch.no_grad():
        for i, d in enumerate(dense):
            heads.weights[i].copy_(torch.as_tensor(d["kernel"]))
            heads.biases[i].copy_(torch.as_tensor(d["bias"])[:, None])
        for i, d in enumerate(norms):
            heads.ln_scales[i].copy_(torch.as_tensor(d["scale"])[:, None])
            heads.ln_shifts[i].copy_(torch.as_tensor(d["bias"])[:, None])


def convert(params: dict[str, np.ndarray]) -> HIQLAgent:
    """An HIQLAgent with the parameters' shapes (dims, widths) and values; the rest OGBench's defaults."""
    rep = "modules_goal_rep/layers_0"
    rep_dense = _layers(params, rep, "Dense")
    actor_dense = _layers(params, "modules_high_actor/actor_net", "Dense")
    cfg = HIQLConfig(batch_size=256, rep_dim=rep_dense[-1]["kernel"].shape[1],
                     value_hidden_dims=tuple(d["kernel"].shape[1] for d in rep_dense[:-1]),
                     actor_hidden_dims=tuple(d["kernel"].shape[1] for d in actor_dense))
    obs_dim = rep_dense[0]["kernel"].shape[0] // 2
    agent = HIQLAgent(obs_dim, params["modules_low_actor/mean_net/kernel"].shape[1], cfg)
    value = agent.nets["value"]
    _load_mlp(value.goal_rep, _layers(params, rep, "Dense"), _layers(params, rep, "LayerNorm"))
    for module, name in ((value.heads, "modules_value"), (agent.targets["value_heads"], "modules_target_value")):
        _load_ensemble(module, _layers(params, f"{name}/value_net", "Dense"),
                       _layers(params, f"{name}/value_net", "LayerNorm"))
    for actor in ("high_actor", "low_actor"):
        dense = _layers(params, f"modules_{actor}/actor_net", "Dense")
        dense.append({k: params[f"modules_{actor}/mean_net/{k}"] for k in ("kernel", "bias")})
        _load_mlp(agent.nets[actor], dense, [])
    return agent


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("params", type=Path, help="params.npz written by ogbench_hiql.py")
    p.add_argument("--out", type=Path, required=True, help="run directory to write")
    p.add_argument("--env", default="pointmaze-medium-navigate-v0", help="the env the parameters were trained on")
    p.add_argument("--step", type=int, default=25000, help="updates the parameters were trained for (recorded)")
    args = p.parse_args(argv)
    with np.load(args.params) as f:
        params = {k: f[k] for k in f.files}
    agent = convert(params)
    agent.step = args.step
    save_checkpoint(args.out / CHECKPOINT_NAME, {
        "agent": HIQLAgent.name, "env_name": args.env, "config": agent.cfg.to_dict(), "obs_dim": agent.obs_dim,
        "action_dim": agent.action_dim, "state": agent.state_dict(), "step": args.step})
    print(f"wrote {args.out / CHECKPOINT_NAME} (OGBench JAX HIQL parameters, step {args.step})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
