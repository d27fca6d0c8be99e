"""Training precision: `coghp train --precision auto|fp32|bf16` and how it reaches the config."""
import pytest

from coghp_core import bench, train as train_mod
from coghp_core.cli import main as cli
from coghp_core.errors import ConfigError
from coghp_core.train import TrainSpec, make_config, resolve_precision

ENV = "pointmaze-medium-navigate-v0"


@pytest.mark.parametrize("fast, want", [(True, "bf16"), (False, "fp32")])
def test_auto_picks_bf16_only_where_it_is_fast(monkeypatch, fast, want):
    monkeypatch.setattr(train_mod, "fast_bf16", lambda device: fast)
    assert resolve_precision("auto", "cpu") == want
    assert make_config(TrainSpec(env_name=ENV)).precision == want
    # An explicit choice is kept whatever the hardware.
    assert make_config(TrainSpec(env_name=ENV, precision="fp32")).precision == "fp32"
    assert make_config(TrainSpec(env_name=ENV, precision="bf16")).precision == "bf16"


def test_set_precision_is_the_same_switch_and_a_conflict_is_an_error(monkeypatch):
    monkeypatch.setattr(train_mod, "fast_bf16", lambda device: False)
    assert make_config(TrainSpec(env_name=ENV, overrides={"precision": "bf16"})).precision == "bf16"
    assert make_config(TrainSpec(env_name=ENV, precision="bf16", overrides={"precision": "bf16"})).precision == "bf16"
    with pytest.raises(ConfigError, match="disagree"):
        make_config(TrainSpec(env_name=ENV, precision="fp32", overrides={"precision": "bf16"}))


def test_agents_without_a_precision_switch_reject_bf16_but_accept_auto():
    cfg = make_config(TrainSpec(env_name=ENV, agent="gcbc"))
    assert not hasattr(cfg, "precision")
    make_config(TrainSpec(env_name=ENV, agent="gcbc", precision="fp32"))
    with pytest.raises(ConfigError, match="fp32 only"):
        make_config(TrainSpec(env_name=ENV, agent="gcbc", precision="bf16"))
    with pytest.raises(ConfigError, match="not one of"):
        resolve_precision("fp16", "cpu")


def test_cli_prints_the_resolved_precision(monkeypatch, capsys):
    monkeypatch.setattr(train_mod, "fast_bf16", lambda device: True)
    assert cli(["train", "--env", ENV, "--print-config"]) == 0
    assert '"precision": "bf16"' in capsys.readouterr().out
    assert cli(["train", "--env", ENV, "--precision", "fp32", "--print-config"]) == 0
    assert '"precision": "fp32"' in capsys.readouterr().out


def test_bench_cells_train_in_fp32_unless_the_suite_sets_precision(tmp_path):
    suite = bench.Suite(name="t", envs=[ENV], seeds=[0], steps=2, eval_episodes=1, methods=[
        bench.Method(label="plain", agent="coghp"),
        bench.Method(label="half", agent="coghp", overrides={"precision": "bf16"})])
    plain, half = (bench.cell_commands(bench.Cell(ENV, m, 0, suite), tmp_path)[0] for m in suite.methods)
    assert plain[plain.index("--precision") + 1] == "fp32"
    assert "--precision" not in half and 'precision="bf16"' in half


@pytest.mark.parametrize("fp32_s, bf16_s, device, amx, paired, want, why", [
    (0.10, 0.05, "cpu", True, None, "bf16", "bf16 runs 2.00x faster here"),
    (0.10, 0.05, "cpu", False, None, "fp32", "no AMX and no paired fp32/bf16 learning comparison"),
    (0.10, 0.05, "cpu", False, "benchmarks/results/precision-pair", "bf16", "bf16 runs 2.00x faster here"),
    (0.10, 0.098, "cpu", True, None, "fp32", "bf16 is not faster here (1.02x"),
    (0.10, 0.20, "cpu", True, None, "fp32", "bf16 is not faster here (0.50x"),
    (0.10, 0.04, "cuda", False, None, "bf16", "bf16 runs 2.50x faster here"),
])
def test_auto_decides_by_the_measured_update_within_the_honesty_gate(fp32_s, bf16_s, device, amx, paired, want, why):
    from coghp_core.precision import decide

    precision, reason = decide(fp32_s, bf16_s, device, amx, paired)
    assert precision == want and why in reason


def test_a_run_records_the_measured_choice_and_both_timings(tiny_pointmaze, tmp_path, monkeypatch, capsys):
    import json

    from coghp_core import precision
    from coghp_core.train import train

    timed = []

    def fake_probe(make_agent, batches):  # the real probe's contract: both agents built, the same batches
        timed.append((make_agent("fp32").cfg.precision, make_agent("bf16").cfg.precision, len(batches)))
        return {"fp32": 0.012, "bf16": 0.006}

    monkeypatch.setattr(precision, "probe", fake_probe)
    small = {"hidden_dims": [16], "decoder_hidden_dims": [8], "batch_size": 8}
    for amx, want in ((True, "bf16"), (False, "fp32")):
        monkeypatch.setattr(precision, "has_amx", lambda: amx)
        run = train(TrainSpec(env_name=ENV, steps=1, dataset_dir=str(tiny_pointmaze), out=str(tmp_path / want),
                              overrides=small, threads=1, tensorboard=False), show_progress=False)
        record = json.loads((run / "config.json").read_text())
        assert record["config"]["precision"] == want
        choice = record["precision_choice"]
        assert (choice["precision"], choice["fp32_update_s"], choice["bf16_update_s"]) == (want, 0.012, 0.006)
        assert choice["cpu"] == precision.cpu_model() and choice["cpu"]
    assert timed == [("fp32", "bf16", precision.WARMUP + precision.TIMED)] * 2
    assert "no AMX" in record["precision_choice"]["reason"]
    assert "precision auto: fp32 (fp32 12.0 ms, bf16 6.0 ms per update" in capsys.readouterr().out
    # A precision given is not measured.
    run = train(TrainSpec(env_name=ENV, steps=1, dataset_dir=str(tiny_pointmaze), out=str(tmp_path / "given"),
                          overrides=small, threads=1, tensorboard=False, precision="bf16"), show_progress=False)
    assert "precision_choice" not in json.loads((run / "config.json").read_text()) and len(timed) == 2


def test_the_probe_times_real_updates_in_both_precisions(tiny_pointmaze):
    from coghp_core import precision
    from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig
    from coghp_core.data.dataset import load
    from coghp_core.train import sampler_for

    import numpy as np

    _, train_ds, _ = load(ENV, tiny_pointmaze)
    cfg = CoGHPConfig.from_dict({"hidden_dims": [16], "decoder_hidden_dims": [8], "batch_size": 8})
    sampler, rng = sampler_for(cfg, train_ds), np.random.default_rng(0)
    batches = [sampler.sample(8, rng) for _ in range(precision.WARMUP + precision.TIMED)]
    built = []

    def make_agent(p):
        built.append(CoGHPAgent(2, 2, CoGHPConfig.from_dict({**cfg.to_dict(), "precision": p})))
        return built[-1]

    timings = precision.probe(make_agent, batches)
    assert set(timings) == {"fp32", "bf16"} and all(t > 0 for t in timings.values())
    assert [a.cfg.precision for a in built] == ["fp32", "bf16"] and [a.step for a in built] == [len(batches)] * 2
