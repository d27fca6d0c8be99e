"""The ONNX Runtime backend acts as the torch runtime does, to rounding, and refuses what it cannot trust."""
from __future__ import annotations

import collections
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (pip install -r requirements-onnx.txt)")

from coghp_core import onnx_backend  # noqa: E402
from coghp_core.agents.coghp import CoGHPAgent, CoGHPConfig  # noqa: E402
from coghp_core.errors import CheckpointError, CoGHPError  # noqa: E402
from coghp_core.export import acting_state  # noqa: E402
from coghp_core.onnx_backend import OnnxPolicy, export_onnx, probe_inputs  # noqa: E402
from coghp_core.policy_format import read_meta, write_policy  # noqa: E402
from coghp_core.runtime import Policy  # noqa: E402

POLICIES = Path(__file__).resolve().parents[1] / "policies"
SHIPPED = sorted(p.name for p in POLICIES.iterdir() if (p / "policy.json").is_file())
TOL = 1e-5


def assert_same(ref, out) -> None:
    """Actions to 1e-5 absolute; subgoals and latents to 1e-5 of their largest magnitude (state units:
    pointmaze subgoals reach ~20, where fp32 rounding alone is ~2e-6)."""
    np.testing.assert_allclose(out.action, ref.action, rtol=0, atol=TOL)
    for name in ("subgoals", "latents"):
        a, b = getattr(ref, name), getattr(out, name)
        assert a.shape == b.shape
        np.testing.assert_allclose(b, a, rtol=0, atol=TOL * max(1.0, np.abs(a).max()), err_msg=name)


def test_the_shipped_policies_are_all_here():
    assert {"pointmaze-medium-navigate", "pointmaze-medium-navigate-mixture", "antmaze-medium-navigate",
            "cube-single-noisy"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_onnx_acts_as_the_torch_runtime_on_every_shipped_policy(name, tmp_path):
    policy = Policy.load(POLICIES / name)
    model = export_onnx(policy, tmp_path / "policy.onnx")
    onnx = OnnxPolicy.load(POLICIES / name, model=model)
    pairs = probe_inputs(policy.meta, 8, seed=1)  # other inputs than the export's own check
    refs, outs = [policy.act(o, g) for o, g in pairs], [onnx.act(o, g) for o, g in pairs]
    for ref, out in zip(refs, outs):  # compared after all ran: an output must not change with the next call
        assert_same(ref, out)
    clipped = sum(int(np.isin(ref.action, (-1.0, 1.0)).any()) for ref in refs)
    obs, goal = pairs[0]
    assert onnx.act(obs, goal, decode_subgoals=False).subgoals is None
    if name == "cube-single-noisy":  # its raw actions leave [-1, 1] on some of these inputs: the clip is checked
        assert clipped > 0
    if policy.meta.xy_indices is not None:  # the inherited goal helper
        np.testing.assert_array_equal(onnx.goal_from_xy(3.5, -1.0), policy.goal_from_xy(3.5, -1.0))


def test_a_longer_chain_in_forward_order_with_a_mixture_head_and_saturated_actions(tmp_path):
    """Shipped policies have H = 1: here H = 3 checks the chain's order, generated near-first and
    returned far -> near, the mixture's argmax per step, and the clip on actions far outside the bounds."""
    cfg = CoGHPConfig.from_dict({"hidden_dims": [64, 64], "decoder_hidden_dims": [32], "num_subgoals": 3,
                                 "generation_order": "forward", "subgoal_components": 3})
    agent = CoGHPAgent(2, 2, cfg, seed=3)
    with torch.no_grad():  # trained-sized outputs instead of the heads' small initial scale
        agent.policy.action_head.net.net[-1].weight.mul_(300)
        agent.policy.subgoal_head.net.net[-1].weight.mul_(100)
    base = read_meta(POLICIES / "pointmaze-medium-navigate")
    meta = dataclasses.replace(base, num_subgoals=3, feature_dim=cfg.feature_dim, config=cfg.to_dict())
    policy = Policy.load(write_policy(tmp_path / "pol", meta, acting_state(agent)))
    onnx = OnnxPolicy(policy.meta, export_onnx(policy, tmp_path / "policy.onnx").read_bytes())
    outs = []
    for obs, goal in probe_inputs(policy.meta, 6, seed=2):
        ref = policy.act(obs, goal)
        assert_same(ref, onnx.act(obs, goal))
        outs.append(ref)
    # Preconditions that make the comparison able to fail: distinct chain rows, actions past the bounds.
    subgoals = np.stack([o.subgoals for o in outs])
    assert np.abs(subgoals[:, 0] - subgoals[:, 2]).min() > 1e3 * TOL
    assert np.isin(np.stack([o.action for o in outs]), (-1.0, 1.0)).any()
    obs, goals = map(np.stack, zip(*probe_inputs(policy.meta, 6, seed=2)))
    ref, out = policy.act_batch(obs, goals), onnx.act_batch(obs, goals)  # torch: the eager networks at batch 6
    for key in ("actions", "subgoals", "latents"):
        np.testing.assert_allclose(out[key], ref[key], rtol=0, atol=TOL * max(1.0, np.abs(ref[key]).max()))


def test_a_graph_made_from_other_weights_is_refused(tmp_path):
    # Same dimensions, other weights: without the recorded checksum this would load and act wrongly.
    model = export_onnx(POLICIES / "pointmaze-medium-navigate", tmp_path / "policy.onnx")
    with pytest.raises(CheckpointError, match="exported from other weights.*re-export it with python -m"):
        OnnxPolicy.load(POLICIES / "pointmaze-medium-navigate-mixture", model=model)


def test_export_checks_its_graph_and_writes_nothing_when_it_differs(tmp_path, monkeypatch):
    monkeypatch.setattr(onnx_backend, "TOLERANCE", 0.0)  # rounding alone then counts as a difference
    with pytest.raises(CheckpointError, match="differs from the torch runtime"):
        export_onnx(POLICIES / "pointmaze-medium-navigate", tmp_path / "policy.onnx")
    assert list(tmp_path.iterdir()) == []


def test_bad_uses_get_one_line_errors(tmp_path, monkeypatch):
    with pytest.raises(CheckpointError, match="does not exist: export it with python -m coghp_core.onnx_backend"):
        OnnxPolicy.load(POLICIES / "pointmaze-medium-navigate", model=tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(CheckpointError, match="is not a loadable ONNX model"):
        OnnxPolicy.load(POLICIES / "pointmaze-medium-navigate", model=tmp_path / "junk.onnx")
    with pytest.raises(ValueError, match="needs out=PATH"):  # a loaded Policy does not know its directory
        export_onnx(Policy.load(POLICIES / "pointmaze-medium-navigate"))
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # as if not installed
    with pytest.raises(CoGHPError, match="onnxruntime is not installed: pip install -r requirements-onnx.txt"):
        OnnxPolicy(read_meta(POLICIES / "pointmaze-medium-navigate"), b"")


def test_temperature_above_zero_is_refused(tmp_path):
    model = export_onnx(POLICIES / "pointmaze-medium-navigate", tmp_path / "policy.onnx")
    onnx = OnnxPolicy.load(POLICIES / "pointmaze-medium-navigate", model=model)
    with pytest.raises(ValueError, match="temperature 0 only"):
        onnx.act(np.zeros(2, np.float32), np.zeros(2, np.float32), temperature=0.5)


def test_the_command_line_writes_a_checked_graph(tmp_path, capsys):
    out = tmp_path / "g.onnx"
    assert onnx_backend.main([str(POLICIES / "cube-single-noisy"), "--out", str(out)]) == 0
    assert "checked against Policy.act" in capsys.readouterr().out
    onnx = OnnxPolicy.load(POLICIES / "cube-single-noisy", model=out)
    assert onnx.act(*probe_inputs(onnx.meta, 1)[0]).action.shape == (5,)


def test_the_ros_controller_drives_an_onnx_policy_as_it_drives_the_torch_one(tmp_path):
    from coghp_ros.controller import Controller

    path = POLICIES / "pointmaze-medium-navigate"
    policies = [Policy.load(path), OnnxPolicy.load(path, model=export_onnx(path, tmp_path / "policy.onnx"))]
    actions = []
    for policy in policies:
        controller = Controller(policy, event_mode=True)
        controller.set_goal([20.0, 3.0])
        actions.append(controller.observe([4.0, 9.0], now=0.0).action)
    np.testing.assert_allclose(actions[1], actions[0], rtol=0, atol=TOL)
    assert np.abs(actions[0]).max() > 0.1  # a real action, not the stop action


def test_coghp_export_onnx_then_policy_load_backend_onnx_acts_as_torch(tiny_policy_dir, tmp_path):
    from coghp_core.cli import main

    out = tmp_path / "policy"
    assert main(["export", str(tiny_policy_dir.parent / "run"), "--out", str(out), "--onnx"]) == 0
    assert (out / onnx_backend.ONNX_NAME).is_file()
    fast = Policy.load(out, backend="onnx")
    assert isinstance(fast, OnnxPolicy)
    ref = Policy.load(out)
    rng = np.random.default_rng(3)
    for _ in range(4):
        obs, goal = rng.uniform(0, 20, size=(2, ref.obs_dim)).astype(np.float32)
        assert_same(ref.act(obs, goal), fast.act(obs, goal))
    with pytest.raises(CheckpointError, match="backend 'tensorrt' is not one of: torch, onnx, onnx-int8"):
        Policy.load(out, backend="tensorrt")


# ---- the int8 graph ----------------------------------------------------------------------------------

def _ops(model: Path) -> collections.Counter:
    import onnx

    return collections.Counter(node.op_type for node in onnx.load(str(model)).graph.node)


@pytest.mark.parametrize("name", SHIPPED)
def test_int8_graph_holds_int8_weights_and_acts_near_torch_on_every_shipped_policy(name, tmp_path):
    policy = Policy.load(POLICIES / name)
    fp32 = export_onnx(policy, tmp_path / "policy.onnx")
    int8 = export_onnx(policy, tmp_path / "policy.int8.onnx", int8=True)
    fp32_ops, int8_ops = _ops(fp32), _ops(int8)
    # Every linear layer went integer (and the larger of the mixer's products: a few small ones stay float).
    assert fp32_ops["Gemm"] > 0 and int8_ops["Gemm"] == 0
    assert int8_ops["MatMulInteger"] >= fp32_ops["Gemm"] and int8_ops["MatMul"] < fp32_ops["MatMul"]
    assert int8.stat().st_size < 0.3 * fp32.stat().st_size  # int8 weights: about a quarter of the bytes
    quantized = OnnxPolicy.load(POLICIES / name, model=int8)  # the checksum of the fp32 weights it came from
    span = np.asarray(policy.meta.action_high) - np.asarray(policy.meta.action_low)
    moved = [np.abs(policy.act(o, g).action - quantized.act(o, g).action) / span
             for o, g in probe_inputs(policy.meta, 16, seed=1)]
    assert max(m.max() for m in moved) < onnx_backend.INT8_ACTION_BOUND
    assert max(m.max() for m in moved) > 10 * TOL  # really quantised, not the fp32 graph under another name


def test_int8_export_is_refused_past_its_bound_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(onnx_backend, "INT8_ACTION_BOUND", 1e-4)  # int8 rounding alone passes this
    with pytest.raises(CheckpointError, match=r"int8 graph moves actions by \d+% of their range.*use the onnx backend"):
        export_onnx(POLICIES / "pointmaze-medium-navigate", tmp_path / "policy.int8.onnx", int8=True)
    assert list(tmp_path.iterdir()) == []


def test_backend_onnx_int8_loads_the_int8_graph_and_says_how_to_make_it(tiny_policy_dir, tmp_path, capsys):
    from coghp_core.cli import main

    out = tmp_path / "policy"
    assert main(["export", str(tiny_policy_dir.parent / "run"), "--out", str(out)]) == 0
    with pytest.raises(CheckpointError, match=r"policy.int8.onnx does not exist: export it with python -m "
                                              r"coghp_core.onnx_backend .* --int8"):
        Policy.load(out, backend="onnx-int8")
    assert main(["export", str(tiny_policy_dir.parent / "run"), "--out", str(out), "--onnx-int8"]) == 0
    assert not (out / onnx_backend.ONNX_NAME).exists()  # only the graph asked for
    want = OnnxPolicy.load(out, model=out / onnx_backend.INT8_NAME)
    got = Policy.load(out, backend="onnx-int8")
    ref = Policy.load(out)
    for obs, goal in probe_inputs(ref.meta, 4, seed=5):
        np.testing.assert_array_equal(got.act(obs, goal).action, want.act(obs, goal).action)
    # A later export rewrites an int8 graph it finds (one of other weights: refused by checksum until then).
    export_onnx(POLICIES / "pointmaze-medium-navigate", out / onnx_backend.INT8_NAME, int8=True)
    with pytest.raises(CheckpointError, match="exported from other weights"):
        Policy.load(out, backend="onnx-int8")
    assert main(["export", str(tiny_policy_dir.parent / "run"), "--out", str(out)]) == 0
    Policy.load(out, backend="onnx-int8")
    assert onnx_backend.main([str(out), "--int8"]) == 0
    assert "measure its success with coghp eval" in capsys.readouterr().out


def test_coghp_eval_backend_runs_the_graph_it_names(tiny_policy_dir, tmp_path, monkeypatch):
    """`coghp eval DIR --backend onnx-int8` evaluates through policy.int8.onnx (what a robot would run), and says
    so in its JSON; a training run has no graph, so a backend other than torch is refused with the fix."""
    import json

    from coghp_core.cli import main
    from coghp_core.errors import ConfigError
    from coghp_core.evaluate import load_evaluable

    out = tmp_path / "policy"
    assert main(["export", str(tiny_policy_dir.parent / "run"), "--out", str(out), "--onnx", "--onnx-int8"]) == 0
    loaded, calls = [], []
    real_load, real_act = OnnxPolicy.load, OnnxPolicy.act_batch
    monkeypatch.setattr(OnnxPolicy, "load", classmethod(lambda cls, *a, **k: loaded.append(k["model"].name)
                                                        or real_load.__func__(cls, *a, **k)))
    monkeypatch.setattr(OnnxPolicy, "act_batch", lambda self, *a, **k: calls.append(1) or real_act(self, *a, **k))
    for backend, graph in (("onnx-int8", onnx_backend.INT8_NAME), ("onnx", onnx_backend.ONNX_NAME)):
        result = tmp_path / f"{backend}.json"
        assert main(["eval", str(out), "--backend", backend, "--episodes", "1", "--tasks", "1", "--threads", "1",
                     "--json", str(result)]) == 0
        assert loaded[-1] == graph and json.loads(result.read_text())["backend"] == backend
    assert len(calls) > 10  # it acted through the graph, step after step
    with pytest.raises(ConfigError, match="is not one: coghp export .* --out DIR --onnx-int8"):
        load_evaluable(tiny_policy_dir.parent / "run", backend="onnx-int8")
    with pytest.raises(ConfigError, match="temperature 0 only"):
        load_evaluable(out, temperature=0.5, backend="onnx")
