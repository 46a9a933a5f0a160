"""Timing helpers shared by the benchmark scripts (``python benchmarks/bench_X.py`` puts
this folder on ``sys.path``). Every benchmark reports its figure beside a reference measured
in the same run; these helpers only take the clock."""
from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class Timing:
    """Best and median wall time over the rounds, best CPU time of this process (s), and the
    last round's return value."""
    wall: float
    median: float
    cpu: float
    out: Any = None


def best_of(fn: Callable[[], Any], repeat: int) -> Timing:
    """Run ``fn`` ``repeat`` times (at least once) and keep the best wall and CPU times."""
    walls, cpus, out = [], [], None
    for _ in range(max(1, int(repeat))):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return Timing(min(walls), float(np.median(walls)), min(cpus), out)


def fresh(cmd: list[str], env: dict | None = None, check: bool = True) -> float:
    """Wall time of ``python -m rins_cal.cli *cmd`` as a fresh process; a non-zero exit
    stops the benchmark with the command's stderr when ``check``."""
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "rins_cal.cli", *cmd], env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if check and r.returncode != 0:
        raise SystemExit(f"rins-cal {' '.join(cmd)} failed (exit {r.returncode}):\n{r.stderr}")
    return dt
