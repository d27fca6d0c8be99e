"""When does CoGHP's value rank a maze branch right? Value-only training past a run's budget.

Under the paper's alternating update the value step reads only the batch's value fields and never
the policy (`CoGHPAgent.value_step`). So value steps alone, on the batches `coghp train` would draw
(same sampler, same seed), train the value of the full run bit for bit, at a fraction of the cost
of a full update. This script does that and, every --check-every updates, records the branch
diagnostic's H1 (benchmarks/branch_diagnostic.py) at one point: the mean advantage A^h of the
relabelled pairs that lead toward the task's goal and of those that lead away, the toward mode's
share of the AWR weight, and V(., g) along the BFS path. It answers H4 of the branch-stall issue:
is the task-4 failure at 25 k a budget the value has not reached yet?

    .venv/bin/python benchmarks/value_horizon.py --seed 0 --steps 100000 --dataset-dir data \\
        --out runs/value-horizon-s0

With --agent coghp-qd the value step trains its learned distance d too, and the checks measure the
critic its subgoals are weighted by, V_d = -(1 - gamma^d) / (1 - gamma), on the reference value's scale;
--critic-only trains the distance alone (the value stays at its initialisation): issue 32's cheap gate,
whose verdict branch_diagnostic.py prints for OUT.

    .venv/bin/python benchmarks/value_horizon.py --agent coghp-qd --critic-only --seed 0 --steps 25000 \\
        --check-every 2500 --dataset-dir data --out runs/distance-gate-s0

OUT/checkpoint.pt is a `coghp train` checkpoint (untrained policy), so the diagnostic reads it and
a rerun of the same command continues from it exactly; --from RUN starts from a training run's
checkpoint instead (its value, target, value optimiser and batch RNG: the run's own value,
continued). OUT/horizon.csv holds one row per check, OUT/metrics.csv the value loss every
--log-every updates (comparable row for row with the run's), OUT/reference.json the same measures under
the reference value (branch_diagnostic.reference_ranking: the shortest path at the data's mean speed, whose
ranking at a dead end any Bellman-consistent value shares), OUT/horizon.png the plot, the reference dashed.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from branch_diagnostic import (  # noqa: E402
    awr_settings, bfs_path, critic_ranking, mean_speed, reference_ranking, split_pairs, value_ranking)

from coghp_core.agents import get_agent  # noqa: E402
from coghp_core.checkpoint import CHECKPOINT_NAME, build_agent, load_checkpoint, save_checkpoint  # noqa: E402
from coghp_core.data.dataset import load as load_dataset  # noqa: E402
from coghp_core.envs import make_env  # noqa: E402
from coghp_core.errors import ConfigError  # noqa: E402
from coghp_core.rundir import MetricsLog  # noqa: E402
from coghp_core.train import StopFlag, TrainSpec, checkpoint_payload, make_config, parse_overrides, sampler_for  # noqa: E402

TASK4_START = (16.1, 20.4)  # pointmaze-medium task 4's start, in the dead-end cell: where the value picks a branch


def start_agent(out: Path, source: str | None, spec: TrainSpec, obs_dim: int, action_dim: int):
    """(agent, batch RNG, elapsed seconds): from OUT's checkpoint, else --from's, else fresh from the seed."""
    ckpt = out / CHECKPOINT_NAME
    if ckpt.exists() or source:
        payload = load_checkpoint(ckpt if ckpt.exists() else source)
        agent = build_agent(payload)
        rng = np.random.default_rng()
        rng.bit_generator.state = payload["np_rng"]
        elapsed = float(payload.get("wall_time", 0.0))
    else:
        agent = get_agent(spec.agent)[0](obs_dim, action_dim, make_config(spec), seed=spec.seed)
        rng, elapsed = np.random.default_rng(spec.seed), 0.0
    if getattr(agent.cfg, "update_scheme", None) != "alternating":
        raise ConfigError("value-only training reproduces a run's value only under the alternating update (CoGHP "
                          "`paper`); under `joint` the actor's gradients move phi: train that run with `coghp train`")
    return agent, rng, elapsed


def check_row(agent, pairs, path, goal_xy: np.ndarray) -> dict[str, float]:
    """H1 under the critic that weights the agent's subgoals: coghp-qd's V_d, or else the value."""
    if hasattr(agent, "subgoal_critic"):
        r = critic_ranking(agent, *pairs, path, goal_xy)
        modes, along = r["modes"], r["value_along_path"]
    else:
        r = value_ranking(agent, *pairs, path, goal_xy)
        modes, along = r["H1_modes"], r["H1_value_along_path"]
    if not (modes["toward"]["pairs"] and modes["away"]["pairs"]):
        raise ConfigError(f"the dataset has {modes['toward']['pairs']} pairs toward the goal and "
                          f"{modes['away']['pairs']} away from it near the point: pick a --point at a branch "
                          "or a larger --radius")
    row = {"step": agent.step, "toward_adv": round(modes["toward"]["mean_adv"], 4),
           "away_adv": round(modes["away"]["mean_adv"], 4), "toward_share": round(modes["toward"]["weight_share"], 4)}
    row.update({f"v{i}": round(v, 3) for i, (_, v) in enumerate(along)})
    return row


def plot(horizon_csv: Path, out_png: Path, path: list[np.ndarray], reference: dict, critic: str = "V") -> Path:
    """A^h per mode and the critic (`critic`: V, or coghp-qd's V_d) along the path over the checks, with the
    reference value's (dashed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.atleast_1d(np.genfromtxt(horizon_csv, delimiter=",", names=True))
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for key, marker, colour, label in (("toward", "o-", "C0", "pairs toward the goal"),
                                       ("away", "s-", "C1", "pairs away (into the dead end)")):
        a.plot(d["step"], d[f"{key}_adv"], marker, color=colour, label=label)
        a.axhline(reference["modes"][key]["mean_adv"], color=colour, ls="--", lw=1)
    a.axhline(0, color="0.6", lw=0.8)
    a.set_xlabel("updates")
    a.set_ylabel("mean A^h at the point")
    a.legend()
    a.set_title(f"H1: which branch {critic} prefers (dashed: reference)")
    cols = [n for n in d.dtype.names if n.startswith("v") and n[1:].isdigit()]
    cmap = plt.get_cmap("viridis")
    for i, row in enumerate(d):
        b.plot(range(len(cols)), [row[c] for c in cols], color=cmap(i / max(len(d) - 1, 1)),
               label=f"{int(row['step'])}" if i in (0, len(d) - 1) else None)
    b.plot(range(len(cols)), [v for _, v in reference["value_along_path"][:len(cols)]], "k--", label="reference")
    b.set_xticks(range(len(cols)), [f"({p[0]:.0f},{p[1]:.0f})" for p in path[:len(cols)]], rotation=60, fontsize=7)
    b.set_xlabel("BFS path, start to goal")
    b.set_ylabel(f"{critic}(., g)")
    b.legend(title="updates")
    b.set_title(f"{critic} along the path")
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return out_png


def run(args: argparse.Namespace) -> Path:
    out = Path(args.out)
    torch.set_num_threads(args.threads)
    spec = TrainSpec(env_name=args.env, agent=args.agent, preset=args.preset, seed=args.seed, precision="fp32",
                     overrides=parse_overrides(args.set)).check()
    _, train_ds, _ = load_dataset(args.env, args.dataset_dir)
    agent, rng, elapsed = start_agent(out, args.source, spec, train_ds["observations"].shape[1],
                                      train_ds["actions"].shape[1])
    if args.critic_only and not hasattr(agent, "distance_step"):
        raise ConfigError(f"--critic-only trains coghp-qd's distance alone; {type(agent).name} has none "
                          "(add --agent coghp-qd)")
    step = agent.distance_step if args.critic_only else agent.value_step
    out.mkdir(parents=True, exist_ok=True)
    maze = make_env(args.env).unwrapped
    info = maze.task_infos[args.task - 1]
    start_xy, goal_xy = (np.asarray(maze.ij_to_xy(info[k]), float) for k in ("init_ij", "goal_ij"))
    pairs = split_pairs(train_ds, maze, np.asarray(args.point, float), goal_xy, args.radius, agent.cfg.subgoal_steps)
    path = bfs_path(maze, start_xy, goal_xy)
    alpha, clip, _ = awr_settings(agent.cfg)
    reference = reference_ranking(maze, *pairs, path, goal_xy, mean_speed(train_ds), agent.cfg.discount, alpha, clip)
    (out / "reference.json").write_text(json.dumps(reference, indent=2) + "\n")
    resumed = agent.step if (out / CHECKPOINT_NAME).exists() else None
    horizon, metrics = MetricsLog(out / "horizon.csv", resumed), MetricsLog(out / "metrics.csv", resumed)
    sampler = sampler_for(agent.cfg, train_ds)
    if resumed is None:
        horizon.append(check_row(agent, pairs, path, goal_xy))

    def save() -> None:
        horizon.flush()
        metrics.flush()
        save_checkpoint(out / CHECKPOINT_NAME, checkpoint_payload(type(agent).name, args.env, agent,
                                                                  agent.state_dict(), rng, elapsed))

    bar = tqdm(total=args.steps, initial=agent.step, desc="distance steps" if args.critic_only else "value steps",
               unit="step", dynamic_ncols=True)
    with StopFlag() as flag:
        while agent.step < args.steps and not flag.stop:
            t0 = time.perf_counter()
            info = step(agent.to_tensors(sampler.sample(agent.cfg.batch_size, rng)))
            agent.step += 1
            elapsed += time.perf_counter() - t0
            bar.update()
            if agent.step % args.log_every == 0:
                metrics.append({"step": agent.step, **{k: round(float(v), 6) for k, v in info.items()}})
            if agent.step % args.check_every == 0:
                row = check_row(agent, pairs, path, goal_xy)
                horizon.append(row)
                bar.write(f"step {agent.step}: A^h toward {row['toward_adv']}, away {row['away_adv']}, "
                          f"toward share {row['toward_share'] * 100:.0f} %")
                save()
    bar.close()
    if agent.step % args.check_every:  # a check step has just saved
        save()
    horizon.close()
    metrics.close()
    png = plot(out / "horizon.csv", out / "horizon.png", path, reference,
               "V_d" if hasattr(agent, "subgoal_critic") else "V")
    print(f"{'stopped' if flag.stop else 'done'} at step {agent.step}: {png}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="pointmaze-medium-navigate-v0", help="a point maze")
    p.add_argument("--agent", default="coghp", choices=("coghp", "coghp-qd"),
                   help="coghp, or coghp-qd (its value step trains its distance too; the checks measure V_d)")
    p.add_argument("--critic-only", action="store_true",
                   help="coghp-qd: train the distance alone, the value stays at its initialisation")
    p.add_argument("--preset", default="paper", help="CoGHP preset (its update scheme must be alternating)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override, as in coghp train")
    p.add_argument("--seed", type=int, default=0, help="the training run's seed (initialisation and batches)")
    p.add_argument("--steps", type=int, default=100_000, help="value updates in all (a resumed run counts its own)")
    p.add_argument("--check-every", type=int, default=5000, help="updates between H1 checks (and checkpoints)")
    p.add_argument("--log-every", type=int, default=100, help="updates between metrics.csv rows")
    p.add_argument("--task", type=int, default=4, help="evaluation task whose goal the value is asked about")
    p.add_argument("--point", type=float, nargs=2, default=TASK4_START, help="where the pairs are taken, x y")
    p.add_argument("--radius", type=float, default=1.0, help="dataset states within this distance are the pairs")
    p.add_argument("--dataset-dir", default="data", help="where `coghp datagen` wrote the dataset")
    p.add_argument("--from", dest="source", default=None, help="start from this training run's checkpoint")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--out", required=True, help="output folder (continued if it holds a checkpoint)")
    try:
        run(p.parse_args(argv))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
