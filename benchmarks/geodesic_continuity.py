"""Does the oracle critic's jump at maze corners matter? MazeGeodesic against a continuous geodesic field.

`coghp_core.maze_geodesic.MazeGeodesic` (the `coghp-oracle` agent's critic, the branch diagnostic's reference)
measures a path as: straight to the centre of the next cell the environment's BFS oracle picks, then one cell
width per cell left. "The next cell" changes when a point crosses a cell boundary, so the distance jumps there,
most where the path turns (issue 32: about 38.5 -> 36.47 at x = 18 on (15, 20) -> (20, 20) -> (20, 12) in
pointmaze-medium). This script builds a continuous distance to compare against, `GeodesicField`: shortest paths
from the goal cell's centre over a lattice of `per_cell` steps per cell side (8: 0.5 units in pointmaze),
8-connected, by Dijkstra, read at any point by bilinear interpolation of the surrounding lattice nodes, one
table per goal cell (as MazeGeodesic tabulates one per goal cell). Its error: lattice path lengths are exact
along the axes and the diagonals and overestimate a straight stretch in between by up to sqrt(4 - 2 sqrt 2) - 1
= 8.2 % (at 22.5 degrees from an axis), and bend only at nodes; they may run along a wall's face (the
agent's own radius is ignored, as MazeGeodesic ignores it). Nodes lie on the closed free space (a node on a
wall face is free), a diagonal step needs both orthogonal neighbours free (so it never cuts a wall's corner),
and a node where two walls meet only at a corner is blocked (no passing a zero-width pinch: pointmaze-medium
has one at (14, 18), beside task 4's dead end; the BFS oracle, 4-connected, never passes it either).

It measures, on pointmaze-medium-navigate-v0 with the `coghp-oracle` run's config (preset paper):
  a. continuity: both distances sampled every --step units along the issue's path, the same turn cut past the
     wall corner, and task 4's BFS path, and the largest jump between consecutive samples; the cell distance's
     largest jump across every boundary between free cells, by kind;
  b. CoGHP's own subgoal-training pairs (the run's sampler, --batches batches of --batch-size): A^h =
     V_ref(s_i, g) - V_ref(s, g) under each distance (V_ref = reference_value at the agent's oracle_speed and
     discount), their Pearson correlation, the share of pairs whose sign of A^h differs, mean |Delta A^h|, and
     the change of the clipped AWR weights w = min(exp(alpha A^h), clip); for all pairs and for subsets by the
     boundaries where the cell distance jumps (corner: between a cell and the next cell on its BFS path, where
     that path turns; ridge: between two cells neither of whose BFS steps leads into the other), whose straight
     s -> s_i crosses one, or with s or s_i within --near units of one. A^h = gamma^(d(s) / speed)
     (gamma^(-p / speed) - 1) / (1 - gamma), a level of s times a function of the progress p = d(s) - d(s_i),
     so the weights' change is also split into progress only (the field's progress at the cell distance's
     level) and level only;
  c. the branch test for task 4 at branch_diagnostic's stall point and at the task's start (its radius and its
     split into the pairs toward the goal and away from it, k = the config's subgoal steps): each mode's mean A^h
     and share of the weight, under each distance.

    nice -n 15 env OMP_NUM_THREADS=1 .venv/bin/python benchmarks/geodesic_continuity.py \\
        --dataset-dir /root/coghp/data --out benchmarks/results/geodesic-continuity/report.md
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.ndimage import distance_transform_edt
from scipy.sparse.csgraph import dijkstra

sys.path.insert(0, str(Path(__file__).resolve().parent))
from branch_diagnostic import awr_settings, bfs_path, mode_stats, split_pairs  # noqa: E402

from coghp_core.machine import cpu_summary  # noqa: E402
from coghp_core.maze_geodesic import MazeGeodesic, reference_value  # noqa: E402

ISSUE_PATH = [(15.0, 20.0), (20.0, 20.0), (20.0, 12.0)]  # issue 32's example, pointmaze-medium
CUT_PATH = [(15.0, 20.0), (18.1, 18.1), (20.0, 12.0)]  # the same turn, past the wall corner (18, 18) as data go
STALL_POINT, STALL_RADIUS = (19.4, 18.0), 1.0  # branch_diagnostic's defaults: task 4's stall point
TASK4_START = (16.1, 20.4)  # value_horizon's: task 4's start, in the dead-end cell


class GeodesicField(MazeGeodesic):
    """Continuous shortest-path lengths (maze units) from points to goal cell centres, x y first.

    Shares MazeGeodesic's cell geometry and per-goal-cell lazy tables; needs only `maze.maze_map` (1 = wall) and
    `maze.ij_to_xy` (cell centres; i along y, j along x, as in OGBench's mazes). Lattice node (a, b) sits at
    (x0 + b h, y0 + a h), x0 y0 the outer corner of cell (0, 0), h = cell width / per_cell; the goal cell's centre
    is a node, so per_cell is even."""

    def __init__(self, maze, per_cell: int = 8):
        if per_cell < 2 or per_cell % 2:
            raise ValueError(f"per_cell must be even and >= 2 (the goal cell's centre is a node), got {per_cell}")
        super().__init__(maze)
        self.walls = np.asarray(maze.maze_map) != 0
        self.n, self.h = per_cell, self.unit / per_cell
        self.corner = self.origin - self.unit / 2  # x0, y0
        self.free = self._free_nodes()
        self.shape = self.free.shape  # (rows n + 1, cols n + 1)
        self.graph = self._graph()
        # For a point whose lattice square has no free corner (inside a wall): the nearest free node.
        self.nearest = distance_transform_edt(~self.free, return_distances=False, return_indices=True)
        self.table = np.full((self.rows, self.cols) + self.shape, np.inf)

    def _free_nodes(self) -> np.ndarray:
        """A node is free if it touches a free lattice square, unless it touches exactly two that meet only there."""
        squares = np.pad(np.kron(~self.walls, np.ones((self.n, self.n), bool)).astype(bool), 1)
        tl, tr, bl, br = squares[:-1, :-1], squares[:-1, 1:], squares[1:, :-1], squares[1:, 1:]
        count = tl.astype(int) + tr + bl + br
        pinch = (count == 2) & ((tl & br) | (tr & bl))
        return (count > 0) & ~pinch

    def _graph(self) -> sparse.csr_matrix:
        """8-connected lattice over the free nodes; a diagonal step needs both orthogonal neighbours free."""
        na, nb = self.free.shape
        index = np.arange(na * nb).reshape(na, nb)
        rows, cols, weights = [], [], []
        for da, db in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a0, a1 = slice(0, na - da), slice(da, na)
            b0, b1 = (slice(0, nb - db), slice(db, nb)) if db >= 0 else (slice(1, nb), slice(0, nb - 1))
            ok = self.free[a0, b0] & self.free[a1, b1]
            if da and db:  # the two orthogonal neighbours: (a + da, b) and (a, b + db)
                ok &= self.free[a1, b0] & self.free[a0, b1]
            rows.append(index[a0, b0][ok])
            cols.append(index[a1, b1][ok])
            weights.append(np.full(ok.sum(), self.h * np.hypot(da, db)))
        size = na * nb
        return sparse.csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                                 shape=(size, size))

    def _tabulate(self, gi: int, gj: int) -> None:
        a, b = gi * self.n + self.n // 2, gj * self.n + self.n // 2
        if not self.free[a, b]:  # a goal cell that is a wall: from the free node nearest its centre
            a, b = self.nearest[0][a, b], self.nearest[1][a, b]
        source = a * self.shape[1] + b
        self.table[gi, gj] = dijkstra(self.graph, directed=False, indices=source).reshape(self.shape)
        self.tabulated[gi, gj] = True

    def distance(self, xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        """Path length from each point (N, >= 2) to the centre of its goal's cell ((N, >= 2), or one goal)."""
        xy = np.asarray(xy, float)[:, :2]
        gi, gj = self.goal_cells(np.broadcast_to(np.asarray(goal_xy, float)[..., :2], xy.shape))
        na, nb = self.shape
        u = (xy - self.corner) / self.h  # lattice coordinates (x -> b, y -> a)
        b0 = np.clip(np.floor(u[:, 0]).astype(int), 0, nb - 2)
        a0 = np.clip(np.floor(u[:, 1]).astype(int), 0, na - 2)
        fx, fy = np.clip(u[:, 0] - b0, 0, 1), np.clip(u[:, 1] - a0, 0, 1)
        num, den = np.zeros(len(xy)), np.zeros(len(xy))
        for da, db, w in ((0, 0, (1 - fy) * (1 - fx)), (0, 1, (1 - fy) * fx), (1, 0, fy * (1 - fx)), (1, 1, fy * fx)):
            a, b = a0 + da, b0 + db
            w = np.where(self.free[a, b], w, 0.0)  # bilinear over the free corners only, renormalised
            num += w * np.where(w > 0, self.table[gi, gj, a, b], 0.0)
            den += w
        out = num / np.where(den > 1e-12, den, 1.0)
        inside = den <= 1e-12  # no free corner: the nearest free node's value
        if inside.any():
            a = np.clip(np.rint(u[inside, 1]).astype(int), 0, na - 1)
            b = np.clip(np.rint(u[inside, 0]).astype(int), 0, nb - 1)
            ia, ib = self.nearest[0][a, b], self.nearest[1][a, b]
            out[inside] = self.table[gi[inside], gj[inside], ia, ib]
        return out


# ---- a. continuity ---------------------------------------------------------------------------------------

def densify(waypoints, step: float) -> np.ndarray:
    """Points every `step` units along the polyline through the waypoints (both ends included)."""
    pts = [np.asarray(waypoints[0], float)[None]]
    for p, q in zip(waypoints[:-1], waypoints[1:]):
        p, q = np.asarray(p, float), np.asarray(q, float)
        m = max(int(np.ceil(np.linalg.norm(q - p) / step)), 1)
        pts.append(p + np.linspace(0, 1, m + 1)[1:, None] * (q - p))
    return np.concatenate(pts)


def largest_jump(pts: np.ndarray, d: np.ndarray) -> dict:
    """The largest |d change| between consecutive samples, where it is, and the distances there."""
    jumps = np.abs(np.diff(d))
    k = int(np.argmax(jumps))
    return {"jump": float(jumps[k]), "from": pts[k].round(2).tolist(), "to": pts[k + 1].round(2).tolist(),
            "d_before": float(d[k]), "d_after": float(d[k + 1])}


def continuity(name: str, waypoints, goal_xy: np.ndarray, cell: MazeGeodesic, field: GeodesicField,
               step: float) -> dict:
    pts = densify(waypoints, step)
    dc, df = cell.distance(pts, goal_xy), field.distance(pts, goal_xy)
    return {"path": name, "samples": len(pts), "step": step, "length": float(np.linalg.norm(np.diff(pts, axis=0),
                                                                                          axis=1).sum()),
            "cell": largest_jump(pts, dc), "field": largest_jump(pts, df),
            "start": [float(dc[0]), float(df[0])], "end": [float(dc[-1]), float(df[-1])]}


# ---- b. training batches ---------------------------------------------------------------------------------

def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) distances from N points to M segments a -> b."""
    ab = b - a
    t = np.clip(((p[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None], 0, 1)
    return np.linalg.norm(p[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1)


KINDS = ("corner", "ridge", "straight", "into the goal cell")


def boundaries(cell: MazeGeodesic, maze, gi: int, gj: int, samples: int = 41) -> dict[str, tuple]:
    """The boundaries between adjacent free cells A, B, by kind, for goal cell (gi, gj): (ends a, ends b, jump),
    (M, 2), (M, 2) and (M,), jump = the cell distance's largest jump across the boundary (its one-sided values
    from A's and B's tables at `samples` points along it). Kinds: corner, one cell's BFS step leads into the other
    and the path turns there; straight, it goes straight on; into the goal cell; ridge, neither cell's step leads
    into the other (two routes meet)."""
    goal = np.asarray(maze.ij_to_xy((gi, gj)), float)
    cell.distance(goal[None], goal)  # tabulates the goal cell
    nxt_xy, left = cell.next_xy[gi, gj], cell.cells_left[gi, gj]
    nxt = np.stack(cell.cells(nxt_xy), -1)  # (rows, cols, 2): the next cell of each cell
    walls = np.asarray(maze.maze_map) != 0
    found: dict[str, list] = {k: [] for k in KINDS}
    for i, j in np.argwhere(~walls):
        for bi, bj in ((i + 1, j), (i, j + 1)):
            if bi >= walls.shape[0] or bj >= walls.shape[1] or walls[bi, bj]:
                continue
            ca, cb = np.asarray(maze.ij_to_xy((i, j)), float), np.asarray(maze.ij_to_xy((bi, bj)), float)
            along = np.array([1.0, 0.0]) if bj == j else np.array([0.0, 1.0])  # the boundary's direction (x, y)
            q = (ca + cb) / 2 + np.linspace(-0.5, 0.5, samples)[:, None] * cell.unit * along
            d_a = np.linalg.norm(q - nxt_xy[i, j], axis=1) + cell.unit * left[i, j]
            d_b = np.linalg.norm(q - nxt_xy[bi, bj], axis=1) + cell.unit * left[bi, bj]
            kind = "ridge"
            for (xi, xj), (yi, yj) in (((i, j), (bi, bj)), ((bi, bj), (i, j))):
                if tuple(nxt[xi, xj]) == (yi, yj):  # x steps into y
                    zi, zj = nxt[yi, yj]
                    kind = ("into the goal cell" if (yi, yj) == (gi, gj) else
                            "straight" if (zi - yi, zj - yj) == (yi - xi, yj - xj) else "corner")
            found[kind].append((q[0], q[-1], np.abs(d_a - d_b).max()))
    return {k: (np.asarray([f[0] for f in v]).reshape(-1, 2), np.asarray([f[1] for f in v]).reshape(-1, 2),
                np.asarray([f[2] for f in v])) for k, v in found.items()}


def boundary_table(cell: MazeGeodesic, maze) -> dict:
    """`boundaries` for every free goal cell."""
    return {(int(i), int(j)): boundaries(cell, maze, int(i), int(j))
            for i, j in np.argwhere(np.asarray(maze.maze_map) == 0)}


def jump_summary(table: dict) -> dict:
    """Per kind, over all goal cells: boundaries, the largest jump, the mean of each boundary's largest jump."""
    out = {}
    for kind in KINDS:
        jumps = np.concatenate([t[kind][2] for t in table.values()])
        out[kind] = {"boundaries": int(jumps.size), "max": float(jumps.max()) if jumps.size else 0.0,
                     "mean": float(jumps.mean()) if jumps.size else 0.0}
    return out


def by_goal_cell(cell: MazeGeodesic, maze, table: dict, goal_xy: np.ndarray, kinds: tuple[str, ...],
                 test) -> np.ndarray:
    """test(rows, ends a, ends b) -> bool per row, for the boundaries of `kinds` of each row's goal cell."""
    gi, gj = cell.cells(goal_xy)
    out = np.zeros(len(goal_xy), bool)
    for g in set(zip(gi.tolist(), gj.tolist())):
        if g not in table:
            table[g] = boundaries(cell, maze, *g)
        rows = (gi == g[0]) & (gj == g[1])
        a = np.concatenate([table[g][k][0] for k in kinds])
        b = np.concatenate([table[g][k][1] for k in kinds])
        if len(a):
            out[rows] = test(rows, a, b)
    return out


def near(cell: MazeGeodesic, maze, table: dict, xy: np.ndarray, goal_xy: np.ndarray, kinds: tuple[str, ...],
         radius: float) -> np.ndarray:
    """Whether each point lies within `radius` of a boundary of `kinds` for its goal's cell."""
    return by_goal_cell(cell, maze, table, goal_xy, kinds,
                        lambda rows, a, b: segment_distance(xy[rows, :2], a, b).min(1) <= radius)


def crosses(cell: MazeGeodesic, maze, table: dict, s: np.ndarray, t: np.ndarray, goal_xy: np.ndarray,
            kinds: tuple[str, ...]) -> np.ndarray:
    """Whether the straight segment s -> t crosses a boundary of `kinds` for its goal's cell (so that the cell
    distance's jump there enters the progress d(s) - d(t), if the trajectory crosses it as well)."""
    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    def test(rows: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        p, r = s[rows, None, :2], (t[rows, :2] - s[rows, :2])[:, None]
        e, qp = (b - a)[None], a[None] - p
        den = cross(r, e)
        safe = np.where(den == 0, 1.0, den)
        along_st, along_edge = cross(qp, e) / safe, cross(qp, r) / safe
        return ((den != 0) & (along_st >= 0) & (along_st <= 1) & (along_edge >= 0) & (along_edge <= 1)).any(1)

    return by_goal_cell(cell, maze, table, goal_xy, kinds, test)


def pair_distances(batch: dict, distance) -> tuple[np.ndarray, ...]:
    """(s, s_i, g, d(s, g), d(s_i, g)) row by row over the (B, H) pairs (s and g repeated H times)."""
    goals, targets = batch["actor_goals"], batch["subgoal_targets"]
    h = targets.shape[1]
    s, g, t = np.repeat(batch["observations"], h, 0), np.repeat(goals, h, 0), targets.reshape(len(goals) * h, -1)
    return s, t, g, distance(s, g), distance(t, g)


def advantage(d_s: np.ndarray, d_t: np.ndarray, speed: float, discount: float,
              level_of: np.ndarray | None = None) -> np.ndarray:
    """A^h = V_ref(d_t) - V_ref(d_s) = gamma^(d_s / speed) (gamma^((d_t - d_s) / speed) - 1) / (1 - gamma): a level
    of s times a function of the progress d_s - d_t. `level_of`: take the level from these distances of s instead
    (another geodesic's), so that the progress alone changes."""
    if level_of is None:
        return reference_value(d_t, speed, discount) - reference_value(d_s, speed, discount)
    return discount ** (level_of / speed) * (discount ** ((d_t - d_s) / speed) - 1) / (1 - discount)


def weights(adv: np.ndarray, alpha: float, clip: float) -> np.ndarray:
    return np.minimum(np.exp(alpha * adv), clip)


def weight_change(a_from: np.ndarray, a_to: np.ndarray, alpha: float, clip: float) -> tuple[float, float]:
    """(relative L1 change sum |w_to - w_from| / sum w_from, total variation between the normalised weights)."""
    w0, w1 = weights(a_from, alpha, clip), weights(a_to, alpha, clip)
    return float(np.abs(w1 - w0).sum() / w0.sum()), float(0.5 * np.abs(w1 / w1.sum() - w0 / w0.sum()).sum())


def compare(a_cell: np.ndarray, a_field: np.ndarray, a_hybrid: np.ndarray, p_cell: np.ndarray, p_field: np.ndarray,
            alpha: float, clip: float) -> dict:
    """How A^h, the progress p = d(s) - d(s_i) and the clipped AWR weights move from the cell distance to the field,
    and the weights' change split into progress only (cell -> hybrid) and level only (hybrid -> field)."""
    def r(x, y):
        return float(np.corrcoef(x, y)[0, 1]) if x.size > 1 else float("nan")

    rel, tv = weight_change(a_cell, a_field, alpha, clip)
    flip, w_c = np.sign(a_cell) != np.sign(a_field), weights(a_cell, alpha, clip)
    rel_p, tv_p = weight_change(a_cell, a_hybrid, alpha, clip)
    rel_l, tv_l = weight_change(a_hybrid, a_field, alpha, clip)
    return {"pairs": int(a_cell.size), "pearson": r(a_cell, a_field),
            "sign_differs": float(flip.mean()),
            "flipped_abs_adv_cell": float(np.abs(a_cell[flip]).mean()) if flip.any() else float("nan"),
            "flipped_weight_share": float(w_c[flip].sum() / w_c.sum()),
            "mean_abs_adv_cell": float(np.abs(a_cell).mean()), "mean_abs_delta": float(np.abs(a_field - a_cell).mean()),
            "weight_rel_l1": rel, "weight_tv": tv,
            "clipped_cell": float((w_c >= clip).mean()),
            "clipped_field": float((weights(a_field, alpha, clip) >= clip).mean()),
            "progress_pearson": r(p_cell, p_field), "progress_mean_abs_delta": float(np.abs(p_field - p_cell).mean()),
            "progress_only_rel_l1": rel_p, "progress_only_tv": tv_p, "level_only_rel_l1": rel_l, "level_only_tv": tv_l}


SUBSETS = (("all", "all"), ("crosses_corner", "s -> s_i crosses a corner boundary"),
           ("crosses_ridge", "s -> s_i crosses a ridge"), ("crosses_neither", "s -> s_i crosses neither"),
           ("near_corner", "s or s_i near a corner boundary"), ("far", "s and s_i far from corners and ridges"))


def batch_study(cfg, data: dict, maze, cell: MazeGeodesic, field: GeodesicField, table: dict, batches: int,
                batch_size: int, seed: int, radius: float) -> dict:
    """A^h under both distances on `batches` of the run's own subgoal-training pairs, for all of them and for the
    SUBSETS (`table`: boundary_table; near: within `radius`)."""
    from coghp_core.train import sampler_for

    alpha, clip, _ = awr_settings(cfg)
    v, gamma = cfg.oracle_speed, cfg.discount
    sampler, rng = sampler_for(cfg, data), np.random.default_rng(seed)
    cols: dict[str, list[np.ndarray]] = {}
    per_batch = []
    for _ in range(batches):
        s, t, g, dc_s, dc_t = pair_distances(sampler.sample(batch_size, rng), cell.distance)
        df_s, df_t = field.distance(s, g), field.distance(t, g)
        a_c, a_f = advantage(dc_s, dc_t, v, gamma), advantage(df_s, df_t, v, gamma)
        corner, ridge = (crosses(cell, maze, table, s, t, g, (kind,)) for kind in ("corner", "ridge"))
        both = ("corner", "ridge")
        for key, x in (("a_c", a_c), ("a_f", a_f), ("a_h", advantage(df_s, df_t, v, gamma, level_of=dc_s)),
                       ("p_c", dc_s - dc_t), ("p_f", df_s - df_t), ("d_c", dc_s), ("d_f", df_s),
                       ("crosses_corner", corner), ("crosses_ridge", ridge), ("crosses_neither", ~(corner | ridge)),
                       ("near_corner", near(cell, maze, table, s, g, ("corner",), radius)
                        | near(cell, maze, table, t, g, ("corner",), radius)),
                       ("far", ~(near(cell, maze, table, s, g, both, radius) | near(cell, maze, table, t, g, both,
                                                                                     radius)))):
            cols.setdefault(key, []).append(x)
        per_batch.append(weight_change(a_c, a_f, alpha, clip)[0])
    c = {k: np.concatenate(x) for k, x in cols.items()}
    c["all"] = np.ones(len(c["a_c"]), bool)
    dw = np.abs(weights(c["a_f"], alpha, clip) - weights(c["a_c"], alpha, clip))

    def subset(mask: np.ndarray) -> dict:
        out = compare(c["a_c"][mask], c["a_f"][mask], c["a_h"][mask], c["p_c"][mask], c["p_f"][mask], alpha, clip)
        out["share_of_weight_change"] = float(dw[mask].sum() / dw.sum())
        return out

    d_c, d_f = c["d_c"], c["d_f"]
    return {"batches": batches, "batch_size": batch_size, "seed": seed, "near": radius,
            "subgoals": int(cfg.num_subgoals), "k": int(cfg.subgoal_steps),
            "subsets": {key: subset(c[key]) for key, _ in SUBSETS},
            "per_batch_rel_l1": [min(per_batch), float(np.mean(per_batch)), max(per_batch)],
            "distance_s": {"mean_cell": float(d_c.mean()), "mean_field": float(d_f.mean()),
                           "mean_abs_diff": float(np.abs(d_f - d_c).mean()),
                           "field_over_cell": float(np.median(d_f[d_c > 0] / d_c[d_c > 0]))}}


# ---- c. the branch test ----------------------------------------------------------------------------------

def branch_study(cfg, data: dict, maze, cell: MazeGeodesic, field: GeodesicField, goal_xy: np.ndarray,
                 point: np.ndarray, radius: float) -> dict:
    """branch_diagnostic's H1 under the reference value, for the cell distance, the field, and the field's progress
    at the cell distance's level."""
    alpha, clip, _ = awr_settings(cfg)
    v, gamma = cfg.oracle_speed, cfg.discount
    s, t, toward = split_pairs(data, maze, point, goal_xy, radius, cfg.subgoal_steps)
    dc_s, dc_t, df_s, df_t = (geo.distance(x, goal_xy) for geo in (cell, field) for x in (s, t))
    advs = {"cell": advantage(dc_s, dc_t, v, gamma), "field": advantage(df_s, df_t, v, gamma),
            "hybrid": advantage(df_s, df_t, v, gamma, level_of=dc_s)}
    return {"point": point.tolist(), "radius": radius, "k": int(cfg.subgoal_steps),
            **{name: mode_stats(a, toward, alpha, clip) for name, a in advs.items()}}


# ---- the report ------------------------------------------------------------------------------------------

def command_line(argv: list[str]) -> str:
    """This run's command as a shell line, with the niceness and OMP_NUM_THREADS it runs under."""
    nice, threads = os.nice(0), os.environ.get("OMP_NUM_THREADS")
    prefix = (f"nice -n {nice} " if nice else "") + (f"env OMP_NUM_THREADS={threads} " if threads else "")
    return prefix + " ".join([".venv/bin/python", "benchmarks/geodesic_continuity.py"] + [shlex.quote(a) for a in argv])


def subset_rows(b: dict, cells) -> list[str]:
    """One table row per SUBSETS entry of part b: its label, then `cells(metrics)` (the row's other columns)."""
    return [f"| {label} | {cells(b['subsets'][key])} |" for key, label in SUBSETS]


def report(d: dict) -> str:
    b, c = d["batches"], d["branch"]
    lines = ["# Geodesic continuity: MazeGeodesic (cell oracle) against a continuous geodesic field", "",
             f"{d['env']}, config of `coghp-oracle` preset `paper` (H = {b['subgoals']}, k = {b['k']}, "
             f"oracle_speed {d['speed']}, discount {d['discount']}, AWR alpha {d['alpha']}, clip {d['clip']}); "
             f"field: {d['per_cell']} lattice steps per cell side ({d['h']} units), 8-connected. "
             f"Machine: {d['cpu']}; {d['seconds']:.0f} s wall time.", "",
             "Command:", "", "    " + d["command"], "",
             "## a. Continuity along paths (distance to the goal cell's centre, samples every "
             f"{d['continuity'][0]['step']} units)", "",
             "| Path (goal) | samples | distance at start: cell / field | largest jump, cell (where: from -> to) "
             "| largest jump, field (where) |", "| --- | --- | --- | --- | --- |"]
    for r in d["continuity"]:
        jc, jf = r["cell"], r["field"]
        lines.append(f"| {r['path']} | {r['samples']} | {r['start'][0]:.2f} / {r['start'][1]:.2f} | "
                     f"{jc['jump']:.3f} ({jc['from']} -> {jc['to']}: {jc['d_before']:.2f} -> {jc['d_after']:.2f}) | "
                     f"{jf['jump']:.3f} ({jf['from']} -> {jf['to']}) |")
    lines += ["", "Where the cell distance jumps: every boundary between two free cells, for every free goal cell, by "
              "kind (corner: one cell's BFS step leads into the other and the path turns there; straight: it goes "
              "straight on; ridge: neither cell's step leads into the other, two routes meet), the largest jump "
              "across it (its two one-sided values, 41 points along it). The field has none.", "",
              "| Boundary kind | boundaries (over all goal cells) | largest jump | mean of each one's largest jump |",
              "| --- | --- | --- | --- |"]
    for kind, m in d["jumps"].items():
        lines.append(f"| {kind} | {m['boundaries']} | {m['max']:.3f} | {m['mean']:.3f} |")
    lines += ["", f"## b. CoGHP's subgoal-training pairs ({b['batches']} batches of {b['batch_size']} from the "
              f"run's sampler, numpy seed {b['seed']})", "",
              "A^h = V_ref(s_i, g) - V_ref(s, g) under the cell distance and under the field; w = min(exp(alpha A^h), "
              "clip). Rel. L1 = sum |w_field - w_cell| / sum w_cell (the change of the subgoal loss's weights); "
              "TV = total variation between the two normalised weight distributions (the change of their shape). "
              "Subsets by the boundaries (kinds as in a.) of the pair's goal cell: crosses, the straight segment s -> "
              f"s_i crosses one (the trajectory between them need not be straight); near, within {b['near']} units. "
              "Share of the change: the subset's part of sum |w_field - w_cell| over all pairs.", "",
              "| Pairs | n | Pearson r of A^h | sign of A^h differs | mean abs A^h (cell) | mean abs Delta A^h "
              "| rel. L1 of w | TV of w | share of the change | clipped (cell / field) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    lines += subset_rows(b, lambda m: (f"{m['pairs']} | {m['pearson']:.4f} | {m['sign_differs'] * 100:.2f} % | "
                                       f"{m['mean_abs_adv_cell']:.3f} | {m['mean_abs_delta']:.3f} | "
                                       f"{m['weight_rel_l1'] * 100:.2f} % | {m['weight_tv'] * 100:.2f} % | "
                                       f"{m['share_of_weight_change'] * 100:.1f} % | "
                                       f"{m['clipped_cell'] * 100:.2f} % / {m['clipped_field'] * 100:.2f} %"))
    lo, mean, hi = b["per_batch_rel_l1"]
    ds = b["distance_s"]
    lines += ["", f"Rel. L1 of w per batch: {lo * 100:.2f} % to {hi * 100:.2f} % (mean {mean * 100:.2f} %). "
              f"Distance from s to the goal's cell centre: mean {ds['mean_cell']:.2f} (cell) and "
              f"{ds['mean_field']:.2f} (field), mean |difference| {ds['mean_abs_diff']:.2f}, median field / cell "
              f"{ds['field_over_cell']:.3f}.", "",
              "The two distances differ in two ways: where the cell distance jumps, and in level (it counts a whole "
              "cell width per cell and never cuts a corner). A^h = gamma^(d(s) / speed) (gamma^(-p / speed) - 1) / "
              "(1 - gamma) is a level of s times a function of the progress p = d(s) - d(s_i), so the weights' change "
              "splits exactly into: progress only (the field's progress at the cell distance's level, against the "
              "cell distance) and level only (the field against that hybrid). The sign of A^h is the sign of p.", "",
              "| Pairs | Pearson r of p | mean abs Delta p (units) | rel. L1 of w: progress only / level only "
              "| TV of w: progress only / level only "
              "| where the sign differs: mean abs A^h (cell), share of w (cell) |",
              "| --- | --- | --- | --- | --- | --- |"]
    lines += subset_rows(b, lambda m: (f"{m['progress_pearson']:.4f} | {m['progress_mean_abs_delta']:.3f} | "
                                       f"{m['progress_only_rel_l1'] * 100:.2f} % / "
                                       f"{m['level_only_rel_l1'] * 100:.2f} % | "
                                       f"{m['progress_only_tv'] * 100:.2f} % / {m['level_only_tv'] * 100:.2f} % | "
                                       f"{m['flipped_abs_adv_cell']:.3f}, {m['flipped_weight_share'] * 100:.2f} %"))
    lines += ["", f"## c. Branch test, task {d['task']} (branch_diagnostic's split_pairs and mode_stats, pairs within "
              f"{c[0]['radius']} of the point, k = {c[0]['k']}; toward: the corridor, away: the dead end)", "",
              "| Point | geodesic | mode | pairs | mean A^h | mean weight | clipped | weight share |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for br, where in zip(c, ("the stall point", "the start")):
        for name, label in (("cell", "cell (MazeGeodesic)"), ("field", "field"),
                            ("hybrid", "field's progress, cell's level")):
            for mode, m in br[name].items():
                lines.append(f"| {where} {br['point']} | {label} | {mode} | {m['pairs']} | {m['mean_adv']:.3f} | "
                             f"{m['mean_weight']:.2f} | {m['clipped'] * 100:.1f} % | {m['weight_share'] * 100:.2f} % |")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> dict:
    import torch

    from coghp_core.data.dataset import load as load_dataset
    from coghp_core.envs import make_env
    from coghp_core.train import TrainSpec, make_config

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    cfg = make_config(TrainSpec(env_name=args.env, agent="coghp-oracle", preset="paper", precision="fp32"))
    env = make_env(args.env)
    maze = env.unwrapped
    _, data, _ = load_dataset(args.env, args.dataset_dir)
    cell, field = MazeGeodesic(maze), GeodesicField(maze, args.per_cell)
    table = boundary_table(cell, maze)
    info = maze.task_infos[args.task - 1]
    start_xy, goal_xy = (np.asarray(maze.ij_to_xy(info[k]), float) for k in ("init_ij", "goal_ij"))
    goal_txt = f"{goal_xy.round(1).tolist()}"
    alpha, clip, _ = awr_settings(cfg)
    out = {"env": args.env, "task": args.task, "per_cell": args.per_cell, "h": field.h, "speed": cfg.oracle_speed,
           "discount": cfg.discount, "alpha": alpha, "clip": clip, "cpu": cpu_summary(), "command": args.command,
           "continuity": [
               continuity(f"issue 32's (15, 20) -> (20, 20) -> (20, 12) (task {args.task}'s {goal_txt})", ISSUE_PATH,
                          goal_xy, cell, field, args.step),
               continuity(f"the same corner, cut: (15, 20) -> (18.1, 18.1) -> (20, 12) ({goal_txt})", CUT_PATH,
                          goal_xy, cell, field, args.step),
               continuity(f"task {args.task}'s BFS path, start to goal ({goal_txt})", bfs_path(maze, start_xy, goal_xy),
                          goal_xy, cell, field, args.step)],
           "jumps": jump_summary(table),
           "batches": batch_study(cfg, data, maze, cell, field, table, args.batches, args.batch_size, args.seed,
                                  args.near),
           "branch": [branch_study(cfg, data, maze, cell, field, goal_xy, np.asarray(point, float), STALL_RADIUS)
                      for point in (STALL_POINT, TASK4_START)]}
    env.close()
    out["seconds"] = time.perf_counter() - t0
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="pointmaze-medium-navigate-v0", help="a point maze")
    p.add_argument("--dataset-dir", default="data", help="where the maze's dataset is")
    p.add_argument("--task", type=int, default=4, help="evaluation task whose goal and BFS path are examined")
    p.add_argument("--per-cell", type=int, default=8, help="lattice steps per cell side (even)")
    p.add_argument("--step", type=float, default=0.02, help="sample spacing along the paths (units)")
    p.add_argument("--batches", type=int, default=20, help="training batches to compare A^h on")
    p.add_argument("--batch-size", type=int, default=1024, help="pairs per batch")
    p.add_argument("--seed", type=int, default=0, help="numpy seed of the batches")
    p.add_argument("--near", type=float, default=1.0, help="'near a corner': within this distance (units)")
    p.add_argument("--out", default=None, help="also write the markdown report to this file")
    args = p.parse_args(argv)
    args.command = command_line(sys.argv[1:] if argv is None else argv)
    text = report(run(args))
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
