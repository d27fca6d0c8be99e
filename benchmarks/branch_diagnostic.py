"""Why a CoGHP chain stalls at a branch: the evidence, for one run checkpoint on a maze (point or ant).

Reads CoGHP runs and HIQL runs (whose subgoal is its one latent z = pi_h's output).

At a state where the relabelled data go two ways (by default the stall point of
pointmaze-medium's task 4, in open corridor just outside the dead-end start), prints:

H1  the value's ranking: for the dataset pairs (s, s_k) near the point, k = the run's subgoal
    steps, split by whether s_k lies toward the goal along the maze's BFS path or away from it:
    count, mean A^h = V(s_k, g) - V(s, g), mean clipped AWR weight exp(beta A^h) and the share of
    the total weight each mode gets, for the task's goal g; then V(., g) along the BFS path from
    the task's start to its goal. Beside them the same under a reference value, -(1 - gamma^n) / (1 - gamma)
    with n the steps of the BFS path at the dataset's mean speed. Its ranking at a dead end is the one any
    Bellman-consistent value gives (every way out passes the corridor); its level bounds an expectile
    value's from above (the data do not take the shortest path).
H2  what the subgoal head sees of the goal: cosine similarity of e_g = phi([s; g]) for the task's
    goal with e_g for goals in the dead end and goals past the wall, and which mode the generated
    z_1 points to for each of a fixed set of goals.
H3  phi's geometry: distance between the two modes' mean target latents against their spread, and
    z_1 written as a * (toward mode) + b * (away mode) by least squares (a ~ b: a blend).
For a run whose subgoal weights come from a critic of its own beside the value (coghp-qd: V_d from its
learned quasimetric distance d), H1 once more under that critic, with d along the path and issue 32's
gate: the dead end ranks below the corridor and the corridor gets >= 90 % of the AWR weight.
With --episodes N, success from the task's start to each goal of the fixed set (N episodes each);
with --trace N, where N episodes of the task go (x, y and the nearest decoded subgoal's x, y every 50 steps).
On the ant the points of the path, the branch point and the goals are the task's goal state (the ant
standing as OGBench's goals have it) moved to each x, y; the pairs are the dataset's own states.

    .venv/bin/python benchmarks/branch_diagnostic.py runs/medium --dataset-dir data --episodes 8
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from coghp_core.checkpoint import build_agent, load_checkpoint
from coghp_core.data.dataset import load as load_dataset
from coghp_core.envs import make_env, reset_env
from coghp_core.maze_geodesic import MazeGeodesic, reference_value

# pointmaze-medium: the task-4 start's dead end, goals in the west column (all fail there at 25 k)
# and controls elsewhere, as maze cells (i, j).
DEAD_END = [(6, 5), (6, 6)]
WEST_COLUMN = [(1, 1), (2, 1), (4, 1), (5, 1), (6, 1)]
CONTROLS = [(1, 6), (4, 4), (6, 3)]


def bfs_path(maze, start_xy: np.ndarray, goal_xy: np.ndarray, max_points: int = 40) -> list[np.ndarray]:
    """Waypoints from start to goal, following the environment's own BFS oracle."""
    path, xy = [np.asarray(start_xy, float)], np.asarray(start_xy, float)
    for _ in range(max_points):
        nxt = np.asarray(maze.get_oracle_subgoal(xy, goal_xy)[0], float)  # (subgoal, BFS map)
        if np.allclose(nxt, xy):
            break
        path.append(nxt)
        xy = nxt
    return path


def value_net(agent):
    """The goal-conditioned value V(s, phi([s; g])): CoGHP's `value`, HIQL's `nets["value"]`."""
    return agent.value if hasattr(agent, "value") else agent.nets["value"]


def awr_settings(cfg) -> tuple[float, float, int]:
    """(beta, weight clip, latent width) of the subgoal head: CoGHP's config names, or HIQL's (clip 100)."""
    if hasattr(cfg, "subgoal_alpha"):
        return cfg.subgoal_alpha, cfg.adv_clip, cfg.feature_dim
    return cfg.high_alpha, 100.0, cfg.rep_dim


def value(agent, states: np.ndarray, goals: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        v = value_net(agent)(torch.as_tensor(states, dtype=torch.float32), torch.as_tensor(goals, dtype=torch.float32))
    return v.mean(0).numpy()


def phi(agent, states: np.ndarray, goals: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return value_net(agent).phi(torch.as_tensor(states, dtype=torch.float32),
                                    torch.as_tensor(goals, dtype=torch.float32)).numpy()


def branch_pairs(data: dict[str, np.ndarray], point: np.ndarray, radius: float,
                 k: int) -> tuple[np.ndarray, np.ndarray]:
    """(s, s[min(t + k, trajectory end)]) for every dataset state within `radius` of `point`."""
    obs = data["observations"]
    ends = np.nonzero(data["terminals"])[0]
    near = np.nonzero(np.linalg.norm(obs[:, :2] - point, axis=1) < radius)[0]
    end_of = ends[np.searchsorted(ends, near)]
    return obs[near], obs[np.minimum(near + k, end_of)]


def split_pairs(data: dict[str, np.ndarray], maze, point: np.ndarray, goal_xy: np.ndarray, radius: float,
                k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs at the point, and which of them lead toward the goal along the BFS path (the rest: away)."""
    s, t = branch_pairs(data, point, radius, k)
    toward_dir = np.asarray(maze.get_oracle_subgoal(point, goal_xy)[0], float) - point
    return s, t, (t[:, :2] - s[:, :2]) @ toward_dir > 0


def mode_stats(adv: np.ndarray, toward: np.ndarray, alpha: float, clip: float) -> dict:
    """Per mode (toward / away): pairs, mean A^h, mean clipped weight exp(alpha A^h), share clipped, weight share."""
    w = np.minimum(np.exp(alpha * adv), clip)
    modes = {}
    for name, mask in (("toward", toward), ("away", ~toward)):
        n = int(mask.sum())
        modes[name] = {"pairs": n, "mean_adv": float(adv[mask].mean()) if n else None,
                       "mean_weight": float(w[mask].mean()) if n else None,
                       "clipped": float((w[mask] >= clip).mean()) if n else None,
                       "weight_share": float(w[mask].sum() / max(w.sum(), 1e-9))}
    return modes


def states_at(template: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """`template` (a goal state) moved to each x, y: the point maze's state is its x, y; the ant keeps its pose."""
    xy = np.atleast_2d(np.asarray(xy, float))
    out = np.tile(np.asarray(template, np.float32), (len(xy), 1))
    out[:, :2] = xy
    return out


def value_ranking(agent, s: np.ndarray, t: np.ndarray, toward: np.ndarray, path: list[np.ndarray],
                  goal: np.ndarray) -> dict:
    """H1: per mode, the pairs' advantage A^h for the goal state and their clipped AWR weights; V along the path."""
    g = np.tile(goal.astype(np.float32), (len(s), 1))
    alpha, clip, _ = awr_settings(agent.cfg)
    adv = value(agent, t, g) - value(agent, s, g) if len(s) else np.zeros(0)
    along = value(agent, states_at(goal, path), np.tile(goal, (len(path), 1)))
    return {"H1_modes": mode_stats(adv, toward, alpha, clip),
            "H1_value_along_path": [(p.round(2).tolist(), float(v)) for p, v in zip(path, along)]}


def critic_gate(modes: dict, min_share: float = 0.9) -> dict:
    """Issue 32's gate at the task-4 start: the pairs into the dead end (away) rank below those into the corridor
    (toward) by mean A^h, and the corridor gets at least `min_share` of the AWR weight."""
    toward, away = modes["toward"], modes["away"]
    ranked = bool(toward["pairs"] and away["pairs"] and toward["mean_adv"] > away["mean_adv"])
    share = toward["weight_share"]
    return {"dead_end_below_corridor": ranked, "corridor_share": share, "min_share": min_share,
            "passes": ranked and share >= min_share}


def critic_ranking(agent, s: np.ndarray, t: np.ndarray, toward: np.ndarray, path: list[np.ndarray],
                   goal: np.ndarray) -> dict:
    """H1 under the agent's own subgoal critic (coghp-qd's V_d), the weights its subgoal head is trained with:
    per mode as for the value, V_d and the distance d (steps) along the path, and the gate."""
    alpha, clip, _ = awr_settings(agent.cfg)

    def ask(f, x: np.ndarray) -> np.ndarray:
        goals = np.tile(goal.astype(np.float32), (len(x), 1))
        with torch.no_grad():
            return f(torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(goals)).numpy()

    adv = ask(agent.subgoal_critic, t) - ask(agent.subgoal_critic, s) if len(s) else np.zeros(0)
    modes = mode_stats(adv, toward, alpha, clip)
    pts = states_at(goal, path)
    return {"modes": modes, "gate": critic_gate(modes),
            "value_along_path": [(p.round(2).tolist(), float(v)) for p, v in zip(path, ask(agent.subgoal_critic, pts))],
            "distance_along_path": [(p.round(2).tolist(), float(v)) for p, v in zip(path, ask(agent.distance, pts))]}


def reference_ranking(maze, s: np.ndarray, t: np.ndarray, toward: np.ndarray, path: list[np.ndarray],
                      goal_xy: np.ndarray, speed: float, discount: float, alpha: float, clip: float) -> dict:
    """H1 under a reference value: -(1 - discount^n) / (1 - discount) for n = oracle path length / speed steps,
    the value of following the BFS path at the dataset's mean speed (units per step): the ranking a
    Bellman-consistent value gives at a dead end, and an upper bound on an expectile value's level."""
    geo = MazeGeodesic(maze)

    def v_ref(xy: np.ndarray) -> np.ndarray:
        return reference_value(geo.distance(xy, goal_xy), speed, discount)

    adv = v_ref(t) - v_ref(s) if len(s) else np.zeros(0)
    return {"speed": speed, "modes": mode_stats(adv, toward, alpha, clip),
            "value_along_path": [(p.round(2).tolist(), float(v)) for p, v in zip(path, v_ref(np.asarray(path)))]}


def mean_speed(data: dict[str, np.ndarray]) -> float:
    """The dataset's mean distance moved per step (x, y), within trajectories."""
    xy = data["observations"][:, :2]
    inside = ~data["terminals"][:-1].astype(bool)
    return float(np.linalg.norm(xy[1:] - xy[:-1], axis=1)[inside].mean())


def cos(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-9))


def act_once(agent, ob: np.ndarray, goal: np.ndarray) -> dict:
    """The agent's output (actions, and subgoals where it decodes them) for one observation and goal."""
    with torch.no_grad():
        return agent.act(torch.as_tensor(ob[None], dtype=torch.float32),
                         torch.as_tensor(goal[None], dtype=torch.float32))


def trace_task(env, agent, task: int, seed: int, every: int = 50) -> dict:
    """One episode of the task from its own start: the agent's x, y and where its nearest decoded subgoal is
    (None for an agent that decodes none) every `every` steps, and the outcome."""
    ob, info = reset_env(env, seed, dict(task_id=task))
    goal, done, step, points, subgoals = info["goal"], False, 0, [], []
    while not done:
        out = act_once(agent, ob, goal)
        if step % every == 0:
            points.append(ob[:2].round(1).tolist())
            near = out["subgoals"][0, -1, :2].double().numpy().round(1).tolist() if "subgoals" in out else None
            subgoals.append(near)
        ob, _, terminated, truncated, info = env.step(out["actions"][0].numpy())
        done, step = terminated or truncated, step + 1
    points.append(ob[:2].round(1).tolist())
    return {"seed": seed, "every": every, "xy": points, "subgoal_xy": subgoals, "steps": step,
            "success": bool(info["success"])}


def success_from(env, act, start_ij, goal_ij, episodes: int, seed: int) -> float:
    wins = 0
    for e in range(episodes):
        ob, info = reset_env(env, seed + e, dict(task_info=dict(task_name="diagnostic", init_ij=start_ij,
                                                                 goal_ij=goal_ij)))
        goal, done = info["goal"], False
        while not done:
            a = act(ob, goal)
            ob, _, terminated, truncated, info = env.step(a)
            done = terminated or truncated
        wins += bool(info["success"])
    return wins / episodes


def diagnose(run: str, dataset_dir: str, task: int, point: np.ndarray, radius: float, episodes: int,
             seed: int = 0, trace: int = 0) -> dict:
    payload = load_checkpoint(run)
    agent = build_agent(payload, with_optimizers=False)
    cfg, env_name = agent.cfg, payload["env_name"]
    env = make_env(env_name)
    maze = env.unwrapped
    _, data, _ = load_dataset(env_name, dataset_dir)
    info_task = maze.task_infos[task - 1]
    start_xy = np.asarray(maze.ij_to_xy(info_task["init_ij"]), float)
    goal_xy = np.asarray(maze.ij_to_xy(info_task["goal_ij"]), float)
    template = np.asarray(reset_env(env, seed, dict(task_id=task))[1]["goal"], np.float32)
    goal = states_at(template, goal_xy)[0]
    out: dict = {"run": str(run), "env": env_name, "step": int(payload["step"]), "task": task,
                 "point": point.tolist(), "radius": radius}

    # H1: the two modes of the relabelled targets at the point, and their advantages for the goal.
    s, t, toward = split_pairs(data, maze, point, goal_xy, radius, cfg.subgoal_steps)
    path = bfs_path(maze, start_xy, goal_xy)
    out.update(value_ranking(agent, s, t, toward, path, goal))
    alpha, clip, latent_dim = awr_settings(cfg)
    out["H1_reference"] = reference_ranking(maze, s, t, toward, path, goal_xy, mean_speed(data), cfg.discount,
                                            alpha, clip)
    if hasattr(agent, "subgoal_critic"):
        out["H1_critic"] = critic_ranking(agent, s, t, toward, path, goal)

    # H2: the goal as the subgoal head sees it (e_g), and the mode z_1 points to for each goal.
    here = states_at(template, point)
    def e_g(cell):  # noqa: E306
        return phi(agent, here, states_at(template, maze.ij_to_xy(cell)))[0]
    e_task = phi(agent, here, goal[None])[0]
    out["H2_cos_task_goal_vs"] = {f"{c}": cos(e_task, e_g(c)) for c in DEAD_END + WEST_COLUMN + CONTROLS}
    lat_t = phi(agent, s, t) if len(s) else np.zeros((0, latent_dim))
    m_toward = lat_t[toward].mean(0) if toward.any() else None
    m_away = lat_t[~toward].mean(0) if (~toward).any() else None

    def z1(goal_xy_: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            res = agent.act(torch.as_tensor(here), torch.as_tensor(states_at(template, goal_xy_)))
        return res["latents"][0, -1].numpy()

    def blend(z: np.ndarray) -> list[float] | None:
        if m_toward is None or m_away is None:
            return None
        coef, *_ = np.linalg.lstsq(np.stack([m_toward, m_away], 1), z, rcond=None)
        return [round(float(c), 3) for c in coef]

    out["H2_z1_blend_per_goal"] = {f"{c}": blend(z1(np.asarray(maze.ij_to_xy(c), float)))
                                   for c in WEST_COLUMN + CONTROLS}
    # H3: phi's geometry at the point.
    if m_toward is not None and m_away is not None:
        spread = float(np.mean([lat_t[toward].std(0).mean(), lat_t[~toward].std(0).mean()]))
        out["H3_mode_distance"] = float(np.linalg.norm(m_toward - m_away))
        out["H3_within_mode_std"] = spread
    out["H3_task_z1_blend"] = blend(z1(goal_xy))
    with torch.no_grad():
        out["action_norm_at_point"] = float(agent.act(torch.as_tensor(here), torch.as_tensor(
            goal[None]))["actions"].norm())

    def act(ob, goal):
        return act_once(agent, ob, goal)["actions"][0].numpy()

    out["traces"] = [trace_task(env, agent, task, seed + e) for e in range(trace)]
    if episodes:
        out["success_from_task_start"] = {f"{c}": success_from(env, act, info_task["init_ij"], c, episodes, seed)
                                          for c in WEST_COLUMN + CONTROLS}
    env.close()
    return out


def report(d: dict) -> str:
    lines = [f"{d['run']} ({d['env']}, step {d['step']}), task {d['task']}, pairs within {d['radius']} of {d['point']}"]
    lines.append("H1  mode     pairs  mean A^h  mean weight  clipped  weight share")
    for name, m in d["H1_modes"].items():
        if m["pairs"]:
            lines.append(f"    {name:7s} {m['pairs']:6d}  {m['mean_adv']:8.3f}  {m['mean_weight']:11.2f}  "
                         f"{m['clipped'] * 100:6.1f} %  {m['weight_share'] * 100:6.1f} %")
        else:
            lines.append(f"    {name:7s}      0")
    lines.append("    V(., g) along the BFS path: " + ", ".join(f"{p} {v:.1f}" for p, v in d["H1_value_along_path"]))
    ref = d["H1_reference"]
    lines.append(f"    reference (BFS path at the data's {ref['speed']:.3f} units/step): " + ", ".join(
        f"{name} A^h {m['mean_adv']:.3f}, share {m['weight_share'] * 100:.1f} %" for name, m in ref["modes"].items()
        if m["pairs"]) + "; V: " + ", ".join(f"{v:.1f}" for _, v in ref["value_along_path"]))
    if "H1_critic" in d:
        crit, gate = d["H1_critic"], d["H1_critic"]["gate"]
        lines.append("    subgoal critic (learned distance): " + ", ".join(
            f"{name} A^h {m['mean_adv']:.3f}, share {m['weight_share'] * 100:.1f} %"
            for name, m in crit["modes"].items() if m["pairs"])
            + "; d: " + ", ".join(f"{v:.0f}" for _, v in crit["distance_along_path"]))
        lines.append(f"    gate: dead end below the corridor {'yes' if gate['dead_end_below_corridor'] else 'no'}, "
                     f"corridor share {gate['corridor_share'] * 100:.1f} % (needs {gate['min_share'] * 100:.0f} %) "
                     f"-> {'PASS' if gate['passes'] else 'FAIL'}")
    lines.append("H2  cos(e_g task goal, e_g cell): "
                 + ", ".join(f"{c} {v:.2f}" for c, v in d["H2_cos_task_goal_vs"].items()))
    lines.append("    z_1 = a toward + b away, per goal: "
                 + ", ".join(f"{c} {v}" for c, v in d["H2_z1_blend_per_goal"].items()))
    if "H3_mode_distance" in d:
        lines.append(f"H3  mode distance {d['H3_mode_distance']:.2f}, within-mode std {d['H3_within_mode_std']:.2f}; "
                     f"task z_1 blend {d['H3_task_z1_blend']}; "
                     f"action norm at the point {d['action_norm_at_point']:.3f}")
    for tr in d.get("traces", []):
        lines.append(f"    task {d['task']} episode (seed {tr['seed']}), "
                     f"x y [nearest subgoal] every {tr['every']} steps: "
                     + " ".join(f"({x}, {y})" + (f" [{s[0]}, {s[1]}]" if s else "")
                                for (x, y), s in zip(tr["xy"], tr["subgoal_xy"] + [None]))
                     + f" -> {'success' if tr['success'] else 'failure'} after {tr['steps']} steps")
    if "success_from_task_start" in d:
        lines.append("    success from the task's start: " + ", ".join(
            f"{c} {v * 100:.0f} %" for c, v in d["success_from_task_start"].items()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="run directory or checkpoint.pt (a CoGHP, coghp-qd or HIQL run on a point or ant maze)")
    p.add_argument("--dataset-dir", default="data", help="where the run's dataset is")
    p.add_argument("--task", type=int, default=4, help="evaluation task whose start and goal are examined")
    p.add_argument("--point", type=float, nargs=2, default=(19.4, 18.0), help="the branch point x y")
    p.add_argument("--radius", type=float, default=1.0, help="dataset states within this distance are the pairs")
    p.add_argument("--episodes", type=int, default=0, help="episodes per goal from the task's start (0: none)")
    p.add_argument("--trace", type=int, nargs="?", const=1, default=0, metavar="N",
                   help="also follow N episodes of the task (seeds 0..N-1, temperature 0; N = 1 without a number)")
    p.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    args = p.parse_args(argv)
    d = diagnose(args.run, args.dataset_dir, args.task, np.asarray(args.point, float), args.radius, args.episodes,
                 trace=args.trace)
    print(report(d))
    if args.json:
        Path(args.json).write_text(json.dumps(d, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
