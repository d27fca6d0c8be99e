"""Train an agent on a locally generated OGBench dataset.

Writes RUN/config.json, RUN/metrics.csv (losses every --log-every steps, appended and flushed as
they come), TensorBoard event files in RUN (`tensorboard --logdir runs`; --no-tensorboard turns
them off), RUN/checkpoint.pt (atomically, every --ckpt-every steps and at the end) and, with
--eval-every, RUN/eval.csv. An existing run is never replaced without --overwrite, and one run
has one writer at a time (RUN/.lock). Training stops at the first NaN or inf loss or weight with a
one-line error and keeps the last good checkpoint. Ctrl-C stops after the current update, saves a
checkpoint and exits 130; `coghp train --resume RUN` continues exactly (same batches, optimiser
state and step count) as if never stopped.

`coghp train --warm-start POLICY_DIR` starts a new run from an exported policy (one written with its
warm_start.safetensors): the networks come back whole (acting weights exact, value and targets from
their bf16 snapshot) with the policy's config (plus --set) and its step count, so --steps counts on
from there; the Adam moments and the batch order start afresh (a run lost with its machine continues
from its shipped policy, not from zero). config.json records the policy it started from.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from coghp_core import config as typed_config
from coghp_core import presets
from coghp_core.agents import AGENTS, entry_for_config, get_agent
from coghp_core.checkpoint import (BEST_NAME, CHECKPOINT_NAME, build_agent, file_sha256, load_checkpoint,
                                   non_finite_tensor, save_checkpoint, write_json)
from coghp_core.data.sampling import GoalSampler
from coghp_core.env_names import check_env_name
from coghp_core.errors import CheckpointError, ConfigError, Interrupted, RunError, TrainingDiverged
from coghp_core.rundir import MetricsLog, RunLock, clear_run, run_files
from coghp_core.threads import ThreadGovernor, available_cpus

DEFAULT_STEPS = 1_000_000  # the paper's budget
SCHEDULE_DEFAULTS = {"ckpt_every": 5000, "eval_every": 0, "eval_episodes": 10}


@dataclass
class TrainSpec:
    env_name: str
    agent: str = "coghp"
    preset: str = "paper"
    steps: int | None = None  # None: DEFAULT_STEPS for a new run, the run's own on --resume
    seed: int = 0
    dataset_dir: str = "data"
    out: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    log_every: int = 100
    # None: the defaults below for a new run, the run's own on --resume (given there, they change the schedule
    # from the checkpoint on; evaluation draws from its own generators, so the training stream is unchanged)
    ckpt_every: int | None = None
    eval_every: int | None = None
    eval_episodes: int | None = None
    threads: int | None = None  # None: 0 for a new run, the run's own on --resume; 0: follow the load (threads.py)
    device: str | None = None  # None: cpu for a new run, the run's own on --resume
    precision: str = "auto"  # for agents with a `precision` field (CoGHP): auto | fp32 | bf16
    tensorboard: bool = True  # TensorBoard event files in the run directory
    warm_start: str | None = None  # an exported policy directory the run starts from (networks and step)

    @property
    def train_device(self) -> str:
        """The device this spec trains on: the one given, else the CPU."""
        return self.device or "cpu"

    def check(self) -> "TrainSpec":
        """The values' ranges and the device (not `validate`: a saved spec is read back without this,
        so that resuming elsewhere reports the device, not a damaged file)."""
        for name, low in (("steps", 1), ("log_every", 1), ("ckpt_every", 1), ("eval_every", 0),
                          ("eval_episodes", 1), ("threads", 0)):
            value = getattr(self, name)
            if value is not None and value < low:
                raise ConfigError(f"--{name.replace('_', '-')} must be at least {low}, got {value}")
        kind = self.train_device.split(":")[0]
        if kind not in ("cpu", "cuda"):
            raise ConfigError(f"--device {self.device!r} is not cpu or cuda")
        if kind == "cuda" and not torch.cuda.is_available():
            raise ConfigError(f"--device {self.device}: torch sees no CUDA GPU here (torch {torch.__version__}); "
                              "use --device cpu or install a CUDA build of torch")
        return self


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """['num_subgoals=2', 'backbone=transformer'] -> {'num_subgoals': 2, 'backbone': 'transformer'}
    (values are JSON where they parse as JSON, else strings; the config class checks their types)."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key.strip()] = value
    return out


def train_command(spec: dict[str, Any]) -> str:
    """The `coghp train` command line that starts the run a (saved) spec describes."""
    args = ["coghp", "train", "--env", spec["env_name"], "--agent", spec.get("agent", "coghp"),
            "--preset", spec.get("preset", "paper"), "--steps", str(spec.get("steps") or DEFAULT_STEPS),
            "--seed", str(spec.get("seed", 0)), "--dataset-dir", str(spec.get("dataset_dir", "data"))]
    if spec.get("out"):
        args += ["--out", str(spec["out"])]
    for key, value in spec.get("overrides", {}).items():
        args += ["--set", f"{key}={json.dumps(value)}"]
    if spec.get("precision", "auto") != "auto":
        args += ["--precision", spec["precision"]]
    if spec.get("eval_every"):  # it decides RUN/best.pt
        args += ["--eval-every", str(spec["eval_every"]), "--eval-episodes", str(spec.get("eval_episodes", 10))]
    if spec.get("warm_start"):
        args += ["--warm-start", str(spec["warm_start"])]
    return shlex.join(args)


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).resolve().parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


PRECISIONS = ("auto", "fp32", "bf16")


def fast_bf16(device: str) -> bool:
    """Whether bf16 matmuls are fast here: a CUDA GPU with bf16, or a CPU with AMX tiles (where they
    run 5-7x faster than fp32; with AVX-512 BF16 alone the gain is small)."""
    if torch.device(device).type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return bool(torch.cpu.get_capabilities().get("amx_tile", False))


def resolve_precision(requested: str, device: str) -> str:
    """The precision a spec asks for; "auto" previews the hardware's likely pick (`--print-config`), which
    training replaces by measurement (`measured_precision`)."""
    if requested not in PRECISIONS:
        raise ConfigError(f"--precision {requested!r} is not one of {', '.join(PRECISIONS)}")
    if requested != "auto":
        return requested
    return "bf16" if fast_bf16(device) else "fp32"


def make_config(spec: TrainSpec):
    _, cfg_cls = get_agent(spec.agent)
    values = cfg_cls().to_dict()
    values.update(presets.resolve(spec.agent, spec.env_name, spec.preset))
    if "precision" in values:
        set_value = spec.overrides.get("precision")
        if set_value is not None and spec.precision not in ("auto", set_value):
            raise ConfigError(f"--precision {spec.precision} and --set precision={set_value} disagree; give one")
        values["precision"] = set_value or resolve_precision(spec.precision, spec.train_device)
    elif spec.precision == "bf16":
        raise ConfigError(f"{spec.agent} trains in fp32 only; --precision bf16 applies to coghp")
    else:
        resolve_precision(spec.precision, spec.train_device)  # validates the name
    values.update(spec.overrides)
    return cfg_cls.from_dict(values)


def measured_precision(spec: TrainSpec, cfg, train_ds: dict[str, np.ndarray], obs_dim: int, action_dim: int):
    """`--precision auto` decided by timing the update both ways on the run's first batches (see
    coghp_core.precision); None where the precision is given (--precision, --set) or the agent has none."""
    from coghp_core import precision

    if spec.precision != "auto" or "precision" in spec.overrides or not hasattr(cfg, "precision"):
        return None
    sampler = sampler_for(cfg, train_ds)
    rng = np.random.default_rng([spec.seed, 1])  # its own generator: the run's batches stay as they were
    batches = [sampler.sample(cfg.batch_size, rng) for _ in range(precision.WARMUP + precision.TIMED)]
    agent_cls, _ = get_agent(spec.agent)

    def make_agent(p: str):
        return agent_cls(obs_dim, action_dim, dataclasses.replace(cfg, precision=p), device=spec.device, seed=spec.seed)

    choice = precision.choose(make_agent, batches, spec.device)
    print(f"precision auto: {choice.precision} (fp32 {1e3 * choice.fp32_update_s:.1f} ms, bf16 "
          f"{1e3 * choice.bf16_update_s:.1f} ms per update on {choice.cpu}; {choice.reason})", flush=True)
    return choice


def sampler_for(cfg, dataset: dict[str, np.ndarray]) -> GoalSampler:
    """The training sampler the registry names for the agent whose config `cfg` is."""
    return entry_for_config(cfg).sampler(cfg, dataset)


class StopFlag:
    """Turns SIGINT/SIGTERM into a flag checked between updates, so no update is cut in half."""

    def __init__(self):
        self.stop = False
        self.signum = 0
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.stop:  # second Ctrl-C: give up at once
            raise Interrupted(signum)
        self.stop, self.signum = True, signum

    def __exit__(self, *exc):
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


class FiniteGuard:
    """Spots the first update whose losses are NaN or inf. On the CPU each update is checked at once;
    on a GPU the first bad step is kept on the device and read at `check()` (log steps and before
    every checkpoint), so training adds no host sync per update."""

    def __init__(self, device: torch.device):
        self.eager = device.type == "cpu"
        self.first_bad = None if self.eager else torch.full((), -1, dtype=torch.long, device=device)
        self.bad_step, self.bad_key = 0, ""

    def observe(self, step: int, info: dict[str, Any]) -> None:
        floats = {k: v for k, v in info.items() if not isinstance(v, torch.Tensor)}
        for key, value in floats.items():
            if not math.isfinite(value):
                self.bad_step, self.bad_key = step, key
                return
        tensors = [v.detach().float().reshape(()) for v in info.values() if isinstance(v, torch.Tensor)]
        if not tensors:
            return
        finite = torch.isfinite(torch.stack(tensors)).all()
        if self.eager:
            if not bool(finite):
                self.bad_step = step
                self.bad_key = next(k for k, v in info.items()
                                    if isinstance(v, torch.Tensor) and not bool(torch.isfinite(v).all()))
        else:
            self.first_bad = torch.where(~finite & (self.first_bad < 0), step, self.first_bad)

    def check(self) -> tuple[int, str] | None:
        """(step, loss name) of the first non-finite update seen, or None."""
        if not self.bad_step and self.first_bad is not None and int(self.first_bad) >= 0:
            self.bad_step, self.bad_key = int(self.first_bad), "a loss"
        return (self.bad_step, self.bad_key) if self.bad_step else None


def tensorboard_writer(run: Path, purge_step: int | None):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise ConfigError("TensorBoard logging needs the tensorboard package: `pip install -r requirements.txt`, "
                          "or pass --no-tensorboard") from None
    return SummaryWriter(log_dir=str(run), purge_step=purge_step)  # purge: a resume hides the lost steps


def dataset_fingerprint(env_name: str, dataset_dir: str) -> str:
    """SHA-256 of the training file: a resume refuses data regenerated under its run (the same size, too)."""
    from coghp_core.data.dataset import dataset_path

    return file_sha256(dataset_path(env_name, dataset_dir))


def dataset_record(spec: TrainSpec) -> dict[str, Any]:
    """The dataset file's SHA-256 and, where `coghp datagen` recorded it for this very file, the command that
    made it (policy cards print it; a card cannot name a command that made other data)."""
    from coghp_core.data.generate import read_datagen_record

    sha = dataset_fingerprint(spec.env_name, spec.dataset_dir)
    made = read_datagen_record(spec.dataset_dir, spec.env_name)
    return {"dataset_sha256": sha, **({"datagen_command": made["command"]}
                                      if made.get("train_sha256") == sha and made.get("command") else {})}


def check_dataset(saved: dict[str, Any], spec: TrainSpec, train_ds: dict[str, np.ndarray], run: Path) -> None:
    """RunError unless the dataset is the one the run trained on (its size, and its SHA-256 where recorded)."""
    size = len(train_ds["observations"])
    from coghp_core.data.dataset import dataset_path

    fix = ("restore the file the run trained on, or start a new run (--out) on this one; `coghp datagen` "
           "refuses to overwrite a dataset without --overwrite")
    path = dataset_path(spec.env_name, spec.dataset_dir)
    if saved.get("dataset_size") not in (None, size):
        raise RunError(f"{run} trained on {saved['dataset_size']} transitions, {path} now holds {size}: {fix}")
    if saved.get("dataset_sha256") not in (None, dataset_fingerprint(spec.env_name, spec.dataset_dir)):
        raise RunError(f"{path} is not the file {run} trained on (its SHA-256 differs): {fix}")


def restore_rngs(payload: dict[str, Any], where: Path) -> np.random.Generator:
    """Put the checkpoint's NumPy and torch generator states back (the batches continue exactly)."""
    np_rng = np.random.default_rng()
    try:
        np_rng.bit_generator.state = payload["np_rng"]
        torch.set_rng_state(payload["torch_rng"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{where} holds a malformed random-generator state ({type(exc).__name__}): it was "
                              "edited or damaged; resume from another checkpoint or retrain") from None
    return np_rng


def _read_run_config(run: Path) -> dict[str, Any]:
    path = run / "config.json"
    if not path.is_file():
        raise RunError(f"no run at {run} (no config.json): pass --resume a directory made by coghp train")
    try:
        saved = json.loads(path.read_text())
        spec = typed_config.from_dict(TrainSpec, saved["spec"])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError, KeyError, TypeError,
            ConfigError) as exc:
        raise RunError(f"{path} is damaged ({type(exc).__name__}: {str(exc)[:120]}); "
                       "start the run again with --overwrite") from None
    return dict(saved, spec=spec)


def _refuse_existing(run: Path, overwrite: bool) -> None:
    if run.exists() and not run.is_dir():
        raise RunError(f"--out {run} is a file, not a directory: pass another --out")
    existing = run_files(run)
    if existing and not overwrite:
        raise RunError(f"{run} already holds a run ({existing[0].name}): continue it with --resume {run}, "
                       "replace it with --overwrite, or pass another --out")


def checkpoint_payload(agent_name: str, env_name: str, agent, state: dict[str, Any], np_rng: np.random.Generator,
                       elapsed: float) -> dict[str, Any]:
    """What a run's checkpoint.pt holds: enough to rebuild the agent and continue its batches exactly."""
    return {"agent": agent_name, "env_name": env_name, "config": agent.cfg.to_dict(), "obs_dim": agent.obs_dim,
            "action_dim": agent.action_dim, "state": state, "step": agent.step,
            "np_rng": np_rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "wall_time": elapsed}


def train(spec: TrainSpec, resume: str | None = None, show_progress: bool = True, overwrite: bool = False) -> Path:
    """Train (or with `resume`, continue) a run; returns its directory. Raises TrainingDiverged on
    NaN/inf, RunError for a run in use or in the way, and Interrupted after a signal (state saved)."""
    from coghp_core.data.dataset import load as load_dataset

    if resume and overwrite:
        raise ConfigError("--resume continues a run and --overwrite replaces one: give one of them")
    if not resume and spec.env_name:  # empty: a warm start takes the policy's env
        check_env_name(spec.env_name)  # the Python API gets the CLI's did-you-mean too
    if resume:
        run = Path(resume)
        _read_run_config(run)  # a missing or damaged run is reported before the lock file is made
        with RunLock(run):
            saved = _read_run_config(run)
            own: TrainSpec = saved["spec"]
            device_given = spec.device is not None
            schedule = {k: getattr(spec, k) for k in SCHEDULE_DEFAULTS
                        if getattr(spec, k) is not None and getattr(spec, k) != getattr(own, k)}
            spec = dataclasses.replace(own, steps=spec.steps or own.steps, **schedule,
                                       threads=own.threads if spec.threads is None else spec.threads,
                                       device=spec.device or own.device,
                                       tensorboard=own.tensorboard and spec.tensorboard)
            if not device_given and spec.train_device.startswith("cuda") and not torch.cuda.is_available():
                raise ConfigError(f"this run trained on {spec.device} and torch sees no CUDA GPU here: continue "
                                  "it on the CPU with --device cpu")
            spec.check()
            if not (run / CHECKPOINT_NAME).exists():
                raise RunError(f"{run} has no {CHECKPOINT_NAME} (it stopped before its first checkpoint, step "
                               f"{own.ckpt_every}): start it again with the same command and --overwrite")
            payload = load_checkpoint(run / CHECKPOINT_NAME)
            if spec.steps < payload["step"]:
                raise ConfigError(f"--steps {spec.steps} is below the {payload['step']} steps {run} has trained: "
                                  f"pass --steps {payload['step']} or more (or leave it out to keep {own.steps})")
            agent = build_agent(payload, spec.device)
            np_rng = restore_rngs(payload, run / CHECKPOINT_NAME)
            _, train_ds, _ = load_dataset(spec.env_name, spec.dataset_dir)
            check_dataset(saved, spec, train_ds, run)
            if schedule:  # the record says from which step the new schedule holds
                saved["schedule_changes"] = [*saved.get("schedule_changes", []), {"step": payload["step"], **schedule}]
            write_json(run / "config.json", dict(saved, spec=dataclasses.asdict(spec)))  # --steps etc. given now
            if spec.threads:
                torch.set_num_threads(spec.threads)
            return _loop(spec, run, agent, np_rng, float(payload.get("wall_time", 0.0)), train_ds, show_progress,
                         resumed=True)
    spec = dataclasses.replace(spec.check(), steps=spec.steps or DEFAULT_STEPS, device=spec.train_device,
                               **{k: v for k, v in SCHEDULE_DEFAULTS.items() if getattr(spec, k) is None})
    warm = None
    if spec.warm_start:
        warm, spec = _warm_start(spec)
        cfg = warm[0].cfg
    else:
        cfg = make_config(spec)
    run = Path(spec.out or f"runs/{spec.env_name}-{spec.agent}-s{spec.seed}")
    _refuse_existing(run, overwrite)  # before the dataset loads, so a mistake costs nothing
    if spec.threads:
        torch.set_num_threads(spec.threads)
    _, train_ds, _ = load_dataset(spec.env_name, spec.dataset_dir)
    try:
        run.mkdir(parents=True, exist_ok=True)  # only now that the dataset has loaded
    except OSError as exc:
        raise RunError(f"cannot create the run directory {run} ({exc.strerror}): pass another --out") from None
    with RunLock(run):
        _refuse_existing(run, overwrite)  # again under the lock: another writer may have started meanwhile
        clear_run(run)
        obs_dim, action_dim = train_ds["observations"].shape[1], train_ds["actions"].shape[1]
        record = {}
        if warm is not None:
            agent, meta = warm
            if (meta.obs_dim, meta.action_dim) != (obs_dim, action_dim):
                raise ConfigError(f"--warm-start {spec.warm_start} acts on {meta.obs_dim}-D observations and "
                                  f"{meta.action_dim}-D actions, the dataset has {obs_dim} and {action_dim}: "
                                  "pass the dataset the policy was trained on (--dataset-dir)")
            record["warm_start"] = {"policy": spec.warm_start, "step": meta.training_step,
                                    "weights_sha256": meta.weights_sha256, "training_commit": meta.training_commit}
        else:
            choice = measured_precision(spec, cfg, train_ds, obs_dim, action_dim)
            if choice is not None:
                cfg = dataclasses.replace(cfg, precision=choice.precision)
                record["precision_choice"] = choice.record()
            agent_cls, _ = get_agent(spec.agent)
            agent = agent_cls(obs_dim, action_dim, cfg, device=spec.device, seed=spec.seed)
        write_json(run / "config.json", {"spec": dataclasses.asdict(spec), "config": cfg.to_dict(),
                                         "obs_dim": obs_dim, "action_dim": action_dim, "commit": git_commit(),
                                         "dataset_size": int(len(train_ds["observations"])), **dataset_record(spec),
                                         **record})
        return _loop(spec, run, agent, np.random.default_rng(spec.seed), 0.0, train_ds, show_progress, resumed=False)


def _warm_start(spec: TrainSpec):
    """((agent, policy meta), spec filled in from the policy) for `--warm-start POLICY_DIR`."""
    from coghp_core.export import warm_start_agent

    overrides = dict(spec.overrides)
    if spec.precision != "auto":
        overrides["precision"] = spec.precision
    agent, meta = warm_start_agent(spec.warm_start, overrides, device=spec.train_device, seed=spec.seed)
    if spec.env_name and spec.env_name != meta.env_name:
        raise ConfigError(f"--warm-start {spec.warm_start} was trained on {meta.env_name}, not {spec.env_name}: "
                          "drop --env (the policy's own is used) or pass a policy of that env")
    if spec.steps <= meta.training_step:
        raise ConfigError(f"--steps {spec.steps} does not go past the policy's {meta.training_step} training steps: "
                          "pass a larger --steps (the step count continues from the policy's)")
    spec = dataclasses.replace(spec, env_name=meta.env_name, agent=meta.agent,
                               preset=str(meta.provenance.get("preset", spec.preset)))
    return (agent, meta), spec


def _loop(spec: TrainSpec, run: Path, agent, np_rng: np.random.Generator, elapsed: float,
          train_ds: dict[str, np.ndarray], show_progress: bool, resumed: bool) -> Path:
    cfg = agent.cfg
    sampler = sampler_for(cfg, train_ds)
    start_step = agent.step if resumed else None
    metrics = MetricsLog(run / "metrics.csv", start_step)
    evals = MetricsLog(run / "eval.csv", start_step)
    writer = tensorboard_writer(run, start_step) if spec.tensorboard else None
    guard = FiniteGuard(agent.device)
    governor = ThreadGovernor(available_cpus()) if not spec.threads and agent.device.type == "cpu" else None
    last_good = agent.step if resumed else None
    best = best_evaluated(run) if resumed else None

    def diverged(step: int, what: str) -> TrainingDiverged:
        kept = (f"the last good checkpoint (step {last_good}) is kept in {run}" if last_good is not None
                else "no checkpoint was saved before it")
        return TrainingDiverged(f"training went non-finite at step {step} ({what}); {kept}. Lower the learning "
                                "rate (--set lr=...) or check the dataset, then start again with --overwrite")

    def checkpoint() -> None:
        nonlocal last_good
        bad = guard.check()
        if bad:
            raise diverged(*bad)
        state = agent.state_dict()
        bad_weight = non_finite_tensor(state)
        if bad_weight:
            raise diverged(agent.step, f"weight {bad_weight}")
        metrics.flush()  # rows first: a kill between the two never leaves a row behind the checkpoint
        evals.flush()
        save_checkpoint(run / CHECKPOINT_NAME, checkpoint_payload(spec.agent, spec.env_name, agent, state, np_rng,
                                                                  elapsed))
        last_good = agent.step

    def evaluate_now() -> None:
        nonlocal best
        overall = run_periodic_eval(agent, spec, evals, writer)
        if best is None or overall > best:  # ties keep the earlier step
            state = agent.state_dict()
            save_checkpoint(run / BEST_NAME, dict(checkpoint_payload(spec.agent, spec.env_name, agent, state, np_rng,
                                                                     elapsed), best_overall=overall))
            evals.flush()  # its row, so that an export of best.pt right away finds its success
            best = overall

    precision = f" [{cfg.precision}]" if hasattr(cfg, "precision") else ""
    bar = tqdm(total=spec.steps, initial=agent.step, desc=f"train {spec.agent} {spec.env_name}{precision}",
               disable=not show_progress, dynamic_ncols=True, unit="step")  # shows step/s and the ETA
    t_last, steps_last = time.perf_counter(), agent.step
    try:
        with StopFlag() as flag:
            if resumed and spec.eval_every and agent.step % spec.eval_every == 0 and evals.last_step != agent.step:
                evaluate_now()  # the one a failed evaluation left undone (below)
            while agent.step < spec.steps and not flag.stop:
                t0 = time.perf_counter()
                info = agent.update(sampler.sample(cfg.batch_size, np_rng))
                seconds = time.perf_counter() - t0
                elapsed += seconds
                if governor is not None:
                    governor.observe(seconds)
                guard.observe(agent.step, info)
                bar.update(1)
                if agent.step % spec.log_every == 0 or agent.step == spec.steps or guard.bad_step:
                    bad = guard.check()
                    if bad:
                        raise diverged(*bad)
                    info = {k: float(v) for k, v in info.items()}
                    now = time.perf_counter()
                    rate = (agent.step - steps_last) / max(now - t_last, 1e-9)
                    t_last, steps_last = now, agent.step
                    row = {"step": agent.step, "train_time": round(elapsed, 3), "updates_per_s": round(rate, 2),
                           "threads": torch.get_num_threads(), **{k: round(v, 6) for k, v in info.items()}}
                    metrics.append(row)
                    if writer is not None:
                        for key, value in row.items():
                            if key != "step":
                                writer.add_scalar(key if "/" in key else f"speed/{key}", value, agent.step)
                        writer.flush()
                    bar.set_postfix({k.split("/")[0][:3] + "_" + k.split("/")[1][:4]: f"{v:.3g}"
                                     for k, v in info.items() if k.endswith("loss")})
                if spec.eval_every and agent.step % spec.eval_every == 0:
                    try:
                        evaluate_now()
                    except Exception:
                        checkpoint()  # the updates are sound: keep them, and a resume evaluates this step first
                        raise
                if agent.step % spec.ckpt_every == 0:
                    checkpoint()
            checkpoint()
    finally:
        bar.close()
        metrics.close()
        evals.close()
        if writer is not None:
            writer.close()
    if flag.stop:
        print(f"stopped at step {agent.step}; checkpoint saved. Continue with: coghp train --resume {run}")
        raise Interrupted(flag.signum)
    return run


def best_evaluated(run: Path) -> float | None:
    """The success rate of RUN/best.pt (the best periodic evaluation so far), or None if there is none yet."""
    if not (run / BEST_NAME).exists():
        return None
    return float(load_checkpoint(run / BEST_NAME).get("best_overall", -1.0))


def run_periodic_eval(agent, spec: TrainSpec, log: MetricsLog, writer) -> float:
    from coghp_core.evaluate import evaluate

    result = evaluate(agent, spec.env_name, episodes=spec.eval_episodes, seed=spec.seed, show_progress=False)
    tasks = {f"task{t}": round(v["success"], 4) for t, v in result["tasks"].items()}
    log.append({"step": agent.step, "overall": round(result["overall"], 4), **tasks})
    if writer is not None:
        writer.add_scalar("eval/overall", result["overall"], agent.step)
        for key, value in tasks.items():
            writer.add_scalar(f"eval/{key}", value, agent.step)
        writer.flush()
    return float(result["overall"])


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", dest="env_name", help="OGBench dataset name, e.g. pointmaze-medium-navigate-v0")
    p.add_argument("--agent", default="coghp", choices=list(AGENTS), metavar="AGENT",
                   help=f"agent to train: {', '.join(AGENTS)}")
    p.add_argument("--preset", default="paper", help=f"hyperparameter preset: {', '.join(presets.PRESETS)} or none")
    p.add_argument("--steps", type=int, help=f"total gradient steps, the paper's 1M (default: {DEFAULT_STEPS}); "
                   "--resume keeps the run's own unless given")
    p.add_argument("--seed", type=int, default=0, help="seeds the networks' initialisation and the batch sampling")
    p.add_argument("--dataset-dir", default="data", help="folder with ENV.npz and ENV-val.npz (made by coghp datagen)")
    p.add_argument("--out", help="run directory (default: runs/ENV-AGENT-sSEED)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set num_subgoals=2 --set backbone=transformer")
    p.add_argument("--resume", metavar="RUN", help="continue the run in RUN exactly where its checkpoint stopped")
    p.add_argument("--warm-start", metavar="POLICY_DIR",
                   help="start a new run from a policy exported by coghp export: its networks, config (plus --set) "
                        "and step count (--steps counts on from it); Adam and the batch order start afresh")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run already in --out (without it, an existing run is never touched)")
    p.add_argument("--log-every", type=int, default=100, help="append the losses to RUN/metrics.csv every N steps")
    p.add_argument("--ckpt-every", type=int, help="save RUN/checkpoint.pt every N steps (and at the end; default "
                   f"{SCHEDULE_DEFAULTS['ckpt_every']})")
    p.add_argument("--eval-every", type=int,
                   help="evaluate every N steps into RUN/eval.csv (default 0: off); the best-evaluated step is kept as "
                        "RUN/best.pt (export it with: coghp export RUN/best.pt --out POLICY_DIR)")
    p.add_argument("--eval-episodes", type=int, help="episodes per task for periodic evaluation (default "
                   f"{SCHEDULE_DEFAULTS['eval_episodes']}); with --resume, these three keep the run's own unless "
                   "given, and given they hold from its checkpoint on (the training batches stay the same)")
    p.add_argument("--threads", type=int, help="torch CPU threads; 0 (the default) measures and follows the "
                   "machine's load, switching between all cores and one as other work comes and goes (not "
                   "bit-for-bit repeatable: give N for that); --resume keeps the run's own unless given")
    p.add_argument("--device", help="cpu (the default), cuda or cuda:N (cuda needs a CUDA build of torch); "
                   "--resume keeps the run's own unless given, so a run trained on a GPU continues on the CPU "
                   "with --device cpu (the same run, though not bit for bit what the GPU would have computed)")
    p.add_argument("--precision", default="auto", choices=PRECISIONS,
                   help="CoGHP update precision: bf16 autocast (losses and advantages in fp32) or fp32; "
                        "auto times a few updates both ways on the first batches and takes the faster (on a CPU "
                        "without AMX fp32 until a paired fp32/bf16 learning comparison shows bf16 learns alike), and "
                        "records both timings in RUN/config.json. Acting and evaluation are always fp32.")
    p.add_argument("--no-tensorboard", dest="tensorboard", action="store_false",
                   help="write no TensorBoard event files (metrics.csv is written either way)")
    p.add_argument("--print-config", action="store_true", help="print the resolved config as JSON and exit")


def run(args: argparse.Namespace) -> int:
    if not args.resume and not args.env_name and not args.warm_start:
        raise ConfigError("--env is required (or --resume RUN, or --warm-start POLICY_DIR)")
    if args.resume and args.warm_start:
        raise ConfigError("--resume continues a run and --warm-start begins one: give one of them")
    spec = TrainSpec(env_name=args.env_name or "", agent=args.agent, preset=args.preset, steps=args.steps,
                     seed=args.seed, dataset_dir=args.dataset_dir, out=args.out,
                     overrides=parse_overrides(args.overrides), log_every=args.log_every, ckpt_every=args.ckpt_every,
                     eval_every=args.eval_every, eval_episodes=args.eval_episodes, threads=args.threads,
                     device=args.device, precision=args.precision, tensorboard=args.tensorboard,
                     warm_start=args.warm_start)
    if args.print_config:
        print(json.dumps(make_config(spec).to_dict(), indent=2))
        return 0
    out = train(spec, resume=args.resume, overwrite=args.overwrite)
    print(f"run saved in {out}")
    return 0
