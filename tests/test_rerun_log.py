"""The Rerun recorder: write a recording of real sim steps, read it back with Rerun's own readers."""
from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from coghp_ros.rerun_log import RunRecorder, chain_points, subgoal_colors
from sim_bridge.sim import Simulation

RERUN = str(Path(sys.executable).with_name("rerun"))
CHUNK_LINE = re.compile(r"^Chunk\(\S+\) with (\d+) rows .* - (\S+) - data columns: \[(.*)\]$")


def rerun_cli(*args: str) -> str:
    """The `rerun` binary, with its usage analytics switched off first (it is on by default)."""
    subprocess.run([RERUN, "analytics", "disable"], check=True, capture_output=True)
    out = subprocess.run([RERUN, *args], check=True, capture_output=True, text=True)
    return out.stdout


def rrd_rows(path: Path) -> Counter:
    """Rows per (entity, archetype) of the recording's data store, as `rerun rrd print` reports them."""
    rows: Counter = Counter()
    for line in rerun_cli("rrd", "print", str(path)).splitlines():
        m = CHUNK_LINE.match(line)
        if m:
            archetypes = {c.split(":")[0] for c in m.group(3).split()}
            for a in archetypes:
                rows[(m.group(2), a)] += int(m.group(1))
    return rows


def rrd_column(path: Path, entity: str, column: str, blueprint: bool = False) -> list:
    """Every value of one component column of `entity`, in step order (the SDK's own RRD reader)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    values = []
    for chunk in reader.stream(store=reader.blueprints()[0] if blueprint else None):
        if chunk.entity_path.startswith(entity):
            batch = chunk.to_record_batch()
            if column in batch.schema.names:
                steps = batch.column("step").to_pylist() if "step" in batch.schema.names else [-1] * len(batch)
                values += list(zip(steps, batch.column(column).to_pylist()))
    return [v for _, v in sorted(values, key=lambda sv: sv[0])]


def test_subgoal_colors_nearest_blue_farthest_red():
    np.testing.assert_array_equal(subgoal_colors(1), [[40, 110, 255]])
    c3 = subgoal_colors(3)
    assert c3[0, 2] > 200 and c3[1, 1] > 150 and c3[2, 0] > 200  # blue, green, red


def test_chain_points_per_env_family():
    np.testing.assert_allclose(chain_points("pointmaze-medium-navigate-v0", [[3.0, 4.0]]), [[3.0, 4.0, 0.0]])
    cube = np.zeros(28)
    cube[19:22] = [1.0, -2.0, 0.2]  # observation stores (pos - (0.425, 0, 0)) * 10
    np.testing.assert_allclose(chain_points("cube-single-play-v0", cube), [[0.525, -0.2, 0.02]])


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, dict]:
    """Two short pointmaze episodes with a chain of 2 subgoals every 3rd step; the first one succeeds."""
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    sim = Simulation("pointmaze-medium-navigate-v0", seed=0)
    rec = RunRecorder(path, env_name=sim.env_name, scene=sim.scene(), path_every=10)
    facts = dict(steps=0, chains=0, actions=[], chain_strips=[], successes=0, walls=len(sim.scene().centers))
    for episode, (task, length) in enumerate([(1, 25), (2, 12)]):
        obs, goal = sim.reset(task)
        rec.start_episode(episode, task, goal)
        for t in range(length):
            if t % 3 == 0:
                chain = np.stack([goal * 0.5 + obs * 0.5, obs + 1.0])  # rows far → near
                rec.log_subgoals(chain, obs, step=facts["steps"])
                facts["chains"] += 1
                facts["chain_strips"].append([[*obs[:2], 0.0], [*(obs[:2] + 1.0), 0.0],
                                              [*(goal[:2] * 0.5 + obs[:2] * 0.5), 0.0], [*goal[:2], 0.0]])
            if episode == 0 and t == length - 1:
                sim.env.unwrapped.set_xy(goal[:2])  # finish the first episode on the goal
            r = sim.step(np.full(2, 0.3))
            facts["steps"] += 1
            facts["actions"].append(r.action.tolist())
            rec.log_step(facts["steps"], sim.agent_pose()[0], r.action, r.observation)
            obs = r.observation
            if r.done:
                break
        assert r.success == (episode == 0)
        facts["successes"] += r.success
        rec.end_episode(r.success, r.step)
    rec.close()
    return path, facts


def test_rrd_verifies_and_has_a_default_blueprint(recording):
    path, _ = recording
    from rerun.chunk import RrdReader

    rerun_cli("rrd", "verify", str(path))
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    views = rrd_column(path, "/view/", "ViewBlueprint:class_identifier", blueprint=True)
    assert sorted(v[0] for v in views) == ["3D", "TextLog", "TimeSeries"]
    assert rrd_column(path, "/time_panel", "TimePanelBlueprint:timeline", blueprint=True) == [["step"]]


def test_entities_and_counts(recording):
    path, facts = recording
    rows = rrd_rows(path)
    steps = facts["steps"]
    assert steps == 25 + 12
    assert rows[("/world/scene", "Boxes3D")] == 1
    assert rows[("/world/agent", "Points3D")] == steps
    assert rows[("/action", "Scalars")] == steps
    assert rows[("/world/goal", "Points3D")] == 2
    assert rows[("/world/subgoals", "Points3D")] == facts["chains"] == 9 + 4
    assert rows[("/world/chain", "LineStrips3D")] == facts["chains"]
    # Path: every 10th step of an episode, plus once at its end.
    assert rows[("/world/path", "LineStrips3D")] == (2 + 1) + (1 + 1)
    assert rows[("/world/success", "Points3D")] == facts["successes"] == 1
    assert rows[("/events", "TextLog")] == 4  # start + end of each episode


def test_recorded_values(recording):
    path, facts = recording
    (centers,) = rrd_column(path, "/world/scene", "Boxes3D:centers")
    assert len(centers) == facts["walls"]
    actions = rrd_column(path, "/action", "Scalars:scalars")
    np.testing.assert_allclose(actions, facts["actions"])
    strips = rrd_column(path, "/world/chain", "LineStrips3D:strips")
    np.testing.assert_allclose(np.array(strips).reshape(len(strips), 4, 3), facts["chain_strips"], atol=1e-5)
    labels = rrd_column(path, "/world/subgoals", "Points3D:labels")
    assert labels[0] == ["z_1", "z_2"]
    colors = rrd_column(path, "/world/subgoals", "Points3D:colors")[0]
    np.testing.assert_array_equal([[c >> 24 & 255, c >> 16 & 255, c >> 8 & 255] for c in colors],
                                  subgoal_colors(2)[:, :3])
    texts = [t for (t,) in rrd_column(path, "/events", "TextLog:text")]
    assert texts == ["episode 0 start (task 1)", "episode 0 success after 25 steps",
                     "episode 1 start (task 2)", "episode 1 failure after 12 steps"]
