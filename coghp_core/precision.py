"""`coghp train --precision auto`: the update's precision chosen by measuring it, within an honesty gate.

`probe` times a few CoGHP updates in fp32 and in bf16 autocast on the run's own first batches (on
throwaway copies of the agent, with their own random generator, so the run itself is unchanged);
`decide` picks the faster, except that on a CPU without AMX tiles bf16 may be chosen only once a
paired fp32/bf16 learning comparison shows bf16 learns alike (`PAIRED_COMPARISON`): faster updates that learn
worse are no gain. The choice, the reason and both timings go to the run's config.json.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any, Callable

import torch

from coghp_core.machine import cpu_model

# Results of a paired fp32/bf16 learning comparison (25 k updates, two seeds, benchmarks/results/) that
# shows bf16 learns like fp32 on CPUs without AMX. None: the one recorded (the arm, AVX-512 BF16 EPYC,
# benchmarks/results/arm-switches-cube-single/: bf16 91.2 / 80.0 % against fp32 90.4 / 91.2 %) does not show it.
PAIRED_COMPARISON: str | None = None
WARMUP, TIMED = 2, 5  # updates per precision: the first ones pay for allocation and autocast caches
MARGIN = 1.05  # bf16 must be this much faster: within it, fp32 (exact, the reference) is kept


@dataclass(frozen=True)
class PrecisionChoice:
    precision: str  # fp32 | bf16
    reason: str
    fp32_update_s: float | None = None  # median seconds per update measured by the probe
    bf16_update_s: float | None = None
    cpu: str = ""

    def record(self) -> dict[str, Any]:
        return asdict(self)


def has_amx() -> bool:
    return bool(torch.cpu.get_capabilities().get("amx_tile", False))


def decide(fp32_s: float, bf16_s: float, device_type: str, amx: bool,
           paired_comparison: str | None = PAIRED_COMPARISON) -> tuple[str, str]:
    """(precision, why) from the measured seconds per update in each precision."""
    speedup = fp32_s / bf16_s
    if speedup < MARGIN:
        return "fp32", f"bf16 is not faster here ({speedup:.2f}x fp32's update rate)"
    if device_type == "cpu" and not amx and paired_comparison is None:
        return "fp32", (f"bf16 runs {speedup:.2f}x faster here, but this CPU has no AMX and no paired fp32/bf16 "
                        "learning comparison shows yet that bf16 learns like fp32 on such CPUs (issue 33): fp32 kept")
    return "bf16", f"bf16 runs {speedup:.2f}x faster here"


def probe(make_agent: Callable[[str], Any], batches: list[dict[str, Any]]) -> dict[str, float]:
    """Median seconds per update in each precision; `make_agent(precision)` builds a throwaway agent and
    `batches` holds WARMUP + TIMED batches (the same ones for both)."""
    timings = {}
    for precision in ("fp32", "bf16"):
        agent = make_agent(precision)
        seconds = []
        for i, batch in enumerate(batches):
            start = time.perf_counter()
            agent.update(batch)
            if i >= WARMUP:
                seconds.append(time.perf_counter() - start)
        timings[precision] = sorted(seconds)[len(seconds) // 2]
    return timings


def choose(make_agent: Callable[[str], Any], batches: list[dict[str, Any]], device: str) -> PrecisionChoice:
    """Measure, then decide (see the module docstring)."""
    timings = probe(make_agent, batches)
    device_type = torch.device(device).type
    precision, reason = decide(timings["fp32"], timings["bf16"], device_type, device_type == "cpu" and has_amx())
    where = cpu_model() if device_type == "cpu" else torch.cuda.get_device_name(torch.device(device))
    return PrecisionChoice(precision, reason, round(timings["fp32"], 5), round(timings["bf16"], 5), where)
