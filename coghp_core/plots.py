"""Draw a run's learning curves and, for mazes, rollouts with their decoded subgoal chains (PNG).

RUN/plots/curves.png: losses, value estimates and (if RUN/eval.csv exists) success over steps.
RUN/plots/rollout_task{i}.png (navigation: pointmaze, antmaze, humanoidmaze): the maze, the agent's
path, the goal and, at a few moments, the decoded subgoal chain agent -> z_1 -> ... -> z_H -> goal
(nearest blue, then green, farthest red, as in the paper's figure), all in the x, y plane (the
first two state values; an ant's subgoals are full 29-value states, drawn at their x, y).
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from coghp_core.checkpoint import build_agent, load_checkpoint
from coghp_core.presets import NAVIGATION, parse_env


def subgoal_colors(h: int) -> list[tuple[float, float, float]]:
    """Nearest blue, then green, farthest red; interpolated for longer chains (near -> far order)."""
    anchors = np.array([[0.12, 0.35, 0.95], [0.15, 0.7, 0.2], [0.9, 0.15, 0.15]])
    if h <= 0:
        return []
    if h == 1:
        return [tuple(anchors[0])]
    t = np.linspace(0, 2, h)
    out = []
    for x in t:
        i = min(int(x), 1)
        out.append(tuple(anchors[i] + (x - i) * (anchors[i + 1] - anchors[i])))
    return out


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) if r[k] not in ("", None) else np.nan for r in rows]) for k in rows[0]}


def plot_curves(run: Path, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = _read_csv(run / "metrics.csv")
    panels = [("value/loss", "value loss"), ("value/v_mean", "mean V"), ("action/loss", "action loss"),
              ("subgoal/loss", "subgoal loss"), ("action/mse", "action MSE"), ("decoder/mse", "decoder MSE")]
    panels = [p for p in panels if p[0] in m]
    ev = _read_csv(run / "eval.csv") if (run / "eval.csv").exists() else {}
    n = len(panels) + (1 if ev else 0)
    cols = 3
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(4 * cols, 3 * ((n + cols - 1) // cols)), squeeze=False)
    for ax, (key, title) in zip(axes.flat, panels):
        ax.plot(m["step"], m[key], lw=1)
        ax.set_title(title)
        ax.set_xlabel("step")
    if ev:
        ax = axes.flat[len(panels)]
        ax.plot(ev["step"], 100 * ev["overall"], "k-o", label="overall")
        for k in ev:
            if k.startswith("task"):
                ax.plot(ev["step"], 100 * ev[k], lw=0.8, alpha=0.6, label=k)
        ax.set_ylim(-5, 105)
        ax.set_title("success %")
        ax.set_xlabel("step")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(run.name)
    fig.tight_layout()
    path = out / "curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_expert_curves(run: Path, out: Path) -> Path:
    """A `coghp expert train` run: return, speed along the command, temperature, entropy, critic loss."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = _read_csv(run / "metrics.csv")
    panels = [("train_return", "training return (last 10 episodes)"),
              ("eval_speed", "eval speed along the command (m/s)"), ("eval_fall_rate", "eval falls (fraction)"),
              ("alpha", "temperature alpha"), ("entropy", "policy entropy"), ("critic_loss", "critic loss")]
    panels = [p for p in panels if p[0] in m and np.isfinite(m[p[0]]).any()]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), squeeze=False)
    for ax, (key, title) in zip(axes.flat, panels):
        ok = np.isfinite(m[key])
        ax.plot(m["step"][ok], m[key][ok], "-o" if key.startswith("eval") else "-", lw=1, ms=3)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("environment step")
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.suptitle(f"SAC expert: {run.name}")
    fig.tight_layout()
    path = out / "expert-curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def draw_maze(ax, env) -> None:
    from matplotlib.patches import Rectangle

    u = env.unwrapped
    unit = u._maze_unit
    for i, j in np.argwhere(np.asarray(u.maze_map) == 1):
        x, y = j * unit - u._offset_x, i * unit - u._offset_y
        ax.add_patch(Rectangle((x - unit / 2, y - unit / 2), unit, unit, color="0.35"))
    ax.set_aspect("equal")
    ax.autoscale_view()


XY = slice(0, 2)  # OGBench navigation states (point mass, ant, humanoid) start with the agent's x, y


def chain_xy(trace: dict[str, np.ndarray], t: int) -> np.ndarray:
    """(H + 2, 2): the x, y plane of the chain drawn at step `t`: agent -> z_1 (nearest) -> ... -> z_H -> goal.

    `trace["subgoals"][t]` holds the decoded subgoal states far -> near (row 0 = z_H), full states
    (29 values for the ant), of which only x, y are drawn."""
    subs = trace["subgoals"][t]
    return np.concatenate([trace["observations"][t, XY][None], subs[::-1, XY], trace["goal"][XY][None]])


def plot_rollouts(run: Path, out: Path, tasks: list[int], every: int = 100) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from coghp_core.envs import make_env
    from coghp_core.evaluate import evaluate

    payload = load_checkpoint(run)
    env_name = payload["env_name"]
    if parse_env(env_name)[0] not in NAVIGATION:
        return []
    agent = build_agent(payload, with_optimizers=False)
    res = evaluate(agent, env_name, tasks=tasks, episodes=1, record=True, show_progress=False)
    env = make_env(env_name)
    paths = []
    for task_id, trace in res["traces"].items():
        fig, ax = plt.subplots(figsize=(6, 6))
        draw_maze(ax, env)
        xy = trace["observations"][:, XY]
        ax.plot(xy[:, 0], xy[:, 1], color="0.1", lw=1.2, label="agent path")
        ax.plot(*xy[0], "ko", ms=7, label="start")
        ax.plot(*trace["goal"][XY], marker="*", color="gold", mec="k", ms=18, ls="", label="goal")
        h = trace["subgoals"].shape[1]  # (T, H, obs_dim), far -> near
        colors = subgoal_colors(h)  # near -> far
        for t in range(0, len(trace["subgoals"]), every):
            chain = chain_xy(trace, t)
            ax.plot(chain[:, 0], chain[:, 1], color="0.5", lw=0.7, ls="--")
            for i in range(h):
                ax.plot(*chain[1 + i], "o", color=colors[i], ms=6, mec="k", mew=0.4,
                        label=f"z_{i + 1}" if t == 0 else None)
        success = res["tasks"][task_id]["success"] > 0
        ax.set_title(f"{env_name} task {task_id}: {'success' if success else 'failure'} (step {payload['step']})")
        ax.legend(loc="upper right", fontsize=7)
        fig.tight_layout()
        path = out / f"rollout_task{task_id}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    env.close()
    return paths


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_path", metavar="RUN", help="run directory made by coghp train or coghp expert train")
    p.add_argument("--out", help="output folder (default: RUN/plots)")
    p.add_argument("--tasks", default="1,2,3,4,5", help="evaluation tasks to draw rollouts for ('' for none)")
    p.add_argument("--every", type=int, default=100, help="draw the subgoal chain every N steps of the rollout")


def run(args: argparse.Namespace) -> int:
    from coghp_core.evaluate import parse_tasks

    run_dir = Path(args.run_path)
    out = Path(args.out) if args.out else run_dir / "plots"
    out.mkdir(parents=True, exist_ok=True)
    if (run_dir / "expert-checkpoint.pt").exists():
        print(f"wrote {plot_expert_curves(run_dir, out)}")
        return 0
    made = [plot_curves(run_dir, out)]
    tasks = parse_tasks(args.tasks)
    if tasks:
        made += plot_rollouts(run_dir, out, tasks, args.every)
    for p in made:
        print(f"wrote {p}")
    return 0
