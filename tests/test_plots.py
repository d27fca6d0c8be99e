"""Plots a person would put in a report, and `coghp quickstart` drawing the method's subgoal chains."""
from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from coghp_core import palette, plots  # noqa: E402

ENV = "pointmaze-medium-navigate-v0"


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


@pytest.fixture
def fake_run(tmp_path: Path) -> Path:
    """metrics.csv shaped like a CoGHP run's: a decoder error spanning three decades, rising AWR losses."""
    steps = np.arange(100, 2100, 100)
    _write_csv(tmp_path / "metrics.csv", [
        {"step": s, "train_time": s / 10, "updates_per_s": 9.0, "value/loss": 1.0 - s / 4000, "value/v_mean": -s / 100,
         "value/v_min": -s / 50, "subgoal/loss": 5 + s / 30, "subgoal/adv": 0.1, "action/loss": 3 + s / 40,
         "action/adv": 0.1, "decoder/mse": 40.0 * 10 ** (-3 * s / 2000)} for s in steps])
    _write_csv(tmp_path / "eval.csv", [{"step": s, "overall": 0.6, "task1": 1.0, "task2": 1.0, "task3": 0.0,
                                        "task4": 0.0, "task5": 1.0} for s in (1000, 2000)])
    (tmp_path / "config.json").write_text(json.dumps({"spec": {"agent": "coghp", "env_name": ENV, "preset": "paper",
                                                               "seed": 3}}))
    return tmp_path


def _panels(fig) -> dict[str, object]:
    return {ax.get_title(): ax for ax in fig.axes if ax.get_title()}


def test_log_scale_only_where_a_positive_curve_spans_two_decades():
    assert plots.wants_log_scale(np.array([40.0, 4.0, 0.3]))
    assert not plots.wants_log_scale(np.array([1.0, 0.5, 0.02]))  # 50x: linear
    assert not plots.wants_log_scale(np.array([100.0, -1.0, 0.01]))  # not positive
    assert not plots.wants_log_scale(np.array([np.nan, 3.0]))


def test_curves_have_units_titles_log_scale_and_the_awr_note(fake_run):
    fig = plots.curves_figure(fake_run)
    panels = _panels(fig)
    assert "coghp on pointmaze-medium-navigate-v0, preset paper, seed 3" in fig._suptitle.get_text()
    decoder = panels["subgoal decoder reconstruction error (log scale)"]
    assert decoder.get_yscale() == "log" and panels["value loss (expectile regression)"].get_yscale() == "linear"
    for ax in panels.values():
        assert ax.get_xlabel() == "gradient step" and ax.get_ylabel()
    notes = {t: [x.get_text() for x in ax.texts] for t, ax in panels.items()}
    assert notes["subgoal (high-level) AWR loss"] == [plots.AWR_NOTE]
    assert notes["action (low-level) AWR loss"] == [plots.AWR_NOTE]
    assert notes["value loss (expectile regression)"] == [] and notes["mean value estimate V(s, g)"] == []
    assert "subgoal/adv" not in panels and "value/v_min" not in panels
    plt.close(fig)


def test_success_lines_differ_and_the_legend_is_off_the_data(fake_run):
    fig = plots.curves_figure(fake_run)
    ax = _panels(fig)["evaluation success per task"]
    assert ax.get_ylabel() == "success rate (%)"
    tasks = [ln for ln in ax.get_lines() if ln.get_label().startswith("task")]
    assert len(tasks) == 5
    styles = {(ln.get_color(), ln.get_marker(), ln.get_linestyle()) for ln in tasks}
    assert len(styles) == 5
    # Tasks 1, 2 and 5 all sit at 100 %: nudged apart, so each stays visible.
    at_top = sorted(float(ln.get_ydata()[0]) for ln in tasks if ln.get_ydata()[0] > 50)
    assert len(set(at_top)) == 3 and max(at_top) - min(at_top) < 10
    fig.canvas.draw()
    legend = ax.get_legend().get_window_extent()
    assert legend.x0 >= ax.get_window_extent().x1  # beside the axes, covering no curve
    plt.close(fig)


def test_expert_curves_always_show_speed_and_falls(tmp_path):
    _write_csv(tmp_path / "metrics.csv", [{"step": s, "train_return": s / 1000, "critic_loss": 30.0 / s,
                                           "alpha": 1.0 / s, "entropy": 1.0} for s in (1000, 2000, 400_000)])
    (tmp_path / "config.json").write_text(json.dumps({"robot": "ant"}))
    (tmp_path / "expert").mkdir()
    (tmp_path / "expert" / "expert.json").write_text(json.dumps({"eval_speed": 1.65, "eval_fall_rate": 0.1,
                                                                 "train_steps": 400_000}))
    fig = plots.expert_figure(tmp_path)
    panels = _panels(fig)
    speed = panels["evaluation speed along the commanded direction"]
    falls = panels["evaluation falls"]
    assert speed.get_ylabel() == "speed (m/s)" and falls.get_ylabel() == "episodes that fell (%)"
    assert speed.get_lines()[0].get_ydata().tolist() == [1.65]
    assert falls.get_lines()[0].get_ydata().tolist() == [10.0]  # a fraction drawn in %
    assert panels["critic loss (log scale)"].get_yscale() == "log"
    assert "ant" in fig._suptitle.get_text()
    plt.close(fig)


def test_rollout_colours_path_and_chains_by_time_with_a_colour_bar():
    maze = SimpleNamespace(unwrapped=SimpleNamespace(_maze_unit=4.0, maze_map=[[1, 1, 1], [1, 0, 1], [1, 1, 1]],
                                                     _offset_x=4.0, _offset_y=4.0))
    t = 30
    obs = np.stack([np.linspace(0, 6, t + 1), np.linspace(0, 12, t + 1)], 1)  # 4.5 m per 10 steps
    subgoals = np.zeros((t, 3, 2))
    subgoals[:, 0], subgoals[:, 1], subgoals[:, 2] = [3.0, 3.0], [2.0, 2.0], [1.0, 1.0]  # far -> near
    trace = {"observations": obs, "subgoals": subgoals, "actions": np.zeros((t, 2)), "goal": np.array([4.0, 4.0])}
    fig = plots.rollout_figure(maze, trace, every=10, title="x")
    ax, cbar_ax = fig.axes
    assert cbar_ax.get_ylabel() == "environment step"
    (path,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert path.get_array().tolist() == list(range(t))  # one colour per step
    chains = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(chains) == 3  # steps 0, 10, 20
    assert len({tuple(ln.get_color()) for ln in chains}) == 3  # each in its step's colour
    z = {ln.get_label(): ln.get_color() for ln in ax.get_lines() if ln.get_label().startswith("z_")}
    expected = [palette.rgb01(c) for c in palette.subgoal_colors(3)]
    assert list(z) == ["z_1 (nearest)", "z_2", "z_3 (farthest)"]
    assert [tuple(c) for c in z.values()] == expected
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    plt.close(fig)


def test_chains_are_thinned_where_the_agent_stands_still():
    xy = np.zeros((60, 2))
    xy[20:40, 0] = np.linspace(0, 10, 20)  # stands, walks 10 m, stands
    xy[40:] = [10.0, 0.0]
    assert plots.chain_steps(xy, every=5, min_move=2.0) == [0, 25, 30, 35, 40]
    assert plots.chain_steps(np.zeros((30, 2)), every=10, min_move=2.0) == [0]
    assert plots.chain_steps(xy, every=5, min_move=0.0) == list(range(0, 60, 5))


def test_a_standing_agent_gets_one_chain_in_its_rollout():
    maze = SimpleNamespace(unwrapped=SimpleNamespace(_maze_unit=4.0, maze_map=[[1, 1, 1], [1, 0, 1], [1, 1, 1]],
                                                     _offset_x=4.0, _offset_y=4.0))
    trace = {"observations": np.full((101, 2), 1.0), "subgoals": np.ones((100, 1, 2)), "actions": np.zeros((100, 2)),
             "goal": np.array([4.0, 4.0])}
    fig = plots.rollout_figure(maze, trace, every=10, title="x")
    assert len([ln for ln in fig.axes[0].get_lines() if ln.get_linestyle() == "--"]) == 1
    plt.close(fig)


def test_curves_show_the_eval_json_a_run_was_scored_with(fake_run):
    (fake_run / "eval.json").write_text(json.dumps({"step": 1500, "overall": 0.4, "tasks": {
        str(t): {"success": v} for t, v in zip(range(1, 6), (1.0, 0.0, 0.0, 1.0, 0.0))}}))
    ev = plots.eval_points(fake_run)
    assert ev["step"].tolist() == [1000, 1500, 2000] and ev["overall"].tolist() == [0.6, 0.4, 0.6]
    assert ev["task4"].tolist() == [0.0, 1.0, 0.0]
    (fake_run / "eval.csv").unlink()  # the quickstart's run: no --eval-every, one evaluation
    assert plots.eval_points(fake_run)["step"].tolist() == [1500]
    assert "evaluation success per task" in _panels(plots.curves_figure(fake_run))


def test_plot_of_an_arm_policy_says_why_it_draws_nothing(tmp_path, capsys):
    from coghp_core.cli import main

    out = tmp_path / "plots-cube"
    assert main(["plot", "cube-single-noisy", "--out", str(out), "--threads", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("coghp plot: error: no rollout plots for cube-single-noisy-v0: they are drawn in a maze")
    assert "coghp demo --policy" in err and not out.exists()


def test_quickstart_draws_subgoal_rollouts_into_plots_and_prints_next_commands(tiny_pointmaze, tmp_path, capsys):
    from coghp_core.cli import main

    out = tmp_path / "qs"
    (out / "data").mkdir(parents=True)
    for f in tiny_pointmaze.glob("*.npz"):  # a prepared dataset: quickstart skips generation
        shutil.copy(f, out / "data" / f.name)
    code = main(["quickstart", "--out", str(out), "--steps", "4", "--eval-episodes", "1", "--seed", "5",
                 "--threads", "1", "--every", "400"])
    assert code == 0
    made = sorted(p.name for p in (out / "run" / "plots").iterdir())
    assert made == ["curves.png", *[f"rollout_task{i}.png" for i in range(1, 6)]]
    spec = json.loads((out / "run" / "config.json").read_text())["spec"]
    assert spec["seed"] == 5 and spec["threads"] == 1
    # Its evaluation is on record, for the card and the curves.
    scored = json.loads((out / "run" / "eval.json").read_text())
    assert scored["step"] == 4 and scored["episodes_per_task"] == 1 and sorted(scored["tasks"]) == list("12345")
    card = (out / "policy" / "README.md").read_text()
    assert "Measured success at step 4 (eval.json, 1 episode(s) per task)" in card and "Not evaluated" not in card
    assert plots.eval_points(out / "run")["step"].tolist() == [4]
    text = capsys.readouterr().out
    assert f"coghp datagen --env {ENV}" in text and "coghp eval runs/medium --episodes 50 --threads 1" in text
    assert f"coghp train --env {ENV} --dataset-dir data --steps 25000 --eval-every 5000 --threads 1" in text
    assert "tensorboard --logdir runs" in text
    assert f"coghp demo --policy {out / 'policy'}" in text
