"""Draw a run's learning curves and, for mazes, rollouts with their decoded subgoal chains (PNG).

RUN/plots/curves.png: every logged loss and value estimate over gradient steps (log scale where a
curve spans two decades or more) and, if RUN/eval.csv exists, success per evaluation task.
RUN/plots/rollout_task{i}.png (navigation: pointmaze, antmaze, humanoidmaze): the maze, the agent's
path coloured by time, the goal and, every --every steps, the decoded subgoal chain
agent -> z_1 -> ... -> z_H -> goal (skipped while the agent has not moved half a maze cell since the
last chain drawn, so a stuck agent's chains do not pile up; the chain's line coloured by the same time scale; the
subgoals in `coghp_core.palette`'s nearest-blue, green, farthest-red), all in the x, y plane (the
first two state values; an ant's subgoals are full 29-value states, drawn at their x, y).
A `coghp expert train` run gets RUN/plots/expert-curves.png instead. Manipulation envs have no
rollout plot (an exported one, having no curves either, is refused with the reason).
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from coghp_core.errors import ConfigError, RunError
from coghp_core.policy_format import is_policy_dir
from coghp_core.shipped import shipped_or_path
from coghp_core.palette import GOAL_COLOR, rgb01, subgoal_colors
from coghp_core.env_names import NAVIGATION, parse_env
from coghp_core.threads import THREADS_HELP

# Known metrics.csv columns: (panel title, y label). Others are drawn under their own name.
PANELS: dict[str, tuple[str, str]] = {
    "value/loss": ("value loss (expectile regression)", "loss"),
    "value/v_mean": ("mean value estimate V(s, g)", "V (discounted, -1 per step to the goal)"),
    "subgoal/loss": ("subgoal (high-level) AWR loss", "loss"),
    "action/loss": ("action (low-level) AWR loss", "loss"),
    "high_actor/loss": ("high-level actor AWR loss", "loss"),
    "low_actor/loss": ("low-level actor AWR loss", "loss"),
    "actor/loss": ("actor loss", "loss"),
    "critic/loss": ("critic loss", "loss"),
    "subgoal/mse": ("subgoal latent vs the data's, squared error", "squared L2 (latent units)"),
    "action/mse": ("policy mean vs dataset action, squared error", "squared L2 (action units)"),
    "decoder/mse": ("subgoal decoder reconstruction error", "squared L2 (state units)"),
}
SKIPPED = {"step", "train_time", "updates_per_s", "threads"}
# Losses -E[min(exp(alpha A), 100) log pi] whose weights grow as the value function sharpens.
AWR_LOSSES = {"subgoal/loss", "action/loss", "high_actor/loss", "low_actor/loss"}
AWR_ACTOR_AGENTS = ("gcivl",)  # their "actor/loss" is AWR too (gciql, qrl, crl: DDPG+BC; gcbc: BC)
AWR_NOTE = "AWR: the weights exp(αA) grow as V sharpens, so this loss rises by design"
LOG_SCALE_SPAN = 100.0  # a positive curve whose max/min reaches this is drawn on a log axis
TASK_STYLES = [("tab:blue", "o", "-"), ("tab:orange", "s", "--"), ("tab:green", "^", "-."),
               ("tab:red", "D", ":"), ("tab:purple", "v", "-")]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) if r[k] not in ("", None) else np.nan for r in rows]) for k in rows[0]}


def _run_info(run: Path) -> dict[str, Any]:
    """The run's spec from RUN/config.json (agent, env, preset, seed), or {} if there is none."""
    try:
        return json.loads((run / "config.json").read_text()).get("spec", {})
    except (OSError, json.JSONDecodeError):
        return {}


def wants_log_scale(values: np.ndarray) -> bool:
    """A curve that is positive and spans LOG_SCALE_SPAN (two decades) or more."""
    v = values[np.isfinite(values)]
    return len(v) > 1 and bool((v > 0).all()) and v.max() / v.min() >= LOG_SCALE_SPAN


def _steps_axis(ax, label: str) -> None:
    from matplotlib.ticker import EngFormatter

    ax.xaxis.set_major_formatter(EngFormatter(sep=""))
    ax.set_xlabel(label)
    ax.grid(alpha=0.3)


def plot_success(ax, ev: dict[str, np.ndarray], offset: float = 1.5) -> None:
    """Overall and per-task success (%) over steps. Tasks get their own colour, marker and dash and are
    nudged `offset` points apart so that tasks at the same rate stay visible; the legend sits outside."""
    ax.plot(ev["step"], 100 * ev["overall"], "k-", lw=2.2, label="overall (mean of tasks)")
    tasks = [k for k in ev if k.startswith("task")]
    for i, key in enumerate(tasks):
        color, marker, dash = TASK_STYLES[i % len(TASK_STYLES)]
        nudge = (i - (len(tasks) - 1) / 2) * offset
        ax.plot(ev["step"], 100 * ev[key] + nudge, color=color, marker=marker, ls=dash, lw=1, ms=4,
                label=key.replace("task", "task "))
    ax.set_ylim(-8, 108)
    ax.set_ylabel("success rate (%)")
    ax.set_title("evaluation success per task")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, borderaxespad=0,
              title=f"tasks nudged ±{offset:g} pt", title_fontsize=6)


def _save(fig, path: Path) -> Path:
    """Write a figure; bbox "tight" keeps legends placed beside or below their axes in the image."""
    path.parent.mkdir(parents=True, exist_ok=True)  # here, so a plot that draws nothing makes no folder
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return path


def plot_curves(run: Path, out: Path) -> Path:
    return _save(curves_figure(run), out / "curves.png")


def eval_points(run: Path) -> dict[str, np.ndarray]:
    """Success over steps: RUN/eval.csv (`--eval-every`) plus RUN/eval.json (`coghp eval --json`, the
    quickstart's final evaluation) where it measured a step eval.csv has not; {} if neither exists."""
    ev = _read_csv(run / "eval.csv") if (run / "eval.csv").exists() else {}
    try:
        res = json.loads((run / "eval.json").read_text())
        step, overall = float(res["step"]), float(res["overall"])
        tasks = {f"task{int(t)}": float(v["success"]) for t, v in res["tasks"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return ev
    if ev and (step in ev["step"] or set(tasks) - set(ev)):
        return ev  # measured already, or other tasks than the curve's
    row = {"step": step, "overall": overall, **tasks}
    merged = {k: np.append(ev.get(k, np.zeros(0)), row.get(k, np.nan)) for k in (list(ev) or list(row))}
    order = np.argsort(merged["step"], kind="stable")
    return {k: v[order] for k, v in merged.items()}


def curves_figure(run: Path):
    """The figure of RUN/metrics.csv (and RUN/eval.csv): one panel per logged quantity."""
    m = _read_csv(run / "metrics.csv")
    info = _run_info(run)
    agent = info.get("agent", "")
    awr = AWR_LOSSES | ({"actor/loss"} if agent in AWR_ACTOR_AGENTS else set())
    keys = [k for k in PANELS if k in m] + [k for k in m if k not in PANELS and k not in SKIPPED
                                            and not k.endswith(("/adv", "/v_min"))]
    keys = [k for k in keys if np.isfinite(m[k]).any()]
    ev = eval_points(run)
    n = len(keys) + (1 if ev else 0)
    cols = 3
    rows = max(1, (n + cols - 1) // cols)
    fig, axes = _pyplot().subplots(rows, cols, figsize=(4.6 * cols, 3.3 * rows), squeeze=False)
    for ax, key in zip(axes.flat, keys):
        title, ylabel = PANELS.get(key, (key, key.split("/")[-1]))
        ax.plot(m["step"], m[key], lw=1)
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(ylabel, fontsize=8)
        if wants_log_scale(m[key]):
            ax.set_yscale("log")
            ax.set_title(f"{title} (log scale)", fontsize=9)
        if key in awr:  # one line between the title and the axes, clear of the curve
            ax.set_title(ax.get_title(), fontsize=9, pad=13)
            ax.text(0.5, 1.015, AWR_NOTE, transform=ax.transAxes, fontsize=6.5, ha="center", va="bottom", color="0.3")
        _steps_axis(ax, "gradient step")
    if ev:
        ax = axes.flat[len(keys)]
        plot_success(ax, ev)
        _steps_axis(ax, "gradient step")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    if info:
        what = (f"{info.get('agent', '?')} on {info.get('env_name', '?')}, preset {info.get('preset', '?')}, "
                f"seed {info.get('seed', '?')}")
    else:
        what = run.name
    last = int(m["step"][-1]) if "step" in m and len(m["step"]) else 0
    fig.suptitle(f"Training curves: {what} ({last:,} updates)")
    fig.tight_layout()
    return fig


def _expert_final_eval(run: Path) -> dict[str, Any] | None:
    """The saved expert's own evaluation (expert.json) where metrics.csv has no eval columns (older runs)."""
    for meta in (run / "expert" / "expert.json", run.parent / "expert.json"):
        if meta.is_file():
            try:
                data = json.loads(meta.read_text())
            except json.JSONDecodeError:
                continue
            if "eval_speed" in data:
                return data
    return None


def plot_expert_curves(run: Path, out: Path) -> Path:
    return _save(expert_figure(run), out / "expert-curves.png")


def expert_figure(run: Path):
    """A `coghp expert train` run: return, speed along the command, fall rate, temperature, entropy, critic loss."""
    m = _read_csv(run / "metrics.csv")
    final = _expert_final_eval(run)
    last = int(np.nanmax(m["step"])) if "step" in m and len(m["step"]) else 0
    panels = [("train_return", "training return (last 10 episodes)", "return"),
              ("eval_speed", "evaluation speed along the commanded direction", "speed (m/s)"),
              ("eval_fall_rate", "evaluation falls", "episodes that fell (%)"),
              ("alpha", "SAC temperature α", "α"), ("entropy", "policy entropy", "entropy (nats)"),
              ("critic_loss", "critic loss", "loss")]
    fig, axes = _pyplot().subplots(2, 3, figsize=(13, 6.5), squeeze=False)
    for ax, (key, title, ylabel) in zip(axes.flat, panels):
        scale = 100.0 if key == "eval_fall_rate" else 1.0
        ok = np.isfinite(m[key]) if key in m else np.zeros(0, dtype=bool)
        if ok.any():
            ax.plot(m["step"][ok], scale * m[key][ok], "-o" if key.startswith("eval") else "-", lw=1, ms=3)
            if wants_log_scale(m[key][ok]):
                ax.set_yscale("log")
                title += " (log scale)"
        elif key.startswith("eval") and final is not None:
            ax.plot([final["train_steps"]], [scale * final[key]], "o", ms=7, color="tab:blue")
            ax.text(0.03, 0.95, "only the saved expert's evaluation\n(this run's metrics.csv predates the column)",
                    transform=ax.transAxes, fontsize=7, va="top", color="0.3")
        else:
            ax.text(0.5, 0.5, f"{key} was not recorded", transform=ax.transAxes, ha="center", color="0.4")
        if key == "eval_fall_rate":
            ax.set_ylim(-5, 105)
        if last:
            ax.set_xlim(0, 1.03 * last)  # every panel on the run's whole step range
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(ylabel, fontsize=8)
        _steps_axis(ax, "environment step")
    fig.suptitle(f"SAC locomotion expert ({_expert_robot(run)}), {last:,} environment steps: {run}")
    fig.tight_layout()
    return fig


def _expert_robot(run: Path) -> str:
    try:
        return str(json.loads((run / "config.json").read_text()).get("robot", "?"))
    except (OSError, json.JSONDecodeError):
        return "?"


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


def chain_steps(xy: np.ndarray, every: int, min_move: float) -> list[int]:
    """The steps whose subgoal chain is drawn: every `every`-th, less those where the agent is within
    `min_move` of where the last drawn chain started (a standing agent would stack identical chains)."""
    drawn: list[int] = []
    for t in range(0, len(xy), max(1, every)):
        if not drawn or np.linalg.norm(xy[t] - xy[drawn[-1]]) >= min_move:
            drawn.append(t)
    return drawn


def draw_rollout(ax, env, trace: dict[str, np.ndarray], every: int, cmap: str = "viridis"):
    """The maze, the path coloured by step, and every `every` steps the subgoal chain (line in the
    step's colour, z_i in the palette's colours). Returns the mappable for a colour bar."""
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    draw_maze(ax, env)
    xy = trace["observations"][:, XY]
    steps = len(xy) - 1
    norm = Normalize(0, max(steps, 1))
    colormap = colormaps[cmap]
    segments = np.stack([xy[:-1], xy[1:]], axis=1)
    path = LineCollection(segments, cmap=colormap, norm=norm, lw=2.0, label="agent path")
    path.set_array(np.arange(len(segments)))
    ax.add_collection(path)
    ax.plot(*xy[0], "o", color="white", mec="k", ms=8, ls="", label="start", zorder=4)
    ax.plot(*trace["goal"][XY], marker="*", color=rgb01(GOAL_COLOR), mec="k", ms=18, ls="", label="goal", zorder=4)
    h = trace["subgoals"].shape[1]  # (T, H, obs_dim), far -> near
    colors = [rgb01(c) for c in subgoal_colors(h)]  # near -> far
    for t in chain_steps(xy[:len(trace["subgoals"])], every, env.unwrapped._maze_unit / 2):
        chain = chain_xy(trace, t)
        ax.plot(chain[:, 0], chain[:, 1], color=colormap(norm(t)), lw=1.0, ls="--", zorder=3)
        for i in range(h):
            name = f"z_{i + 1}" + (" (nearest)" if i == 0 and h > 1 else " (farthest)" if i == h - 1 and h > 1 else "")
            ax.plot(*chain[1 + i], "o", color=colors[i], ms=6, mec="k", mew=0.5, zorder=5,
                    label=name if t == 0 else None)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return path


def plot_rollouts(run: Path, out: Path, tasks: list[int], every: int = 100, threads: int = 0) -> list[Path]:
    """One rollout per task drawn in its maze; a manipulation env gets none (a note on stderr says so,
    and a one-line ConfigError for an exported policy, which has nothing else to draw)."""
    from coghp_core.evaluate import evaluate, load_evaluable, make_quiet_env

    source = load_evaluable(run)  # a run or an exported policy directory
    env_name = source.env_name
    if parse_env(env_name)[0] not in NAVIGATION:
        why = (f"no rollout plots for {env_name}: they are drawn in a maze's x, y plane (pointmaze, antmaze, "
               f"humanoidmaze); watch this policy with `coghp demo --policy {run}` or score it with "
               f"`coghp eval {run}`")
        if is_policy_dir(run):
            raise ConfigError(why)
        print(why, file=sys.stderr)
        return []
    res = evaluate(source.act, env_name, tasks=tasks, episodes=1, record=True, show_progress=False, threads=threads)
    env = make_quiet_env(env_name)
    paths = []
    for task_id, trace in res["traces"].items():
        fig = rollout_figure(env, trace, every, title=(
            f"{source.agent} on {env_name}, task {task_id}: "
            + (f"reached the goal in {len(trace['actions'])} steps" if res["tasks"][task_id]["success"] > 0
               else f"did not reach the goal ({len(trace['actions'])} steps)")
            + f"\npolicy after {source.step:,} updates; subgoal chain every {every} steps"))
        paths.append(_save(fig, out / f"rollout_task{task_id}.png"))
    env.close()
    return paths


def rollout_figure(env, trace: dict[str, np.ndarray], every: int, title: str):
    """One recorded episode (`evaluate(..., record=True)`'s trace) drawn with a step colour bar."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.2, 6))
    mappable = draw_rollout(ax, env, trace, every)
    fig.colorbar(mappable, ax=ax, fraction=0.046, pad=0.03, label="environment step")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=4, fontsize=7)
    return fig


def plot_run(run: Path, out: Path, tasks: list[int] | None, every: int = 100, threads: int = 0) -> list[Path]:
    """Everything `coghp plot` draws for a run into `out`: the curves, then the rollouts of `tasks`
    (an exported policy directory, or a shipped policy's name, has no curves: its rollouts only)."""
    run = shipped_or_path(run)
    policy = is_policy_dir(run)
    if not policy and not (run / "metrics.csv").is_file():
        raise RunError(f"no run at {run} (no metrics.csv): pass a directory made by coghp train, coghp expert "
                       "train or coghp export")
    if (run / "expert-checkpoint.pt").exists():
        return [plot_expert_curves(run, out)]
    made = [] if policy else [plot_curves(run, out)]
    if tasks:
        made += plot_rollouts(run, out, tasks, every, threads)
    return made


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_path", metavar="RUN", help="run directory made by coghp train or coghp expert train, "
                   "or a policy directory made by coghp export or a shipped policy's name (rollouts only)")
    p.add_argument("--out", help="output folder (default: RUN/plots)")
    p.add_argument("--tasks", default="1,2,3,4,5", help="evaluation tasks to draw rollouts for ('' for none)")
    p.add_argument("--every", type=int, default=100, help="draw the subgoal chain every N steps of the rollout")
    p.add_argument("--threads", type=int, default=0, help=THREADS_HELP)


def run(args: argparse.Namespace) -> int:
    from coghp_core.evaluate import parse_tasks

    run_dir = Path(args.run_path)
    out = Path(args.out) if args.out else run_dir / "plots"
    for p in plot_run(run_dir, out, parse_tasks(args.tasks), args.every, args.threads):
        print(f"wrote {p}")
    return 0
