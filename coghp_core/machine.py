"""Which CPU a measurement was taken on: one reader of /proc/cpuinfo for the precision probe's cache key and the
machine line of every benchmark record."""
from __future__ import annotations

import platform

CPUINFO = "/proc/cpuinfo"
# The flags that decide which precision is fast (bf16 runs natively only with avx512_bf16 or AMX tiles).
PRECISION_FLAGS = ("avx512f", "avx512_bf16", "amx_tile")


def _cpuinfo_field(name: str) -> str | None:
    try:
        with open(CPUINFO) as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == name:
                    return value.strip()
    except OSError:
        pass
    return None


def cpu_model() -> str:
    """The CPU's model name as /proc/cpuinfo gives it (the key a measurement holds for)."""
    return _cpuinfo_field("model name") or platform.processor() or platform.machine()


def cpu_summary() -> str:
    """The model name with the precision-relevant flags it has, e.g. 'AMD EPYC (avx512f, avx512_bf16)': some VMs
    name only the vendor, and these flags are what tells two such machines apart."""
    flags = (_cpuinfo_field("flags") or "").split()
    extras = [f for f in PRECISION_FLAGS if f in flags]
    return f"{cpu_model()} ({', '.join(extras) or 'no AVX-512'})"
