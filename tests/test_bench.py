"""`coghp bench`: a tiny suite runs end to end, writes the paper-style table, CSVs and curves, and a
rerun skips finished cells; interrupted cells resume; the Ray path runs where Ray can start."""
import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from coghp_core import bench
from coghp_core.cli import main as cli
from coghp_core.errors import ConfigError

ENV = "pointmaze-medium-navigate-v0"
TINY = '{actor_hidden_dims = [16], value_hidden_dims = [16], batch_size = 16}'


def suite_text(data, steps=4, extra="") -> str:
    return f"""
name = "tiny"
note = "TEST suite: 4 steps, tiny networks."
dataset_dir = "{data}"
envs = ["{ENV}"]
seeds = [0]
steps = {steps}
eval_episodes = 1
curve_every = 4
curve_episodes = 1
threads = 1
log_every = 2
ckpt_every = 2
{extra}
[[methods]]
label = "GCBC"
agent = "gcbc"
overrides = {{actor_hidden_dims = [16], batch_size = 16}}

[[methods]]
label = "HIQL"
agent = "hiql"
overrides = {{actor_hidden_dims = [16], value_hidden_dims = [16], decoder_hidden_dims = [8], batch_size = 16}}

[[methods]]
label = "HIQL-noise"
from = "HIQL"
eval_subgoal_noise = 0.5
"""


def test_tiny_suite_runs_writes_tables_and_skips_finished_cells(tiny_pointmaze, tmp_path, monkeypatch, capsys):
    suite_path = tmp_path / "tiny.toml"
    suite_path.write_text(suite_text(tiny_pointmaze))
    out = tmp_path / "out"
    assert cli(["bench", "--suite", str(suite_path), "--out", str(out), "--jobs", "2"]) == 0
    md = (out / "results.md").read_text()
    lines = md.splitlines()
    header = next(line for line in lines if line.startswith("| Dataset |"))
    assert header == "| Dataset | GCBC | HIQL | HIQL-noise |"
    row = next(line for line in lines if line.startswith(f"| {ENV} |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert len(cells) == 4 and all("±" in c for c in cells[1:])
    assert "paper's numbers" in md and "| 9 | 79 |" in md  # GCBC, HIQL on medium (8 seeds, 1 M steps)
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [r["method"] for r in rows] == ["GCBC", "HIQL", "HIQL-noise"]
    assert rows[2]["agent"] == "hiql" and rows[0]["n_seeds"] == "1"
    per_cell = list(csv.DictReader((out / "cells.csv").open()))
    assert {r["method"] for r in per_cell} == {"GCBC", "HIQL", "HIQL-noise"}
    assert all(r["step"] == "4" for r in per_cell)
    assert (out / f"curves_{ENV}.png").stat().st_size > 0
    run = out / "runs" / ENV / "HIQL" / "seed0"
    assert json.loads((run / "config.json").read_text())["config"]["batch_size"] == 16
    noisy = json.loads((run / "result-HIQL-noise.eval.json").read_text())
    assert noisy["subgoal_noise"] == 0.5
    assert json.loads((run / "result.json").read_text())["device"] == "cpu"  # where it trained
    assert {r["device"] for r in per_cell} == {"cpu"}

    # Rerun: every cell is finished, nothing is launched.
    def no_process(*a, **k):
        raise AssertionError(f"a finished cell was rerun: {a}")

    monkeypatch.setattr(bench.grid.STOP, "run", no_process)
    capsys.readouterr()
    assert cli(["bench", "--suite", str(suite_path), "--out", str(out)]) == 0
    assert "3 cells, 3 finished, 0 to run" in capsys.readouterr().out
    monkeypatch.undo()

    # A cell that lost its result resumes its training run instead of starting over.
    (run / "result.json").unlink()
    suite = bench.load_suite(suite_path)
    hiql = next(c for c in bench.cells(suite) if c.method.label == "HIQL")
    assert bench.finished(hiql, out) is None
    assert "--resume" in bench.cell_commands(hiql, out)[0]
    # A larger budget is not finished: the run resumes to the new steps instead of training afresh.
    suite_path.write_text(suite_text(tiny_pointmaze, steps=6))
    gcbc6 = next(c for c in bench.cells(bench.load_suite(suite_path)) if c.method.label == "GCBC")
    assert bench.finished(gcbc6, out) is None
    resume = bench.cell_commands(gcbc6, out)[0]
    assert "--resume" in resume and resume[resume.index("--steps") + 1] == "6"


def test_cells_train_on_the_given_device_resume_there_and_evaluate_on_the_cpu(tmp_path):
    from coghp_core.bench.suite import train_key

    (tmp_path / "s.toml").write_text(suite_text(tmp_path))
    cell = next(c for c in bench.cells(bench.load_suite(tmp_path / "s.toml")) if c.method.label == "HIQL")
    train_cmd, eval_cmd = bench.cell_commands(cell, tmp_path, "cuda")
    assert train_cmd[train_cmd.index("--device") + 1] == "cuda" and "--device" not in eval_cmd
    # Interrupted on the GPU, resumed by a CPU bench: the resumed training is told the CPU.
    run = cell.run_dir(tmp_path)
    run.mkdir(parents=True)
    (run / "checkpoint.pt").write_bytes(b"")
    (run / "train_key.txt").write_text(train_key(cell) + "\n")
    resume = bench.cell_commands(cell, tmp_path)[0]
    assert "--resume" in resume and resume[resume.index("--device") + 1] == "cpu"


def _cell_with_checkpoint(tmp_path, key_text: str | None, steps: int = 4):
    (tmp_path / "s.toml").write_text(suite_text(tmp_path / "data", steps=steps))
    cell = next(c for c in bench.cells(bench.load_suite(tmp_path / "s.toml")) if c.method.label == "GCBC")
    run = cell.run_dir(tmp_path / "out")
    run.mkdir(parents=True, exist_ok=True)
    (run / "checkpoint.pt").write_bytes(b"weights")
    (run / "config.json").write_text(json.dumps({"spec": {"steps": 4}}))
    (run / "train_key.txt").unlink(missing_ok=True)
    if key_text is not None:
        (run / "train_key.txt").write_text(key_text + "\n")
    return cell, run


def test_a_changed_budget_resumes_and_another_spec_refuses_never_deleting_a_run(tmp_path, monkeypatch):
    from coghp_core.bench.suite import train_key
    from coghp_core.errors import RunError

    out = tmp_path / "out"
    # A run keyed by the budget (as this project wrote keys before) still resumes once the suite's steps grow.
    cell4, run = _cell_with_checkpoint(tmp_path, None)
    cell6, _ = _cell_with_checkpoint(tmp_path, train_key(cell4, steps=4), steps=6)
    cmd = bench.cell_commands(cell6, out)[0]
    assert "--resume" in cmd and cmd[cmd.index("--steps") + 1] == "6"
    assert not bench.grid.resumable(cell6, run.parent / "elsewhere")

    # A checkpoint of another spec (other overrides, or no key at all) is refused and left where it is.
    monkeypatch.setattr(bench.grid.STOP, "run", lambda *a, **k: pytest.fail("a process started"))
    for key in ("0123456789abcdef", None):
        cell, run = _cell_with_checkpoint(tmp_path, key)
        with pytest.raises(RunError, match="holds a checkpoint of another training spec"):
            bench.grid._run_cell_locked(cell, out, run, "cpu")
        assert (run / "checkpoint.pt").read_bytes() == b"weights"


def test_a_signal_stops_the_bench_at_the_running_cells_checkpoint_and_leaves_no_process(tiny_pointmaze, tmp_path):
    """Ctrl-C as a terminal sends it, SIGINT to the bench's whole process group: the running cell's
    `coghp train` is told, checkpoints at its next update and exits; the queued cells never start;
    nothing is left running."""
    from coghp_core.bench.grid import WALL_SUFFIX
    from coghp_core.checkpoint import load_checkpoint
    from coghp_core.rundir import RunLock

    text = suite_text(tiny_pointmaze, steps=1_000_000).replace("seeds = [0]", "seeds = [0, 1, 2]")
    (tmp_path / "s.toml").write_text(text.split('[[methods]]\nlabel = "HIQL"')[0].replace("ckpt_every = 2",
                                                                                         "ckpt_every = 50"))
    out = tmp_path / "out"
    suite = bench.load_suite(tmp_path / "s.toml")
    first = bench.cells(suite)[0]
    run = first.run_dir(out)
    bench_proc = subprocess.Popen([sys.executable, "-m", "coghp_core.cli", "bench", "--suite", str(tmp_path / "s.toml"),
                                   "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  start_new_session=True)  # its own process group, as a terminal's foreground job
    train_pid = None
    try:
        while not (run / "metrics.csv").exists():  # training has taken its first steps
            assert bench_proc.poll() is None, bench_proc.stdout.read()
            time.sleep(0.2)
        train_pid = int((run / ".lock").read_text())
        os.killpg(bench_proc.pid, signal.SIGINT)
        output, _ = bench_proc.communicate(timeout=120)  # a hang guard; unfixed, it trains all three cells
    finally:
        for pid in (bench_proc.pid, train_pid):
            with contextlib.suppress(ProcessLookupError, TypeError):
                os.kill(pid, signal.SIGKILL)
    assert bench_proc.returncode == 130, output
    assert f"stopped {ENV} GCBC seed 0" in output
    assert "GCBC seed 1" not in output and "GCBC seed 2" not in output  # queued: not "stopped", they never ran
    assert "1 running cell checkpointed; the same command resumes it and runs the other 2 unfinished cells" in output
    with pytest.raises(ProcessLookupError):
        os.kill(train_pid, 0)  # the cell's `coghp train` ended with the bench
    with RunLock(run):  # ... and holds no lock
        pass
    assert (run / ".lock").read_text() == ""  # nor does the lock file left behind name a holder
    step = load_checkpoint(run)["step"]
    assert 0 < step < 1_000_000
    assert f"stopped at step {step}; checkpoint saved" in (run / "log.txt").read_text()  # at its next update
    assert not any(c.run_dir(out).exists() for c in bench.cells(suite)[1:])  # the queued cells never started
    # The same command resumes the stopped cell, and its wall time counts both segments.
    assert "--resume" in bench.cell_commands(first, out)[0]
    before = float(first.result_path(out).with_suffix(WALL_SUFFIX).read_text())
    assert before > 0
    (tmp_path / "s.toml").write_text((tmp_path / "s.toml").read_text().replace("steps = 1000000", f"steps = {step + 2}")
                                     .replace("seeds = [0, 1, 2]", "seeds = [0]"))
    t0 = time.perf_counter()
    assert cli(["bench", "--suite", str(tmp_path / "s.toml"), "--out", str(out)]) == 0
    wall = json.loads(first.result_path(out).read_text())["wall_time_s"]
    assert before < wall <= before + time.perf_counter() - t0 + 0.1


def _running(pid: int) -> bool:
    """Whether `pid` runs (a zombie waiting for its reaper has ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_killed_bench_takes_its_cells_training_with_it_and_the_cell_resumes(tiny_pointmaze, tmp_path):
    """kill -9 of the bench alone (no handler of its own runs): the kernel tells the cell's `coghp train`,
    which checkpoints and exits within seconds instead of running on as an orphan that holds the run's lock;
    the same suite then resumes the cell to its end."""
    from coghp_core.checkpoint import load_checkpoint

    text = suite_text(tiny_pointmaze, steps=1_000_000).split('[[methods]]\nlabel = "HIQL"')[0]
    text = text.replace("ckpt_every = 2", "ckpt_every = 50").replace("curve_every = 4", "curve_every = 0")
    suite_path, out = tmp_path / "s.toml", tmp_path / "out"
    suite_path.write_text(text)
    (cell,) = bench.cells(bench.load_suite(suite_path))
    run = cell.run_dir(out)
    bench_proc = subprocess.Popen([sys.executable, "-m", "coghp_core.cli", "bench", "--suite", str(suite_path),
                                   "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    train_pid = None
    try:
        while not (run / "metrics.csv").exists():  # training has taken its first steps
            assert bench_proc.poll() is None, (run / "log.txt").read_text()
            time.sleep(0.2)
        train_pid = int((run / ".lock").read_text())
        bench_proc.kill()
        bench_proc.wait()
        deadline = time.monotonic() + 10
        while _running(train_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _running(train_pid), "the cell's coghp train outlived its bench"
    finally:
        for pid in (bench_proc.pid, train_pid):
            with contextlib.suppress(ProcessLookupError, TypeError):
                os.kill(pid, signal.SIGKILL)
    step = load_checkpoint(run)["step"]
    assert 0 < step < 1_000_000
    assert f"stopped at step {step}; checkpoint saved" in (run / "log.txt").read_text()  # its SIGTERM path

    # Both locks are free: the same suite, its budget set just past the checkpoint, resumes the cell and ends it.
    suite_path.write_text(text.replace("steps = 1000000", f"steps = {step + 2}"))
    assert cli(["bench", "--suite", str(suite_path), "--out", str(out)]) == 0
    assert json.loads(cell.result_path(out).read_text())["step"] == step + 2
    assert f"train --resume {run}" in (run / "log.txt").read_text()


def test_a_cell_process_whose_bench_died_before_it_started_ends_at_once():
    """The race PR_SET_PDEATHSIG leaves: the bench died between starting the child and the child's prctl,
    so the child already has another parent. It ends by SIGTERM before doing anything."""
    from coghp_core.parent_death import PARENT_PID_ENV

    cmd = [sys.executable, "-m", "coghp_core.cli", "--version"]
    orphan = dict(os.environ, **{PARENT_PID_ENV: str(os.getppid())})  # a process that is not the child's parent
    gone = subprocess.run(cmd, env=orphan, capture_output=True, text=True, timeout=120)
    assert gone.returncode == -signal.SIGTERM and gone.stdout == "", gone
    alive = subprocess.run(cmd, env=dict(os.environ, **{PARENT_PID_ENV: str(os.getpid())}), capture_output=True,
                           text=True, timeout=120)
    assert alive.returncode == 0 and alive.stdout.strip(), alive


def test_a_cell_running_in_another_bench_is_skipped_not_wiped(tmp_path, monkeypatch, capsys):
    """Two `coghp bench` processes on one suite share its cells: the second skips a locked cell and
    leaves its (not yet resumable) run directory alone, and runs the free one."""
    from coghp_core.bench.grid import CELL_LOCK_SUFFIX
    from coghp_core.rundir import RunLock

    (tmp_path / "s.toml").write_text(suite_text(tmp_path / "data").replace("seeds = [0]", "seeds = [0, 1]"))
    suite, out = bench.load_suite(tmp_path / "s.toml"), tmp_path / "out"
    busy = next(c for c in bench.cells(suite) if c.method.label == "GCBC" and c.seed == 0)
    run = busy.run_dir(out)
    run.mkdir(parents=True)
    (run / "metrics.csv").write_text("step\n1\n")  # a fresh run before its first checkpoint
    launched = []

    def fake_run(cell, out_, run_, device):  # what runs under the lock: the cell's processes
        launched.append(cell.seed)
        result = {"cell_key": cell.key(), "overall": 0.5, "tasks": {}, "step": 4, "wall_time_s": 1.0}
        cell.result_path(out_).parent.mkdir(parents=True, exist_ok=True)
        cell.result_path(out_).write_text(json.dumps(result))
        return result

    monkeypatch.setattr(bench.grid, "_run_cell_locked", fake_run)
    only_gcbc = bench.load_suite(tmp_path / "s.toml")
    only_gcbc.methods = [m for m in only_gcbc.methods if m.label == "GCBC"]
    with RunLock(run, path=run.with_name(run.name + CELL_LOCK_SUFFIX), holder="coghp bench"):
        done, errors = bench.run_grid(only_gcbc, out)
    assert launched == [1] and [c.seed for c in done] == [1] and errors == []
    assert (run / "metrics.csv").read_text() == "step\n1\n"
    assert f"skipped {ENV} GCBC seed 0: " in capsys.readouterr().out
    # Once the other process is gone the cell runs here.
    bench.run_grid(only_gcbc, out)
    assert launched == [1, 0]


def test_table_numbers_are_mean_and_sample_std_over_seeds(tmp_path):
    (tmp_path / "s.toml").write_text(f"""
name = "fake"
envs = ["{ENV}", "pointmaze-large-navigate-v0"]
seeds = [0, 1, 2]
steps = 10
[[methods]]
label = "CoGHP"
[[methods]]
label = "GCIVL"
agent = "gcivl"
""")
    suite = bench.load_suite(tmp_path / "s.toml")
    out = tmp_path / "out"
    scores = {("CoGHP", 0): 0.5, ("CoGHP", 1): 0.6, ("CoGHP", 2): 0.7,
              ("GCIVL", 0): 0.2, ("GCIVL", 1): 0.2, ("GCIVL", 2): 0.2}
    for c in [c for c in bench.cells(suite) if c.env == ENV]:
        overall = scores[(c.method.label, c.seed)]
        path = c.result_path(out)
        path.parent.mkdir(parents=True)
        path.write_text(json.dumps({"cell_key": c.key(), "overall": overall, "tasks": {"1": overall, "4": 0.25},
                                    "step": 10, "train_time_s": 4.0, "wall_time_s": 6.5}))
    md, res, per_cell = bench.format_tables(suite, out)
    # Per cell: success per task, wall time and the mean training rate (10 steps in 4 s).
    assert f"| {ENV} | CoGHP | 1 | 60.0 | 60 | – | – | 25 | – | 6.5 | 2.50 |" in md
    assert next(csv.DictReader(per_cell.splitlines()))["updates_per_s"] == "2.50"
    assert f"| {ENV} | 60 ± 10 | 20 ± 0 |" in md
    assert "| pointmaze-large-navigate-v0 | – | – |" in md
    assert "| CoGHP | GCIVL |" in md and f"| {ENV} | 99 | 63 |" in md  # the paper's row
    rows = list(csv.DictReader(res.splitlines()))
    assert rows[0]["mean"] == "60.00" and rows[0]["std"] == "10.00" and rows[0]["per_seed"] == "50.0 60.0 70.0"
    # A result written for another spec does not count as finished.
    c0 = bench.cells(suite)[0]
    c0.result_path(out).write_text(json.dumps({"cell_key": "other", "overall": 1.0, "tasks": {}}))
    assert bench.finished(c0, out) is None


def test_suite_errors_are_clear(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\nenvs = []\nseeds = [0]\nsteps = 1\n[[methods]]\nlabel = "N"\nfrom = "missing"\n')
    with pytest.raises(ConfigError, match="not a training method"):
        bench.load_suite(p)
    p.write_text('name = "x"\nenvs = []\nseeds = [0]\nsteps = 1\nstep = 3\nmethods = []\n')
    with pytest.raises(ConfigError, match="unknown suite keys step"):
        bench.load_suite(p)
    p.write_text('name = "x"\nenvs = []\nseeds = [0]\nsteps = 1\n[[methods]]\nlabel = "B"\nagent = "gcbc"\n'
                 '[[methods]]\nlabel = "B-noise"\nfrom = "B"\neval_subgoal_noise = 0.1\n')
    with pytest.raises(ConfigError, match="hierarchical"):
        bench.load_suite(p)
    with pytest.raises(ConfigError, match="no suite file"):
        bench.load_suite(tmp_path / "missing.toml")


def test_shipped_suites_parse():
    from pathlib import Path

    suites = sorted((Path(__file__).resolve().parents[1] / "benchmarks" / "suites").glob("*.toml"))
    assert len(suites) >= 2
    for path in suites:
        s = bench.load_suite(path)
        assert s.envs and s.methods and s.seeds
    full = bench.load_suite(next(p for p in suites if "full" in p.name))
    assert full.steps == 1_000_000 and len(full.seeds) == 8 and full.eval_episodes == 50


def _ray_or_skip():
    try:
        import ray
    except ImportError:
        pytest.skip("Ray is not installed (optional: pip install -r requirements-ray.txt)")
    try:
        ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
    except Exception as exc:  # noqa: BLE001 - any failure to start means Ray cannot run here
        pytest.skip(f"a local Ray instance cannot start here: {exc}")
    return ray


def test_ray_path_runs_cells_on_a_local_instance(tiny_pointmaze, tmp_path):
    ray = _ray_or_skip()
    try:
        suite_path = tmp_path / "tiny.toml"
        suite_path.write_text(suite_text(tiny_pointmaze).split("[[methods]]\nlabel = \"HIQL\"")[0])
        out = tmp_path / "out"
        suite = bench.load_suite(suite_path)
        done, errors = bench.run_grid(suite, out, ray_address="local")
        assert not errors and len(done) == 1
        assert bench.finished(done[0], out)["step"] == 4
    finally:
        ray.shutdown()


def test_subgoal_noise_act_fn_matches_act_at_zero_and_perturbs_the_chain():
    import numpy as np
    import torch

    from coghp_core.agents import get_agent
    from coghp_core.evaluate import agent_act_fn

    torch.manual_seed(0)
    coghp_kw = dict(hidden_dims=(16,), feature_dim=4, decoder_hidden_dims=(8,), num_subgoals=2)
    for name, kw in [("coghp", coghp_kw),
                     ("coghp", dict(coghp_kw, precision="bf16")),  # acts in fp32 whatever it trained in
                     ("coghp-separate", coghp_kw),
                     ("hiql", dict(actor_hidden_dims=(16,), value_hidden_dims=(16,), rep_dim=4,
                                   decoder_hidden_dims=(8,)))]:
        agent_cls, cfg_cls = get_agent(name)
        agent = agent_cls(2, 2, cfg_cls(**kw), seed=0)
        obs, goals = np.random.default_rng(0).normal(size=(2, 4, 2)).astype(np.float32)
        want = agent.act(torch.from_numpy(obs), torch.from_numpy(goals))["actions"].numpy()
        np.testing.assert_allclose(agent_act_fn(agent, subgoal_noise=0.0)(obs, goals)["actions"], want, atol=1e-6)
        noisy = agent_act_fn(agent, seed=3, subgoal_noise=1.0)(obs, goals)["actions"]
        assert not np.allclose(noisy, want)
        assert np.abs(noisy).max() <= 1.0
        np.testing.assert_array_equal(noisy, agent_act_fn(agent, seed=3, subgoal_noise=1.0)(obs, goals)["actions"])


def test_noise_cells_run_coghp_eval_subgoal_noise(tmp_path):
    (tmp_path / "s.toml").write_text(suite_text(tmp_path))
    suite = bench.load_suite(tmp_path / "s.toml")
    noisy = next(c for c in bench.cells(suite) if c.method.label == "HIQL-noise")
    (cmd,) = bench.cell_commands(noisy, tmp_path)
    assert cmd[1:4] == ["-m", "coghp_core.cli", "eval"] and cmd[4] == str(noisy.run_dir(tmp_path))
    assert cmd[cmd.index("--subgoal-noise") + 1] == "0.5"
    assert cmd[cmd.index("--json") + 1] == str(noisy.result_path(tmp_path).with_suffix(".eval.json"))


def test_eval_subgoal_noise_is_refused_where_it_cannot_apply(tiny_pointmaze, tmp_path, capsys):
    from coghp_core.train import TrainSpec, train

    run = train(TrainSpec(env_name=ENV, agent="gcbc", steps=2, dataset_dir=str(tiny_pointmaze), out=str(tmp_path / "r"),
                          overrides={"actor_hidden_dims": [8], "batch_size": 8}, log_every=1, ckpt_every=2, threads=1),
                show_progress=False)
    assert cli(["eval", str(run), "--subgoal-noise", "0.5", "--episodes", "1"]) == 2
    assert "needs a hierarchical agent" in capsys.readouterr().err


def test_ray_cells_reserve_a_bounded_number_of_cpus(tmp_path, monkeypatch):
    import sys
    import types

    requested = []

    class FakeRay(types.ModuleType):
        def is_initialized(self):
            return True

        def remote(self, **options):
            requested.append(options)
            return lambda fn: types.SimpleNamespace(remote=lambda *a: ("ran", a[0].seed))

        def get(self, refs):
            return refs

    monkeypatch.setitem(sys.modules, "ray", FakeRay("ray"))
    for threads, cpus in ((0, 1), (1, 1), (3, 3)):
        (tmp_path / "s.toml").write_text(suite_text(tmp_path).replace("threads = 1", f"threads = {threads}"))
        suite = bench.load_suite(tmp_path / "s.toml")
        assert bench.cell_cpus(suite) == cpus
        done = bench.grid._run_ray(bench.cells(suite)[:2], tmp_path, "auto")
        assert done == [("ran", 0), ("ran", 0)] and requested.pop() == {"num_cpus": cpus}


def test_recorded_command_comes_from_the_arguments_not_sys_argv(tiny_pointmaze, tmp_path, monkeypatch):
    (tmp_path / "s.toml").write_text(suite_text(tiny_pointmaze))
    monkeypatch.setattr("sys.argv", ["python", "something", "else"])
    out = tmp_path / "out"
    assert cli(["bench", "--suite", str(tmp_path / "s.toml"), "--out", str(out), "--report-only"]) == 0
    assert f"coghp bench --suite {tmp_path / 's.toml'} --out {out}" in (out / "results.md").read_text()


def test_precision_suite_differs_only_in_precision_and_passes_it_to_train(tmp_path):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "suites" / "precision-pointmaze-medium.toml"
    suite = bench.load_suite(path)
    fp32, bf16 = suite.methods
    assert (fp32.agent, fp32.preset) == (bf16.agent, bf16.preset) == ("coghp", "paper")
    assert fp32.overrides == {"precision": "fp32"} and bf16.overrides == {"precision": "bf16"}
    assert suite.threads == 1
    for method, value in ((fp32, '"fp32"'), (bf16, '"bf16"')):
        cell = bench.Cell(suite.envs[0], method, 0, suite)
        train_cmd, eval_cmd = bench.cell_commands(cell, tmp_path)
        assert f"precision={value}" in train_cmd and "--threads" in train_cmd
        # both precisions are evaluated on the same episodes: the same seed and count
        assert eval_cmd[eval_cmd.index("--seed") + 1] == "0"
        assert eval_cmd[eval_cmd.index("--episodes") + 1] == str(suite.eval_episodes)


def test_tables_and_curve_bands_share_the_sample_std():
    from coghp_core.bench.report import mean_std

    mu, sd = mean_std([50.0, 60.0, 70.0])
    assert (float(mu), float(sd)) == (60.0, 10.0)  # ddof = 1, as the tables say
    mu, sd = mean_std([[0.0, 50.0], [20.0, 70.0]])  # curves: one row per seed
    assert mu.tolist() == [10.0, 60.0] and sd.round(6).tolist() == [14.142136, 14.142136]
    assert mean_std([0.4])[1] == 0.0
