"""The Rerun recorder: write a recording of real sim steps, read it back with Rerun's own readers."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coghp_ros.rerun_log import RunRecorder, chain_points, subgoal_colors
from recordings import rerun_cli, rrd_print_rows
from sim_bridge.sim import Simulation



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


def unpack_rgba(packed: int) -> list[int]:
    return [packed >> 24 & 255, packed >> 16 & 255, packed >> 8 & 255, packed & 255]


def recorded_colors(path: Path) -> dict[str, set[tuple[int, ...]]]:
    """Every colour each entity of the recording is drawn in."""
    from rerun.chunk import RrdReader

    out: dict[str, set] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith(":colors"):
                for row in batch.column(name).to_pylist():
                    out.setdefault(chunk.entity_path, set()).update(tuple(unpack_rgba(c)) for c in row or [])
    return out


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
    rec = RunRecorder(path, env_name=sim.env_name, scene=sim.scene(), path_every=10, action_names=sim.action_names())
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
    assert sorted(v[0] for v in views) == ["3D", "BarChart", "TextLog", "TimeSeries"]  # no camera: no 2D view
    assert rrd_column(path, "/time_panel", "TimePanelBlueprint:timeline", blueprint=True) == [["step"]]


def test_entities_and_counts(recording):
    path, facts = recording
    rows = rrd_print_rows(path)
    steps = facts["steps"]
    assert steps == 25 + 12
    assert rows[("/world/scene", "Boxes3D")] == 1
    assert rows[("/world/agent", "Points3D")] == steps
    assert rows[("/action", "Scalars")] == rows[("/action_now", "BarChart")] == steps
    assert rows[("/action", "SeriesLines")] == 1 and ("/camera", "EncodedImage") not in rows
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
    np.testing.assert_allclose([v[0]["buffer"] for v in rrd_column(path, "/action_now", "BarChart:values")],
                               facts["actions"])
    assert rrd_column(path, "/action", "SeriesLines:names") == [["ballx", "bally"]]
    strips = rrd_column(path, "/world/chain", "LineStrips3D:strips")
    np.testing.assert_allclose(np.array(strips).reshape(len(strips), 4, 3), facts["chain_strips"], atol=1e-5)
    labels = rrd_column(path, "/world/subgoals", "Points3D:labels")
    assert labels[0] == ["z_1", "z_2"]
    colors = rrd_column(path, "/world/subgoals", "Points3D:colors")[0]
    np.testing.assert_array_equal([unpack_rgba(c)[:3] for c in colors],
                                  subgoal_colors(2)[:, :3])
    texts = [t for (t,) in rrd_column(path, "/events", "TextLog:text")]
    assert texts == ["episode 0 start (task 1)", "episode 0 success after 25 steps",
                     "episode 1 start (task 2)", "episode 1 failure after 12 steps"]


def test_every_entity_is_readable_on_the_dark_background(recording, cube_recording, ant_recording):
    from coghp_core.palette import DARK_BACKGROUND, contrast_ratio

    for path in (recording[0], cube_recording[0], ant_recording[0]):
        (background,) = rrd_column(path, "/view/", "Background:color", blueprint=True)
        assert unpack_rgba(background[0])[:3] == DARK_BACKGROUND
        colors = recorded_colors(path)
        assert "/world/agent" in colors and "/world/goal" in colors
        for entity, used in colors.items():
            if entity != "/world/table":  # a surface under the scene, not a mark on the background
                for c in used:
                    assert contrast_ratio(c[:3], DARK_BACKGROUND) >= 3.0, (entity, c)


@pytest.fixture(scope="module")
def cube_recording(tmp_path_factory) -> tuple[Path, dict]:
    """Four cube steps with a camera frame every second step and a 2-subgoal chain at the first."""
    path = tmp_path_factory.mktemp("rrd") / "cube.rrd"
    sim = Simulation("cube-single-play-v0", seed=0, camera=(48, 32))
    rec = RunRecorder(path, env_name=sim.env_name, scene=sim.scene(), action_names=sim.action_names(), camera=True)
    obs, goal = sim.reset(1, seed=3)
    rec.start_episode(1, 1, goal)
    rec.log_image(sim.render())
    chain = np.stack([goal, goal * 0.5 + obs * 0.5])  # far, near
    rec.log_subgoals(chain, obs, step=0)
    states = []
    for t in range(4):
        r = sim.step([0.5, -0.5, -0.3, 0.2, 1.0])
        rec.log_step(t + 1, sim.agent_pose()[0], r.action, r.observation)
        states.append(r.observation)
        if (t + 1) % 2 == 0:
            rec.log_image(sim.render())
    rec.end_episode(False, 4)
    rec.close()
    return path, dict(sim=sim, obs=obs, goal=goal, chain=chain, states=np.array(states))


def test_cube_recording_draws_the_arm_the_cube_and_both_chains(cube_recording):
    from coghp_ros.world import cube_positions, gripper_positions

    path, f = cube_recording
    rows = rrd_print_rows(path)
    assert rows[("/camera", "EncodedImage")] == 3 and rows[("/world/table", "Boxes3D")] == 1
    assert rows[("/world/object", "Boxes3D")] == rows[("/world/agent", "Points3D")] == 4
    views = rrd_column(path, "/view/", "ViewBlueprint:class_identifier", blueprint=True)
    assert sorted(v[0] for v in views) == ["2D", "3D", "BarChart", "TextLog", "TimeSeries"]
    assert rrd_column(path, "/action", "SeriesLines:names") == [["dx", "dy", "dz", "dyaw", "gripper"]]
    # The table: the floor inside the four walls, under the cubes' resting height.
    (table,) = rrd_column(path, "/world/table", "Boxes3D:centers")
    (half,) = rrd_column(path, "/world/table", "Boxes3D:half_sizes")
    np.testing.assert_allclose(table, [[0.425, 0.0, -0.005]], atol=1e-6)
    assert half[0][0] == pytest.approx(0.208) and half[0][1] == pytest.approx(0.383)
    # Gripper and cube where the env itself says they are (its own info dict, not the observation).
    info = f["sim"].env.unwrapped.compute_ob_info()
    grippers = rrd_column(path, "/world/agent", "Points3D:positions")
    np.testing.assert_allclose(grippers[-1], [info["proprio/effector_pos"]], atol=1e-5)
    cubes = rrd_column(path, "/world/object", "Boxes3D:centers")
    np.testing.assert_allclose(cubes[-1], [info["privileged/block_0_pos"]], atol=1e-5)
    (quat,) = rrd_column(path, "/world/object", "Boxes3D:quaternions")[-1]
    w, x, y, z = info["privileged/block_0_quat"]
    np.testing.assert_allclose(np.abs(np.dot(quat, [x, y, z, w])), 1.0, atol=1e-5)  # same rotation, xyzw order
    # The goal cube's pose: the task's goal position.
    (goal_center,) = rrd_column(path, "/world/goal", "Boxes3D:centers")
    target = f["sim"].env.unwrapped.task_infos[0]["goal_xyzs"][0]
    np.testing.assert_allclose(goal_center[0], target, atol=0.01)
    # Subgoals: cube positions (nearest first), their grippers, a cube chain and a gripper chain.
    near_first = f["chain"][::-1]
    (z,) = rrd_column(path, "/world/subgoals", "Points3D:positions")
    np.testing.assert_allclose(z, cube_positions(near_first)[:, 0], atol=1e-6)
    (g,) = rrd_column(path, "/world/subgoal_grippers", "Points3D:positions")
    np.testing.assert_allclose(g, gripper_positions(near_first), atol=1e-6)
    (strips,) = rrd_column(path, "/world/chain", "LineStrips3D:strips")
    np.testing.assert_allclose(strips[0], [cube_positions(f["obs"])[0, 0], *z, cube_positions(f["goal"])[0, 0]],
                               atol=1e-6)
    np.testing.assert_allclose(strips[1], [gripper_positions(f["obs"])[0], *g], atol=1e-6)


@pytest.fixture(scope="module")
def ant_recording(tmp_path_factory) -> tuple[Path, dict]:
    import mujoco

    path = tmp_path_factory.mktemp("rrd") / "ant.rrd"
    sim = Simulation("antmaze-medium-navigate-v0", seed=0)
    rec = RunRecorder(path, env_name=sim.env_name, scene=sim.scene(), action_names=sim.action_names())
    _, goal = sim.reset(1, seed=0)
    rec.start_episode(1, 1, goal)
    rng = np.random.default_rng(0)
    headings = []
    for t in range(15):
        r = sim.step(rng.uniform(-1, 1, 8))
        rec.log_step(t + 1, sim.agent_pose()[0], r.action, r.observation)
        # Where the torso's own x axis points, by MuJoCo's rotation of the current qpos quaternion.
        quat = sim.env.unwrapped.data.qpos[3:7].copy()
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, quat / np.linalg.norm(quat))
        x_axis = mat.reshape(3, 3)[:, 0]
        headings.append(x_axis[:2] / np.linalg.norm(x_axis[:2]))
    rec.end_episode(False, 15)
    rec.close()
    return path, dict(headings=np.array(headings), torso=np.array(sim.agent_pose()[0]))


def test_ant_is_an_arrow_along_its_heading_with_named_joint_channels(ant_recording):
    from coghp_ros.rerun_log import ANT_ARROW_LENGTH

    path, f = ant_recording
    rows = rrd_print_rows(path)
    assert rows[("/world/agent", "Arrows3D")] == 15 and ("/world/agent", "Points3D") not in rows
    vectors = np.array([v[0] for v in rrd_column(path, "/world/agent", "Arrows3D:vectors")])
    np.testing.assert_allclose(vectors[:, :2] / ANT_ARROW_LENGTH, f["headings"], atol=1e-4)
    assert np.all(vectors[:, 2] == 0) and len(np.unique(vectors.round(3), axis=0)) > 1  # it turned
    origins = rrd_column(path, "/world/agent", "Arrows3D:origins")
    np.testing.assert_allclose(origins[-1][0], f["torso"], atol=1e-6)
    (names,) = rrd_column(path, "/action", "SeriesLines:names")
    assert names == ["hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3"]
    (colors,) = rrd_column(path, "/action", "SeriesLines:colors")
    assert len(set(colors)) == 8  # eight channels, eight colours
    (y_range,) = rrd_column(path, "/view/", "ScalarAxis:range", blueprint=True)
    assert y_range == [[-1.05, 1.05]]  # a fixed scale: the plot does not rescale at every step


def test_policy_node_recording_of_the_arm_draws_the_gripper_not_the_cube(cube_recording, tmp_path):
    """policy_node's recorder has only observations: the gripper and the cube come out of the state."""
    from coghp_ros.node_rerun import make_recorder

    _, f = cube_recording
    rec = make_recorder("save", str(tmp_path / "node.rrd"), "cube-single-play-v0")
    for state in f["states"]:
        rec.log(state, f["goal"], np.zeros(5, dtype=np.float32), f["chain"])
    rec.close()
    from coghp_ros.world import cube_positions, gripper_positions

    agents = rrd_column(tmp_path / "node.rrd", "/world/agent", "Points3D:positions")
    np.testing.assert_allclose([a[0] for a in agents], gripper_positions(f["states"]), atol=1e-6)
    cubes = rrd_column(tmp_path / "node.rrd", "/world/object", "Boxes3D:centers")
    np.testing.assert_allclose([c[0] for c in cubes], cube_positions(f["states"])[:, 0], atol=1e-6)


def _index(path: Path, entity: str, index: str) -> list[tuple[int, int, int]]:
    """(episode, step, `index`) of every row of `entity`, in step order."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity:
            b = chunk.to_record_batch()
            rows += zip(b.column("episode").to_pylist(), b.column("step").to_pylist(), b.column(index).to_pylist())
    return sorted(rows, key=lambda r: r[1])


def test_each_episode_has_its_own_step_timeline_beside_the_global_one(recording):
    path, facts = recording
    assert "index_name: episode_step" in rerun_cli("rrd", "print", "-vvv", str(path))  # a timeline the viewer lists
    agent = _index(path, "/world/agent", "episode_step")
    assert [s for _, s, _ in agent] == list(range(1, facts["steps"] + 1))  # `step` runs on across episodes
    assert [(e, es) for e, _, es in agent] == [(0, t) for t in range(1, 26)] + [(1, t) for t in range(1, 13)]
    starts = [(e, es) for e, _, es in _index(path, "/world/goal", "episode_step")]
    assert starts == [(0, 0), (1, 0)]  # each episode's goal at its own step 0


# policy_node's recorder against failing sinks, each in its own process: what is measured includes the
# exit, which Rerun's own at-exit flush can hold for ever. RECORDER_WAIT only bounds a hang (a failure).
RECORDER_SCRIPT = """
import json, resource, sys, time
import numpy as np
from coghp_ros import node_rerun
mode, path, url, fsize, stall = sys.argv[1:]
node_rerun.STALL_TIMEOUT = float(stall)
if int(fsize):  # a disk that fills up: writes past fsize bytes fail (EFBIG; Python ignores SIGXFSZ)
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(fsize), int(fsize)))
rec = node_rerun.make_recorder(mode, path, "pointmaze-medium-navigate-v0", url=url)
end = time.monotonic() + 600  # only a cap: the failure shows within seconds (minutes on a starved CPU)
for i in range(100_000):
    if rec.error is not None or time.monotonic() > end:
        break
    rec.log(np.full(4, i, np.float32), np.ones(4, np.float32), np.zeros(2, np.float32), np.zeros((2, 4), np.float32))
    time.sleep(0.01)
running = rec.error
rec.close()
print(json.dumps({"running": running, "closed": rec.error}))
"""
RECORDER_WAIT = 900.0


def _run_recorder(mode: str, path: str, url: str = "", fsize: int = 0, stall: float = 1.0) -> dict:
    import json
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", RECORDER_SCRIPT, mode, path, url or "rerun+http://127.0.0.1:1/proxy",
                        str(fsize), str(stall)], capture_output=True, text=True,
                       timeout=RECORDER_WAIT)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.splitlines()[-1])


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_connect_without_a_viewer_says_so_and_closes_cleanly(tmp_path):
    port = _free_port()  # closed again: nothing listens there
    out = _run_recorder("connect", str(tmp_path / "unused.rrd"), url=f"rerun+http://127.0.0.1:{port}/proxy")
    want = (f"rerun_mode connect: no Rerun viewer at 127.0.0.1:{port} (Connection refused): start one with `rerun`, "
            "or use rerun_mode:=save")
    assert out == {"running": want, "closed": want}


def test_a_viewer_that_never_answers_neither_hangs_close_nor_the_exit(tmp_path):
    """A loopback listener that accepts TCP and never speaks gRPC: Rerun's flush times out, and dropping
    that stream (at exit too) or disconnecting it waits for ever."""
    import socket

    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)
        url = f"rerun+http://127.0.0.1:{silent.getsockname()[1]}/proxy"
        out = _run_recorder("connect", str(tmp_path / "unused.rrd"), url=url, stall=30.0)
    assert out["closed"] is not None and out["closed"].startswith("rerun_mode connect: ")


STUCK, DEAD_WRITER = " has not returned for over 1 s; ", "writing {path} failed (RuntimeError: "


@pytest.mark.parametrize("fsize, stall, failures", [
    # rerun's save() or a log call hangs for good; on a loaded machine the periodic flush may see the dead
    # writer first: either is the same failure, reported
    (1000, 1.0, (STUCK, DEAD_WRITER)),
    (30000, 30.0, (DEAD_WRITER,)),  # a periodic flush finds the dead file writer
], ids=["full-at-open", "fills-while-running"])
def test_a_full_disk_is_reported_while_running_and_close_returns(tmp_path, fsize, stall, failures):
    path = tmp_path / "node.rrd"
    out = _run_recorder("save", str(path), fsize=fsize, stall=stall)
    assert out["running"] is not None and out["closed"] == out["running"]  # seen before close(), for /diagnostics
    assert out["running"].startswith("rerun_mode save: ")
    assert any(f.format(path=path) in out["running"] for f in failures), out["running"]
    assert f"KiB free in {tmp_path}: free space or give another rerun_path; logging stopped" in out["running"]


def test_an_impossible_rerun_path_fails_at_configure_in_one_line():
    from coghp_ros.node_rerun import RecorderError, make_recorder

    with pytest.raises(RecorderError) as err:
        make_recorder("save", "/proc/coghp-no-such/node.rrd", "pointmaze-medium-navigate-v0")
    assert str(err.value).startswith("rerun_path /proc/coghp-no-such/node.rrd: cannot create its folder (")
    assert str(err.value).endswith("give a writable rerun_path, or rerun_mode:=off")
