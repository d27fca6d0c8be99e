"""Write tests/fixtures/ogbench_hiql_tiny.npz: a tiny OGBench JAX HIQL network and its outputs.

The parameters (hidden widths 8, rep_dim 3, randomly perturbed so the target value differs from the
online one) and, for 6 fixed states and goals, OGBench's own V, target V and temperature-0 actions,
so `tests/test_benchmark_scripts.py` can check `hiql_from_jax.py` against the reference without JAX.
Run in the JAX environment of `ogbench_hiql.py`:

    PYTHONPATH=/tmp/ogb/impls /tmp/jaxvenv/bin/python benchmarks/reference/make_hiql_fixture.py
"""
from pathlib import Path

import jax
import numpy as np
from agents.hiql import HIQLAgent, get_config
from ogbench_hiql import flat_params

OUT = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "ogbench_hiql_tiny.npz"


def main() -> None:
    cfg = get_config()
    cfg.value_hidden_dims, cfg.actor_hidden_dims, cfg.rep_dim = (8, 8), (8, 8), 3
    rng = np.random.default_rng(0)
    obs = (rng.normal(size=(6, 2)) * 5 + 10).astype(np.float32)
    goals = (rng.normal(size=(6, 2)) * 5 + 10).astype(np.float32)
    agent = HIQLAgent.create(0, obs[:1], np.zeros((1, 2), np.float32), cfg)
    leaves, tree = jax.tree_util.tree_flatten(agent.network.params)
    keys = jax.random.split(jax.random.PRNGKey(1), len(leaves))
    leaves = [x + 0.3 * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys)]
    agent = agent.replace(network=agent.network.replace(params=jax.tree_util.tree_unflatten(tree, leaves)))
    value = np.stack(agent.network.select("value")(obs, goals))
    target = np.stack(agent.network.select("target_value")(obs, goals))
    actions = np.asarray(agent.sample_actions(obs, goals, seed=jax.random.PRNGKey(0), temperature=0.0))
    np.savez(OUT, **{f"params/{k}": v for k, v in flat_params(agent).items()},
             obs=obs, goals=goals, value=value, target_value=target, actions=actions)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
