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
