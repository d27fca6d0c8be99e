"""Reading Rerun recordings in tests: the `rerun` CLI (analytics off first) and the SDK's RRD reader."""
from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

RERUN = str(Path(sys.executable).with_name("rerun"))
CHUNK_LINE = re.compile(r"^Chunk\(\S+\) with (\d+) rows .* - (\S+) - data columns: \[(.*)\]$")


def rerun_cli(*args: str) -> str:
    """The `rerun` binary, with its usage analytics switched off first (it is on by default)."""
    subprocess.run([RERUN, "analytics", "disable"], check=True, capture_output=True)
    return subprocess.run([RERUN, *args], check=True, capture_output=True, text=True).stdout


def rrd_print_rows(path: Path) -> Counter:
    """Rows per (entity, archetype) of the recording's data store, as `rerun rrd print` reports them."""
    rows: Counter = Counter()
    for line in rerun_cli("rrd", "print", str(path)).splitlines():
        m = CHUNK_LINE.match(line)
        if m:
            for archetype in {c.split(":")[0] for c in m.group(3).split()}:
                rows[(m.group(2), archetype)] += int(m.group(1))
    return rows


def rrd_rows(path: Path) -> Counter:
    """Rows per (entity, archetype), read with the SDK (no subprocess)."""
    from rerun.chunk import RrdReader

    rows: Counter = Counter()
    for chunk in RrdReader(path).stream():
        names = chunk.to_record_batch().schema.names
        for archetype in {n.split(":")[0] for n in names if ":" in n}:
            rows[(chunk.entity_path, archetype)] += chunk.num_rows
    return rows


def rrd_by_episode(path: Path, entity: str, column: str) -> dict[int, list[tuple[int, list]]]:
    """{episode: [(step, value), ...]} of one column, steps ascending."""
    from rerun.chunk import RrdReader

    out: dict[int, list] = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity:
            b = chunk.to_record_batch()
            if column in b.schema.names:
                for e, s, v in zip(b.column("episode").to_pylist(), b.column("step").to_pylist(),
                                   b.column(column).to_pylist(), strict=True):
                    out.setdefault(e, []).append((s, v))
    return {e: sorted(v, key=lambda sv: sv[0]) for e, v in out.items()}
