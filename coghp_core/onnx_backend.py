"""ONNX Runtime backend: CoGHP's acting networks as POLICY_DIR/policy.onnx, and `OnnxPolicy` to act through it.

At batch 1 a torch action is mostly per-operator dispatch (issue 33: `Policy.act` p50 3.0 ms against
a 0.87 ms matmul floor); onnxruntime runs the same graph with far less overhead per node. Torch stays
the reference: the graph is traced from the eager modules `Policy.load` builds, at temperature 0
(Gaussian means, the mixture head's heaviest component), the action clipped to the bounds as
`Policy.act` clips it, and `export_onnx` checks the written file against `Policy.act` before it
returns. The two backends differ by rounding only (another BLAS summation order): about 1e-6 on
actions and latents, up to 2e-6 of their scale on the decoded subgoals.

policy.onnx, batch 1, float32: inputs `observation` (1, obs_dim) and `goal` (1, goal_dim); outputs
`action` (1, action_dim) clipped, `subgoals` (1, H, obs_dim) and `latents` (1, H, feature_dim), both
far -> near as in `PolicyOutput`. Its metadata records the SHA-256 of the weights it was made from,
so a policy.onnx left behind by a re-export of weights.safetensors is refused on load.

POLICY_DIR/policy.int8.onnx (`--int8`, backend `onnx-int8`) is the same graph with its matrix weights in
int8 (onnxruntime's dynamic quantisation: a scale per output channel; activations quantised per call).
Paced like a controller, a batch-1 action is memory-bound on its weights (issue 33), and int8 holds a
quarter of fp32's bytes. It is not a rounding of torch: actions move by a few hundredths (more on the
ant), so its export check is only a sanity bound, and whether a policy still reaches its goals is
measured with `coghp eval POLICY_DIR --backend onnx-int8`. The integer kernels differ between CPUs
(with or without VNNI), so measure on the machine that will run it.

    python -m coghp_core.onnx_backend POLICY_DIR          # writes POLICY_DIR/policy.onnx
    python -m coghp_core.onnx_backend POLICY_DIR --int8   # writes POLICY_DIR/policy.int8.onnx
"""
from __future__ import annotations

import argparse
import contextlib
import io
import logging
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from coghp_core.agents import agent_entry
from coghp_core.checkpoint import atomic_write_bytes
from coghp_core.errors import CheckpointError, CoGHPError
from coghp_core.policy_format import PolicyMeta, read_meta
from coghp_core.runtime import Policy, PolicyOutput

ONNX_NAME = "policy.onnx"
INT8_NAME = "policy.int8.onnx"
GRAPHS = {"onnx": ONNX_NAME, "onnx-int8": INT8_NAME}  # the graph each onnxruntime backend of Policy.load runs
INPUTS = ("observation", "goal")
OUTPUTS = ("action", "subgoals", "latents")
OPSET = 17  # LayerNormalization is native from 17; onnxruntime 1.32 runs it
TOLERANCE = 1e-5  # export check: actions absolute, subgoals and latents relative to their largest magnitude
# int8's sanity bound, as a share of each action dimension's range: a working quantisation stays well inside
# it on the shipped policies' probe inputs (at most 16 %, the ant's 0.31 of 2), a broken one does not.
INT8_ACTION_BOUND = 0.25
_SHA_KEY = "coghp_weights_sha256"


def _import_onnxruntime():
    try:
        import onnxruntime
    except ImportError:
        raise CoGHPError("onnxruntime is not installed: pip install -r requirements-onnx.txt (the pinned "
                         "versions), or use the torch backend") from None
    return onnxruntime


def _acting_graph(policy: Policy):
    """The temperature-0 forward of `policy`'s eager networks as a traceable module."""
    import torch
    from torch import nn

    actor = policy._actor  # the eager networks, which the runtime's fast path reproduces bitwise
    if not agent_entry(policy.meta.agent).lean_export:
        raise CheckpointError(f"ONNX export covers CoGHP policies; a {policy.meta.agent} policy acts through the "
                              "torch backend only")

    class ActingGraph(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.nets = nn.ModuleDict(actor.modules)  # registered, so the tracer sees the weights as parameters
            self.register_buffer("low", torch.tensor(policy.meta.action_low, dtype=torch.float32))
            self.register_buffer("high", torch.tensor(policy.meta.action_high, dtype=torch.float32))

        def forward(self, obs: torch.Tensor, goal: torch.Tensor):
            action, latents, subgoals = actor(obs, goal, 0.0, None)
            return torch.clamp(action, self.low, self.high), subgoals, latents

    return ActingGraph().eval()


def onnx_bytes(policy: Policy) -> bytes:
    """The serialized ONNX model of `policy`'s acting networks (see the module docstring for its interface)."""
    import onnx
    import torch

    graph = _acting_graph(policy)
    zeros = (torch.zeros(1, policy.meta.obs_dim), torch.zeros(1, policy.meta.goal_dim))
    buf = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of the dynamo one, which needs onnxscript as
        # well; this one exports the acting graph on the pinned torch with onnx alone.
        warnings.simplefilter("ignore", DeprecationWarning)
        # Shapes read while tracing become constants: right for this fixed batch-1 graph, which the
        # check in `export_onnx` runs on other inputs than the trace's.
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        torch.onnx.export(graph, zeros, buf, dynamo=False, opset_version=OPSET, input_names=list(INPUTS),
                          output_names=list(OUTPUTS))
    model = onnx.load_from_string(buf.getvalue())
    onnx.helper.set_model_props(model, {_SHA_KEY: policy.meta.weights_sha256, "coghp_env": policy.meta.env_name})
    return model.SerializeToString()


def int8_bytes(model: bytes) -> bytes:
    """`model` (from `onnx_bytes`) with its MatMul weights quantised to int8, its metadata kept."""
    import onnx
    from onnxruntime.quantization import QuantType, quantize_dynamic

    with tempfile.TemporaryDirectory() as tmp, _quiet_quantizer():
        src, dst = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        src.write_bytes(model)
        quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8, per_channel=True)
        quantized = onnx.load(str(dst))
    del quantized.metadata_props[:]  # exactly the source's: the weights' checksum names the fp32 weights
    quantized.metadata_props.extend(onnx.load_from_string(model).metadata_props)
    return quantized.SerializeToString()


@contextlib.contextmanager
def _quiet_quantizer():
    """The quantiser logs an advice to pre-process models on the root logger; for this graph it changes nothing."""
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        yield
    finally:
        root.setLevel(level)


def probe_inputs(meta: PolicyMeta, n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """`n` (observation, goal) pairs around the goal template: unit noise, x/y within 20 of the template's."""
    rng = np.random.default_rng(seed)
    template = np.asarray(meta.goal_template, dtype=np.float32)
    pairs = []
    for _ in range(n):
        obs, goal = (template + rng.normal(size=template.shape).astype(np.float32) for _ in range(2))
        if meta.xy_indices is not None:
            xy = list(meta.xy_indices)
            obs[xy], goal[xy] = template[xy] + rng.uniform(-20, 20, (2, 2)).astype(np.float32)
        pairs.append((obs, goal))
    return pairs


def deviation(ref: PolicyOutput, out: PolicyOutput) -> dict[str, float]:
    """The largest difference per output, absolute for actions and relative to the reference's largest
    magnitude (at least 1) for subgoals and latents, which live in state and feature units."""
    def rel(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.abs(a - b).max(initial=0.0) / max(1.0, float(np.abs(a).max(initial=0.0))))

    return {"action": float(np.abs(ref.action - out.action).max()), "subgoals": rel(ref.subgoals, out.subgoals),
            "latents": rel(ref.latents, out.latents)}


def export_onnx(policy: Policy | str | Path, out: str | Path | None = None, int8: bool = False) -> Path:
    """Write the ONNX acting graph of a CoGHP policy (a loaded `Policy` or a policy directory) and return its path.

    `out` defaults to POLICY_DIR/policy.onnx, or policy.int8.onnx with `int8` (it is required when
    `policy` is a loaded Policy). The file is checked against `Policy.act` on a few inputs before it is
    renamed into place: to rounding, or for int8 within INT8_ACTION_BOUND of the action range.
    """
    if not isinstance(policy, Policy):
        out = Path(policy) / (INT8_NAME if int8 else ONNX_NAME) if out is None else out
        policy = Policy.load(policy)
    elif out is None:
        raise ValueError("export_onnx(policy) of a loaded Policy needs out=PATH (the policy does not know its dir)")
    out = Path(out)
    data = onnx_bytes(policy)
    if int8:
        data = int8_bytes(data)
    check = OnnxPolicy(policy.meta, data)
    span = np.asarray(policy.meta.action_high, np.float32) - np.asarray(policy.meta.action_low, np.float32)
    for obs, goal in probe_inputs(policy.meta, 4):
        ref, got = policy.act(obs, goal), check.act(obs, goal)
        moved = float((np.abs(ref.action - got.action) / span).max())
        worst = {k: v for k, v in deviation(ref, got).items() if v > TOLERANCE}
        if int8 and moved > INT8_ACTION_BOUND:
            raise CheckpointError(f"the int8 graph moves actions by {moved:.0%} of their range (bound "
                                  f"{INT8_ACTION_BOUND:.0%}): this policy does not quantise; use the onnx backend")
        if not int8 and worst:
            raise CheckpointError(f"the ONNX graph differs from the torch runtime ({worst}): this policy's "
                                  "config does not export; act through the torch backend")
    atomic_write_bytes(out, lambda f: f.write(data))
    return out


class OnnxPolicy(Policy):
    """`Policy`'s interface (load, act, act_batch, goal_from_xy, obs_dim, ...) acting through onnxruntime.

    Temperature 0 only: the graph holds no sampler. It builds no torch networks, so `Policy.__init__`
    is not called; everything it inherits reads `self.meta` only.
    """

    def __init__(self, meta: PolicyMeta, model: bytes | str | Path, num_threads: int = 1, where: str = "policy.onnx"):
        ort = _import_onnxruntime()
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = num_threads  # 1: no thread pool, the caller's thread runs every node
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            self._session = ort.InferenceSession(model if isinstance(model, bytes) else str(model), opts,
                                                 providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own untyped errors for a damaged file
            first = str(exc).splitlines()[0][:160]
            raise CheckpointError(f"{where} is not a loadable ONNX model ({first}); re-export it with "
                                  "python -m coghp_core.onnx_backend POLICY_DIR") from None
        sha = self._session.get_modelmeta().custom_metadata_map.get(_SHA_KEY)
        if sha != meta.weights_sha256:
            raise CheckpointError(f"{where} was exported from other weights than this policy.json describes; "
                                  "re-export it with python -m coghp_core.onnx_backend POLICY_DIR")
        self.meta = meta
        h = meta.num_subgoals
        # Inputs and outputs bound once to these arrays: `act` writes and reads them without copies.
        self._obs = np.zeros((1, meta.obs_dim), np.float32)
        self._goal = np.zeros((1, meta.goal_dim), np.float32)
        self._outs = {"action": np.zeros((1, meta.action_dim), np.float32),
                      "subgoals": np.zeros((1, h, meta.obs_dim), np.float32),
                      "latents": np.zeros((1, h, meta.feature_dim), np.float32)}
        self._binding = self._session.io_binding()
        for name, arr in (("observation", self._obs), ("goal", self._goal), *self._outs.items()):
            value = ort.OrtValue.ortvalue_from_numpy(arr)
            (self._binding.bind_ortvalue_input if name in INPUTS else self._binding.bind_ortvalue_output)(name, value)

    @classmethod
    def load(cls, path: str | Path, num_threads: int = 1, model: str | Path | None = None) -> "OnnxPolicy":
        """Load POLICY_DIR's policy.json and its ONNX graph (`model`, default POLICY_DIR/policy.onnx)."""
        meta = read_meta(path)
        model = Path(path) / ONNX_NAME if model is None else Path(model)
        if not model.is_file():
            flag = " --int8" if model.name == INT8_NAME else ""
            raise CheckpointError(f"{model} does not exist: export it with python -m coghp_core.onnx_backend "
                                  f"{path}{flag}")
        return cls(meta, model, num_threads, where=str(model))

    def act(self, observation: np.ndarray, goal: np.ndarray, temperature: float = 0.0,
            rng: np.random.Generator | None = None, decode_subgoals: bool = True) -> PolicyOutput:
        """One control step, as `Policy.act` at temperature 0 (inputs assumed validated by the caller)."""
        if temperature > 0:
            raise ValueError("OnnxPolicy acts at temperature 0 only; sample with the torch backend (Policy.load)")
        self._obs[0] = observation
        self._goal[0] = goal
        self._session.run_with_iobinding(self._binding)
        out = self._outs
        return PolicyOutput(action=out["action"][0].copy(),
                            subgoals=out["subgoals"][0].copy() if decode_subgoals else None,
                            latents=out["latents"][0].copy())

    def act_batch(self, observations: np.ndarray, goals: np.ndarray, temperature: float = 0.0,
                  generator: Any = None) -> dict[str, np.ndarray]:
        """`Policy.act_batch`'s result, one batch-1 graph run per row (the graph is exported at batch 1)."""
        outs = [self.act(o, g, temperature) for o, g in zip(observations, goals, strict=True)]
        return {"actions": np.stack([o.action for o in outs]), "latents": np.stack([o.latents for o in outs]),
                "subgoals": np.stack([o.subgoals for o in outs])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m coghp_core.onnx_backend", description=__doc__.splitlines()[0])
    p.add_argument("policy_dir", metavar="POLICY_DIR", help="an exported CoGHP policy (coghp export RUN --out DIR)")
    p.add_argument("--out", metavar="FILE",
                   help=f"where to write the graph (default POLICY_DIR/{ONNX_NAME}, or {INT8_NAME} with --int8)")
    p.add_argument("--int8", action="store_true",
                   help="int8 matrix weights (backend onnx-int8): a quarter of the bytes, actions within a few "
                        "hundredths; check its success with coghp eval POLICY_DIR --backend onnx-int8")
    args = p.parse_args(argv)
    try:
        out = export_onnx(args.policy_dir, args.out, int8=args.int8)
    except CoGHPError as exc:
        p.exit(2, f"error: {exc}\n")
    checked = ("within the int8 bound of Policy.act; measure its success with coghp eval "
               f"{args.policy_dir} --backend onnx-int8") if args.int8 else "checked against Policy.act"
    print(f"exported {args.policy_dir} -> {out} ({out.stat().st_size / 1e6:.1f} MB), {checked}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
