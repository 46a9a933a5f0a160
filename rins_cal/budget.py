"""The 100 h error budget: each error source alone, and all together, two ways.

For a scenario (default the shipped ``jo2023`` preset: the paper's Tables 3 and 4) this
computes the TRMS horizontal position error (SPEC: the root of the time mean of
dN^2 + dE^2 over the run; over a Monte Carlo the root of the mean over runs of each
run's mean square) of every error source of the paper's Table 5 alone, and of all
sources together:

* **Monte Carlo**: ``runs`` seeded realisations (run ``r`` of seed ``s`` draws its
  errors from :func:`rins_cal.sensors.run_rng`), propagated by the linear error engine
  (:class:`rins_cal.linear.LinearEngine`). The runs are independent Dask tasks of
  ``runs_per_task`` runs each (fixed, so the numbers never depend on the number of
  workers); their partial sums are combined in run order.
* **Covariance**: the exact second moment. With ``S = E[theta theta^T]`` the second
  moment of the 45 constant parameters (the prior covariance of the error table, plus
  ``mu mu^T`` for errors the scenario fixes) and the engine's exact
  ``M = (1/T) Int H^T H dt``, the mean square is ``trace(S M)`` plus the white-noise
  part; the engine's :meth:`~rins_cal.linear.LinearEngine.covariance` returns it and
  the sigma histories.

**MC statistical error.** Each run gives a mean square ``q_r = TRMS_r^2``. The MC mean
square ``Q = mean(q_r)`` has standard error ``s_Q = std(q_r, ddof=1) / sqrt(runs)``
and, to first order (delta method), ``TRMS_MC = sqrt(Q)`` has standard error
``s_Q / (2 TRMS_MC)``. This is the ``trms_mc_stderr`` reported with every row; the
covariance value is the exact expectation of ``Q``, so the two agree within a few
standard errors.

**Weights.** The paper's "weight [%]" of Table 5 is each row's share of the *sum of the
rows' TRMS* (its own numbers: 5.7 / 11.93 = 47.8 %, printed 47.7; 3.8 / 11.93 = 31.8 %;
the column is truncated, not rounded, see :func:`paper_weight_check`). We report that
(``weight_pct``) and the share of the sum of TRMS^2 (``variance_pct``), the one that
adds up physically: for independent sources the mean squares add, so the "all" row's
TRMS^2 is the sum of the rows' TRMS^2 (exactly, for the covariance values).
Both use the covariance TRMS (the Monte Carlo one when no covariance exists).

**After calibration / alignment.** Given the 45x45 covariance of the parameters left
after a calibration (and/or new initial-attitude sigmas after an alignment), a second
section of rows repeats the sources whose covariance changed, and "all", with the
constant errors drawn from ``N(0, P)`` (one random stream per run) and propagated by
the engine's sensitivities ``H`` (exact: the model is linear in them); the white noise
is the engine's own Monte Carlo.
"""
from __future__ import annotations

import csv
import hashlib
import importlib
import importlib.util
import io
import json
import math
import os
import shutil
import threading
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from . import __version__, units
from .config import InputError
from .outputs import atomic_write, json_text
from .scenario import Scenario
from .linear import second_moment
from . import sources as _src
from .sensors import (N_PARAMS, PARAM_BLOCKS, SOURCE_BLOCKS, SOURCES, ErrorTable, from_vector,
                      repeatability_covariance, run_rng)
from .linear.engine import NOISE_STREAM

__all__ = [
    "PAPER_TABLE5", "PAPER_TABLE6", "PAPER_TABLE7", "PAPER_SWEEPS", "SOURCE_INFO", "BUDGET_SOURCES",
    "Case", "Curves", "RowResult", "Budget", "SweepPoint", "Sweep", "ResultCache",
    "budget_cases", "evaluate", "run_budget", "sweep_cases", "run_sweep",
    "restrict_to", "paper_weights", "paper_weight_check", "magnitude", "magnitude_text",
    "load_param_cov", "init_attitude_cov", "scenario_summary", "engine_for", "set_magnitude", "ALL", "EngineStore",
]

# ---------------------------------------------------------------- the paper's numbers
#: Reference data, Jo & Park 2023, Table 5: (row label, TRMS [NM], weight [%]), one
#: source at a time, 100 h, 50 Monte Carlo runs, the errors of its Table 4. These are the
#: paper's printed values, shown beside ours; nothing is fitted to them.
PAPER_TABLE5: dict[str, tuple[str, float, float]] = {
    "gyro_bias": ("Gyro constant bias", 0.07, 0.58),
    "gyro_scale_factor": ("Gyro scale factor error", 0.35, 2.9),
    "gyro_misalignment": ("Gyro installation error", 0.12, 1.0),
    "gyro_random_walk": ("Gyro random walk", 1.5, 12.5),
    "thermal_gradient": ("Temperature gradient error", 0.29, 2.4),
    "geomagnetic": ("Geomagnetic field error", 5.7, 47.7),
    "accel_bias": ("Acceleration constant bias", 0.051, 0.42),
    "accel_scale_factor": ("Acceleration scale factor error", 6.1e-5, 0.0),
    "accel_misalignment": ("Acceleration installation error", 0.05, 0.41),
    "initial_attitude": ("Initial attitude error", 3.8, 31.8),
}
#: Jo & Park 2023, Table 6: thermal-gradient magnitude [deg/h/g] -> TRMS [NM]
PAPER_TABLE6: tuple[tuple[float, float], ...] = ((0.01, 0.29), (0.1, 2.9))
#: Jo & Park 2023, Table 7: geomagnetic sensitivity [deg/h/G] -> TRMS [NM]
PAPER_TABLE7: tuple[tuple[float, float], ...] = ((0.005, 5.7), (0.01, 11.47))
#: the paper's sweeps, by source, values in the source's display unit
PAPER_SWEEPS = {"thermal_gradient": PAPER_TABLE6, "geomagnetic": PAPER_TABLE7}


#: how each source is named and shown: its declaration (:mod:`rins_cal.sources`) has
#: ``label``, ``fields`` (of :class:`ErrorTable`, the first its magnitude) and ``unit``
SOURCE_INFO = _src.SOURCE
#: every source a budget row can be made of, in row order (the paper's ten first)
BUDGET_SOURCES = tuple(s.name for s in _src.REGISTRY)
ALL = "all"


def magnitude(table: ErrorTable, source: str) -> float:
    """The magnitude of ``source`` in ``table`` in its display unit (initial attitude: the tilt)."""
    info = SOURCE_INFO[source]
    return getattr(table, info.fields[0]) / info.factor


def magnitude_text(table: ErrorTable, source: str) -> str:
    info = SOURCE_INFO.get(source)
    if info is None:
        return ""
    keys = info.magnitude_keys
    if len({k.unit for k in keys}) == 1:
        vals = [getattr(table, k.field) / info.factor for k in keys]
        text = "/".join(f"{v:.4g}" for v in vals) + f" {info.unit}"
    else:
        text = ", ".join(f"{getattr(table, k.field) / units.UNITS[k.unit]:.4g} {k.unit}" for k in keys)
    if source == "initial_attitude":
        text += " (tilt/heading)"
    if info.kind == "process":
        text += "".join(f", {k.key.replace('_', ' ')} {getattr(table, k.field) / units.UNITS[k.unit]:.4g} {k.unit}"
                        for k in info.keys if k.check == "time")
    fixed = [f for f in info.fields if f in table.fixed]
    if fixed:
        text += " (fixed per axis)"
    return text


def paper_weights(trms: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """(share of the sum of TRMS, share of the sum of TRMS^2), in %."""
    t = np.asarray(trms, dtype=float)
    s1, s2 = t.sum(), (t ** 2).sum()
    w1 = 100.0 * t / s1 if s1 > 0 else np.zeros_like(t)
    w2 = 100.0 * t ** 2 / s2 if s2 > 0 else np.zeros_like(t)
    return w1, w2


def _decimals(x: float) -> int:
    """Digits after the point with which a value is printed in the paper (1.0 -> 0)."""
    text = repr(float(x))
    return 0 if text.endswith(".0") else len(text.split(".")[1])


def paper_weight_check() -> dict:
    """Which definition reproduces the paper's weight column from its TRMS column.

    Returns, for each definition, the largest difference (percentage points) between the
    paper's printed weight and the weight computed from its printed TRMS, rounded and
    truncated to the printed digits."""
    names = list(PAPER_TABLE5)
    tr = [PAPER_TABLE5[n][1] for n in names]
    printed = np.array([PAPER_TABLE5[n][2] for n in names])
    dec = np.array([_decimals(p) for p in printed])
    out = {}
    for key, w in zip(("sum_of_trms", "sum_of_trms_squared"), paper_weights(tr)):
        trunc = np.array([math.floor(x * 10 ** d + 1e-9) / 10 ** d for x, d in zip(w, dec)])
        out[key] = {"computed": w.tolist(), "max_abs_diff": float(np.max(np.abs(w - printed))),
                    "max_abs_diff_truncated": float(np.max(np.abs(trunc - printed)))}
    return out


# ---------------------------------------------------------------- covariance helpers
def _source_indices(source: str) -> np.ndarray:
    if source == ALL:
        return np.arange(N_PARAMS)
    blocks = SOURCE_BLOCKS.get(source, ())
    idx = [np.arange(PARAM_BLOCKS[b].start, PARAM_BLOCKS[b].stop) for b in blocks]
    return np.concatenate(idx) if idx else np.zeros(0, dtype=int)


def restrict_to(cov: np.ndarray, source: str) -> np.ndarray:
    """``cov`` with every entry outside the source's parameter blocks set to zero."""
    idx = _source_indices(source)
    out = np.zeros_like(cov)
    out[np.ix_(idx, idx)] = cov[np.ix_(idx, idx)]
    return out


def init_attitude_cov(sigmas_mil: Sequence[float]) -> np.ndarray:
    """diag(sigma_E^2, sigma_N^2, sigma_U^2), rad^2, from sigmas in (NATO) mil."""
    s = np.asarray(sigmas_mil, dtype=float)
    if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise InputError(f"initial attitude sigmas must be three non-negative numbers, got {sigmas_mil!r}",
                         key="--init-attitude", fix="write e.g. --init-attitude 0.05,0.05,0.1 (mil: E, N, U)")
    return np.diag((s * units.MIL) ** 2)


def _check_cov(p, source, what="param_cov") -> np.ndarray:
    try:
        p = np.asarray(p, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{what} is not a matrix of numbers", source=source, key=what) from None
    if p.shape != (N_PARAMS, N_PARAMS):
        raise InputError(f"{what} has shape {p.shape}, expected ({N_PARAMS}, {N_PARAMS}) in the layout of "
                         "rins_cal.sensors.PARAM_BLOCKS", source=source, key=what)
    if not np.all(np.isfinite(p)):
        raise InputError(f"{what} contains NaN or infinite values", source=source, key=what)
    scale = np.sqrt(np.outer(np.abs(np.diag(p)), np.abs(np.diag(p)))) + 1e-300
    if np.max(np.abs(p - p.T) / scale) > 1e-6:
        raise InputError(f"{what} is not symmetric", source=source, key=what, fix="symmetrise it: (P + P^T) / 2")
    p = 0.5 * (p + p.T)
    d = np.sqrt(np.abs(np.diag(p)))
    dinv = np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), 0.0)
    lam = np.linalg.eigvalsh(p * np.outer(dinv, dinv)) if np.any(d > 0) else np.zeros(1)
    if np.any(np.diag(p) < 0) or lam.min() < -1e-8:
        raise InputError(f"{what} is not positive semi-definite (smallest eigenvalue of the correlation "
                         f"matrix {lam.min():.3g})", source=source, key=what)
    return p


def load_param_cov(path: str | Path, prior: np.ndarray) -> tuple[np.ndarray, str]:
    """The covariance (45, 45, SI) of the errors left after a calibration, and a description.

    Reads a calibration file through ``rins_cal.fit.load_calibration(path)
    .residual_covariance(prior)`` when that module exists; otherwise, or for a plain JSON
    file, a JSON object with ``"param_cov"``: a 45x45 list of lists in SI units and the
    layout of :data:`rins_cal.sensors.PARAM_BLOCKS` (optional ``"description"``)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("calibration file not found", source=path, key="--calibration",
                         fix="give a file written by rins-cal fit, or a JSON file with a 45x45 'param_cov'")
    data = None
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"not valid JSON ({exc})", source=path, key="--calibration") from None
    if isinstance(data, dict) and "param_cov" in data:
        return _check_cov(data["param_cov"], path), str(data.get("description", f"param_cov from {path.name}"))
    try:
        fit = importlib.import_module("rins_cal.fit")
    except ImportError:
        raise InputError("not a JSON file with a 'param_cov' matrix, and this rins-cal has no calibration "
                         "reader (rins_cal.fit)", source=path, key="--calibration",
                         fix='give {"param_cov": [[...45 numbers...], ...45 rows]} in SI units') from None
    cal = fit.load_calibration(path)
    return _check_cov(cal.residual_covariance(prior), path, "residual_covariance"), f"calibration {path.name}"


# ---------------------------------------------------------------- cases and results
@dataclass
class Case:
    """One row to compute: a source (or ``"all"``) of an error table on a scenario.

    ``param_cov`` given: the constant errors are drawn from ``N(0, param_cov)`` instead of
    the table, and only the table's noise densities are used."""

    name: str
    scenario: Scenario
    table: ErrorTable
    section: str = "scenario"
    param_cov: np.ndarray | None = None
    label: str = ""
    params: dict = field(default_factory=dict)

    @property
    def noise_table(self) -> ErrorTable:
        """The table's white noise and processes only (no constant errors)."""
        return self.table.only(*(s.name for s in _src.REGISTRY if s.kind != "constant"))

    def moment(self) -> np.ndarray:
        """E[theta theta^T] of this row's constant errors."""
        return self.param_cov if self.param_cov is not None else second_moment(self.table)


@dataclass
class Curves:
    """Histories for the figures, metres, on the engine's output times ``t`` (s): Monte
    Carlo mean and standard deviation over runs of north and east error, the RMS over
    runs of the horizontal error, and the covariance sigmas (RMS) of north and east."""

    t: np.ndarray
    mean_n: np.ndarray
    mean_e: np.ndarray
    std_n: np.ndarray
    std_e: np.ndarray
    rms_h: np.ndarray
    sigma_n: np.ndarray
    sigma_e: np.ndarray

    @property
    def sigma_h(self) -> np.ndarray:
        return np.sqrt(self.sigma_n ** 2 + self.sigma_e ** 2)


@dataclass
class RowResult:
    """One budget row. TRMS in metres; ``run_trms`` per Monte Carlo run."""

    name: str
    section: str
    label: str
    magnitude: str
    runs: int
    seed: int
    trms_mc: float
    trms_mc_stderr: float
    trms_cov: float
    run_trms: np.ndarray
    curves: Curves
    elapsed: float = 0.0
    cached: bool = False
    params: dict = field(default_factory=dict)
    paper: float | None = None            # NM
    paper_weight: float | None = None     # %
    weight_pct: float | None = None
    variance_pct: float | None = None

    @property
    def trms(self) -> float:
        """The reference value of the row: covariance if available, else Monte Carlo."""
        return self.trms_cov if np.isfinite(self.trms_cov) else self.trms_mc

    @property
    def z(self) -> float:
        """(MC - covariance) / MC standard error."""
        if not (np.isfinite(self.trms_cov) and self.trms_mc_stderr > 0):
            return float("nan")
        return (self.trms_mc - self.trms_cov) / self.trms_mc_stderr

    def to_dict(self) -> dict:
        nm = units.NM
        d = {"section": self.section, "name": self.name, "label": self.label, "magnitude": self.magnitude,
             "trms_mc_nm": self.trms_mc / nm, "trms_mc_stderr_nm": self.trms_mc_stderr / nm,
             "trms_cov_nm": _json_num(self.trms_cov / nm), "z_mc_vs_cov": _json_num(self.z),
             "weight_pct": self.weight_pct, "variance_pct": self.variance_pct,
             "paper_trms_nm": self.paper, "paper_weight_pct": self.paper_weight,
             "ratio_to_paper": _json_num(self.trms / nm / self.paper) if self.paper else None,
             "runs": self.runs, "seed": self.seed, "elapsed_s": round(self.elapsed, 4), "cached": self.cached}
        d.update(self.params)
        return d


def _json_num(x):
    x = float(x)
    return x if math.isfinite(x) else None


# ---------------------------------------------------------------- engine (per process)
_ENGINES: dict = {}
_ENGINES_LOCK = threading.Lock()


def _default_factory():
    from .linear import LinearEngine
    return LinearEngine


def _scenario_key(sc: Scenario) -> dict:
    """Everything of a scenario the engine's histories depend on (not the magnitudes)."""
    s = sc.scheme
    return {"site": [sc.site.lat, sc.site.lon, sc.site.alt], "date": sc.date.isoformat(),
            "duration": sc.duration, "rate_hz": sc.rate_hz, "mat_nb": np.asarray(sc.mat_nb).tolist(),
            "scheme": {"frame": s.frame, "start_stop": s.start_stop, "closed": s.closed,
                       "turns": [[t.axis, t.angle, t.rate, t.stop] for t in s.turns]},
            "thermal_tau": sc.errors.thermal_tau, "thermal_reading": sc.errors.thermal_reading}


def _table_key(t: ErrorTable) -> dict:
    d = {}
    for f in fields(t):
        v = getattr(t, f.name)
        d[f.name] = {k: np.asarray(x).tolist() for k, x in sorted(v.items())} if f.name == "fixed" else v
    return d


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


class _EngineSlot:
    """An engine shared by the threads of a process; its first sensitivity computation for
    a thermal time constant is serialised so that concurrent tasks do not repeat it."""

    def __init__(self, engine):
        self.engine = engine
        self.lock = threading.Lock()

    def sensitivity(self, thermal_tau: float):
        with self.lock:
            return self.engine.sensitivity(thermal_tau)


def engine_for(scenario: Scenario, output_step: float = 60.0, factory=None):
    """The (shared, cached) linear engine of a scenario in this process."""
    return _engine(scenario, output_step, factory).engine


#: id(scenario) -> (scenario, digest) of the cases of the running :func:`evaluate` (filled
#: and emptied by it, so a scenario changed in place between two budgets is never stale)
_DIGESTS: dict = {}


def _scenario_digest(scenario: Scenario) -> str:
    """The digest of :func:`_scenario_key` (in a thread pool: computed once per budget, not
    for each of its tasks)."""
    hit = _DIGESTS.get(id(scenario))
    if hit is not None and hit[0] is scenario:
        return hit[1]
    return _digest(_scenario_key(scenario))


def _engine(scenario: Scenario, output_step: float, factory=None, store: Path | None = None) -> _EngineSlot:
    """The engine of a scenario, built once per process (and per worker process); with
    ``store`` (a folder) what the engine computes from its inputs alone is kept there
    (:class:`EngineStore`) and read back by the next command."""
    factory = factory or _default_factory()
    key = (factory.__module__, factory.__qualname__, output_step, _scenario_digest(scenario))
    with _ENGINES_LOCK:
        slot = _ENGINES.get(key)
        if slot is None:
            if len(_ENGINES) > 16:
                _ENGINES.clear()
            eng = factory(scenario, output_step=output_step)
            if store is not None and hasattr(eng, "store"):
                eng.store = EngineStore(Path(store) / _digest([_code_digest(), list(key)])[:24])
            slot = _ENGINES[key] = _EngineSlot(eng)
        elif store is not None and getattr(slot.engine, "store", False) is None:
            slot.engine.store = EngineStore(Path(store) / _digest([_code_digest(), list(key)])[:24])
        return slot


# ---------------------------------------------------------------- tasks
@dataclass
class _MCPart:
    """Partial sums of a block of runs (Chan et al. combination of means and M2)."""

    first_run: int
    count: int
    t: np.ndarray
    mean_n: np.ndarray
    mean_e: np.ndarray
    m2_n: np.ndarray
    m2_e: np.ndarray
    mean_h2: np.ndarray
    run_trms: np.ndarray


def _param_draws(cov: np.ndarray, seed: int, first_run: int, n: int) -> np.ndarray:
    """(n, 45) draws of N(0, cov), one independent stream per run (stream 90)."""
    lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
    root = vec * np.sqrt(np.clip(lam, 0.0, None))
    z = np.stack([run_rng(seed, r, 90).standard_normal(N_PARAMS) for r in range(first_run, first_run + n)])
    return z @ root.T


def _mc_task(case: Case, first_run: int, n: int, seed: int, output_step: float, factory=None,
             store: Path | None = None) -> _MCPart:
    slot = _engine(case.scenario, output_step, factory, store)
    eng = slot.engine
    if case.param_cov is None:
        slot.sensitivity(case.table.thermal_tau)
        res = eng.monte_carlo(case.table, n, seed, first_run=first_run)
        t, north, east = np.asarray(res.t), np.asarray(res.north), np.asarray(res.east)
        run_trms = np.asarray(res.trms, dtype=float)
    else:
        # constants from N(0, param_cov), white noise from the run's own noise stream, each
        # run through the engine's public run() (exact mean square of the constant part)
        slot.sensitivity(case.table.thermal_tau)
        theta = _param_draws(case.param_cov, seed, first_run, n)
        nt = case.noise_table
        noisy = nt.gyro_arw > 0 or nt.accel_vrw > 0 or bool(nt.processes())
        proc = {f: getattr(nt, f) for f in ("gyro_bi_sigma", "gyro_bi_tau", "gyro_rrw", "accel_bi_sigma",
                                             "accel_bi_tau", "accel_rrw", "gyro_quantum", "accel_quantum")}
        hist = [eng.run(replace(from_vector(th, gyro_arw=nt.gyro_arw, accel_vrw=nt.accel_vrw,
                                            thermal_tau=nt.thermal_tau), **proc),
                        rng=run_rng(seed, r, NOISE_STREAM) if noisy else None)
                for r, th in zip(range(first_run, first_run + n), theta)]
        t = np.asarray(eng.t)
        north = np.array([h.north for h in hist])
        east = np.array([h.east for h in hist])
        run_trms = np.array([h.trms for h in hist], dtype=float)
    mean_n, mean_e = north.mean(axis=0), east.mean(axis=0)
    return _MCPart(first_run, n, t, mean_n, mean_e, ((north - mean_n) ** 2).sum(axis=0),
                   ((east - mean_e) ** 2).sum(axis=0), (north ** 2 + east ** 2).mean(axis=0), run_trms)


def _cov_task(case: Case, output_step: float, factory=None, store: Path | None = None):
    slot = _engine(case.scenario, output_step, factory, store)
    tab = case.table
    slot.sensitivity(tab.thermal_tau)
    res = slot.engine.covariance(tab, param_cov=case.moment(), gyro_arw=tab.gyro_arw, accel_vrw=tab.accel_vrw,
                                 **({"procs": tab.processes()} if tab.processes() else {}))
    return np.asarray(res.t), np.asarray(res.sigma_north), np.asarray(res.sigma_east), float(res.trms)


def _combine(parts: list[_MCPart]) -> _MCPart:
    parts = sorted(parts, key=lambda p: p.first_run)
    acc = parts[0]
    for p in parts[1:]:
        n = acc.count + p.count
        dn, de = p.mean_n - acc.mean_n, p.mean_e - acc.mean_e
        w = acc.count * p.count / n
        acc = _MCPart(acc.first_run, n, acc.t,
                      acc.mean_n + dn * p.count / n, acc.mean_e + de * p.count / n,
                      acc.m2_n + p.m2_n + dn ** 2 * w, acc.m2_e + p.m2_e + de ** 2 * w,
                      (acc.mean_h2 * acc.count + p.mean_h2 * p.count) / n,
                      np.concatenate([acc.run_trms, p.run_trms]))
    return acc


def _mc_stats(run_trms: np.ndarray) -> tuple[float, float]:
    """TRMS of the Monte Carlo and its standard error (delta method, see module doc)."""
    q = np.asarray(run_trms, dtype=float) ** 2
    tr = math.sqrt(q.mean())
    if len(q) < 2 or tr == 0:
        return tr, float("nan") if len(q) < 2 else 0.0
    return tr, float(q.std(ddof=1) / math.sqrt(len(q)) / (2.0 * tr))


# ---------------------------------------------------------------- cache
CACHE_VERSION = 1


_CODE_DIGEST: list = []


def _code_digest() -> str:
    """Digest of the code that makes the numbers (every module of the linear engine too):
    a cached row or engine entry is stale when it changes. Computed once per process."""
    if _CODE_DIGEST:
        return _CODE_DIGEST[0]
    h = hashlib.sha256(f"{__version__}/{CACHE_VERSION}".encode())
    files = []
    for mod in ("rins_cal.budget", "rins_cal.linear", "rins_cal.sensors", "rins_cal.sources", "rins_cal.scheme",
                "rins_cal.earth", "rins_cal.thermal_paper"):
        try:
            spec = importlib.util.find_spec(mod)
        except (ImportError, ValueError):
            spec = None
        if spec is not None and spec.origin and Path(spec.origin).is_file():
            origin = Path(spec.origin)
            files += sorted(origin.parent.glob("*.py")) if origin.name == "__init__.py" else [origin]
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    _CODE_DIGEST.append(h.hexdigest())
    return _CODE_DIGEST[0]


_CURVES = ("t", "mean_n", "mean_e", "std_n", "std_e", "rms_h", "sigma_n", "sigma_e")


def _valid_row_arrays(d: dict) -> bool:
    """A cached row has every member, real and finite, curves of one length, scalars as scalars."""
    try:
        arrs = {k: np.asarray(d[k]) for k in _CURVES + ("trms_cov", "run_trms", "elapsed")}
    except KeyError:
        return False
    if any(a.dtype.kind not in "fiu" or not np.all(np.abs(a) < 1e100) for a in arrs.values()):
        return False
    m = arrs["t"].shape
    return (len(m) == 1 and all(arrs[k].shape == m for k in _CURVES) and arrs["run_trms"].ndim == 1
            and arrs["run_trms"].size >= 1 and arrs["trms_cov"].shape == () and arrs["elapsed"].shape == ())


class EngineStore:
    """What a linear engine computes from its inputs alone (sensitivities H and M, white-noise
    steps and covariances, process models: :attr:`rins_cal.linear.LinearEngine.store`),
    kept as ``.npy`` files in one folder per engine (named by a digest of the scenario's
    engine inputs, the output step and the code), so the next command on the same scenario
    reads them instead of computing them (no matrix exponential, no sweep of the pieces). Written
    atomically, one file an array; an entry that does not load, or loads with the wrong
    shape, is recomputed. Arrays of more than 8 MB are memory-mapped (read-only): the state
    sensitivities only the after-calibration rows read."""

    MAP_BYTES = 8 << 20

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def load(self, name: str) -> dict | None:
        try:
            files = list(self.folder.glob(f"{name}.*.npy"))
            if not files:
                return None
            out = {}
            for f in files:
                a = np.load(f, mmap_mode="r", allow_pickle=False)
                out[f.name[len(name) + 1:-4]] = a.view(np.ndarray) if a.nbytes > self.MAP_BYTES else np.array(a)
            os.utime(self.folder)          # most recently used (for prune)
            return out
        except Exception:  # a damaged entry is recomputed, never trusted
            return None

    def save(self, name: str, arrays: dict) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            for k, a in arrays.items():
                # np.asarray(order="C"), not np.ascontiguousarray: that makes a 0-d array 1-d,
                # and an entry saved with the wrong shape is recomputed by every command
                atomic_write(self.folder / f"{name}.{k}.npy",
                             lambda fh, a=a: np.save(fh, np.asarray(a, order="C"), allow_pickle=False))
        except OSError:  # a full or read-only cache folder: the numbers are computed anyway
            pass

    @staticmethod
    def prune(root: str | Path, keep: int = 6) -> int:
        """Delete all but the ``keep`` most recently used engine folders under ``root``."""
        root = Path(root)
        if not root.is_dir():
            return 0
        dirs = sorted((d for d in root.iterdir() if d.is_dir()), key=lambda d: d.stat().st_mtime)
        old = dirs[:max(0, len(dirs) - keep)]
        for d in old:
            shutil.rmtree(d, ignore_errors=True)
        return len(old)


class ResultCache:
    """Finished rows kept as files in a folder, so an interrupted run can resume.

    One ``.npz`` a row, named ``<section>-<name>-<key>.npz`` where the key is a digest of
    everything the row's numbers depend on (scenario, error table, covariance, runs, seed,
    task size, output step, and the code). A row is reused only under the same key, so a
    cache is never stale; files are written atomically."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self._code = _code_digest()

    @property
    def engines(self) -> Path:
        """Folder of the engines' stores (:class:`EngineStore`), inside the cache folder."""
        return self.folder / "engines"

    def key(self, case: Case, runs: int, seed: int, runs_per_task: int, output_step: float, factory) -> str:
        f = factory or _default_factory()
        obj = {"code": self._code, "engine": f"{f.__module__}.{f.__qualname__}", "scenario": _scenario_key(case.scenario),
               "table": _table_key(case.table), "name": case.name, "runs": runs, "seed": seed,
               "runs_per_task": runs_per_task, "output_step": output_step,
               "param_cov": None if case.param_cov is None else
               hashlib.sha256(np.ascontiguousarray(case.param_cov, dtype=float).tobytes()).hexdigest()}
        return _digest(obj)[:24]

    def path(self, case: Case, key: str) -> Path:
        safe = "".join(c if c.isalnum() or c in "_-" else "_" for c in f"{case.section}-{case.name}")
        return self.folder / f"{safe}-{key}.npz"

    def load(self, case: Case, key: str) -> dict | None:
        p = self.path(case, key)
        if not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
            if str(d.pop("key")) == key and _valid_row_arrays(d):
                return d
        except Exception:  # a damaged cache file is recomputed, never trusted
            pass
        p.unlink(missing_ok=True)          # and removed, so that save() writes the row again
        return None

    def save(self, case: Case, key: str, arrays: dict) -> None:
        """Keep a finished row. An entry already there under the same key holds the same
        numbers (the key covers everything they depend on; :meth:`load` removes one that is
        damaged): it is only marked as used (for :meth:`prune`), not written again (each
        atomic write, with its fsync and rename, cost a fresh budget about 30 ms a row on
        the project's machine)."""
        p = self.path(case, key)
        if p.is_file():
            try:
                os.utime(p)
                return
            except OSError:
                pass
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write(p, lambda fh: np.savez(fh, key=np.array(key), **arrays))

    def prune(self, max_files: int = 2000) -> int:
        """Delete the oldest entries beyond ``max_files``; returns how many were deleted."""
        if not self.folder.is_dir():
            return 0
        files = sorted(self.folder.glob("*.npz"), key=lambda p: p.stat().st_mtime)
        old = files[:max(0, len(files) - max_files)]
        for p in old:
            p.unlink(missing_ok=True)
        return len(old) + EngineStore.prune(self.engines)


# ---------------------------------------------------------------- evaluation
def evaluate(cases: Sequence[Case], *, runs: int, seed: int, runner=None, runs_per_task: int = 10,
             output_step: float = 60.0, cache: ResultCache | None = None, resume: bool = False,
             progress: Callable[[float, float], None] | None = None,
             on_row: Callable[[int, RowResult], None] | None = None, factory=None) -> list[RowResult]:
    """Compute every case (Monte Carlo and covariance) and return the rows in case order.

    Tasks run on ``runner`` (a :class:`rins_cal.parallel.TaskRunner`, default in-process).
    A finished row is saved in ``cache`` at once; with ``resume`` the rows already in the
    cache under the same inputs are reused instead of recomputed. ``on_row(i, row)`` is
    called as each row completes."""
    from .parallel import TaskRunner

    if runs < 1:
        raise InputError(f"runs must be at least 1, got {runs}", key="--runs")
    if runs_per_task < 1:
        raise InputError(f"runs per task must be at least 1, got {runs_per_task}", key="--runs-per-task")
    rows: list[RowResult | None] = [None] * len(cases)
    keys = [cache.key(c, runs, seed, runs_per_task, output_step, factory) if cache else "" for c in cases]
    todo = []
    for i, c in enumerate(cases):
        d = cache.load(c, keys[i]) if (cache and resume) else None
        if d is not None:
            rows[i] = _row_from_arrays(c, d, runs, seed, cached=True)
            if on_row:
                on_row(i, rows[i])
        else:
            todo.append(i)
    own = runner is None
    runner = runner or TaskRunner("sync")
    # the engines keep what depends on the scenario alone in the cache (not on a remote
    # cluster: its workers' file systems are their own)
    store = cache.engines if cache is not None and not getattr(runner, "is_remote", False) else None
    tasks, owner = [], []
    for i in todo:
        c = cases[i]
        for r0 in range(0, runs, runs_per_task):
            tasks.append((_mc_task, (c, r0, min(runs_per_task, runs - r0), seed, output_step, factory, store)))
            owner.append(i)
        tasks.append((_cov_task, (c, output_step, factory, store)))
        owner.append(i)
    forks = bool(getattr(runner, "forks", False)) and bool(tasks)
    need = {i: sum(1 for o in owner if o == i) for i in todo}
    got: dict[int, list] = {i: [] for i in todo}
    t_start = {i: time.perf_counter() for i in todo}
    done = 0
    total = len(tasks)
    if progress and total:
        progress(0, total)
    ctx = runner if own else _nullctx(runner)
    global _CLIENT_PROCESS
    was, _CLIENT_PROCESS = _CLIENT_PROCESS, True
    memo = {id(c.scenario): (c.scenario, _digest(_scenario_key(c.scenario))) for c in cases}
    _DIGESTS.update(memo)
    try:
        with ctx, _blas_single_thread():
            if forks:
                # every engine and sensitivity built before the workers are forked: they inherit them
                _warm([cases[i] for i in todo], output_step, factory, store)
            tasks, owner, here = _kernel_tasks_first(tasks, owner, cases, runs, output_step, factory, store, forks)
            for k, result in runner.run(_call, tasks, **({"here": here} if isinstance(runner, TaskRunner) else {})):
                i = owner[k]
                got[i].append(result)
                done += 1
                if progress:
                    progress(done, total)
                if len(got[i]) == need[i]:
                    arrays = _reduce(got.pop(i), time.perf_counter() - t_start[i])
                    if cache:
                        cache.save(cases[i], keys[i], arrays)
                    rows[i] = _row_from_arrays(cases[i], arrays, runs, seed, cached=False)
                    if on_row:
                        on_row(i, rows[i])
    finally:
        _CLIENT_PROCESS = was
        for k in memo:
            _DIGESTS.pop(k, None)
    return rows  # type: ignore[return-value]


def _uses_kernels(case: Case, engine=None) -> bool:
    """Whether the case's Monte Carlo calls a compiled (numba) kernel: it samples processes,
    or white noise on an engine that needs the compiled kernel for it (an irregular output
    grid, :attr:`rins_cal.linear.LinearEngine.compiled_noise`; unknown engine: assumed)."""
    t = case.noise_table if case.param_cov is not None else case.table
    if t.processes():
        return True
    return (t.gyro_arw > 0 or t.accel_vrw > 0) and bool(getattr(engine, "compiled_noise", True))


#: Monte Carlo runs calling compiled kernels up to which a budget on forked workers runs
#: them in its own process (numba imported and set up once, about a second on the 2-core
#: machine, while the workers run the other tasks); beyond, the kernels are set up before
#: the fork (the workers inherit them) and the tasks are shared. Changes no number, only
#: where tasks run.
_KERNEL_RUNS_HERE = 250


def _kernel_tasks_first(tasks: list, owner: list, cases: Sequence[Case], runs: int, output_step: float, factory,
                        store, forks: bool) -> tuple[list, list, int]:
    """The tasks that call compiled kernels first (the order changes no number), and how
    many of them this process keeps (``here``) with forked workers, whose engines are built
    by then (:func:`_warm`); when they are many, their kernels are set up before the fork
    instead. The default budget on a stored engine calls none (its white noise is numpy)."""
    engines = {i: (_engine(cases[i].scenario, output_step, factory, store).engine if forks else None)
               for i in set(owner)}
    first = [k for k in range(len(tasks)) if _uses_kernels(cases[owner[k]], engines[owner[k]])]
    order = first + sorted(set(range(len(tasks))) - set(first))
    tasks, owner = [tasks[k] for k in order], [owner[k] for k in order]
    kernel_runs = runs * len({owner[k] for k in range(len(first))})
    here = len(first) if kernel_runs <= _KERNEL_RUNS_HERE else 0
    if forks and first and not here:
        _warm_kernels([cases[i] for i in dict.fromkeys(owner[:len(first)])], output_step, factory, store)
    return tasks, owner, here


def _warm(cases: Sequence[Case], output_step: float, factory, store=None) -> None:
    """Before workers are forked (:attr:`rins_cal.parallel.TaskRunner.forks`): build every
    engine and sensitivity the cases need, the noise and process models and their
    covariances (read from the engine store when it has them), so each worker inherits them
    instead of repeating the work. Changes no number."""
    noise, procs = set(), set()
    for c in cases:
        slot = _engine(c.scenario, output_step, factory, store)
        slot.sensitivity(c.table.thermal_tau)
        eng, tab = slot.engine, c.table
        if not hasattr(eng, "_noise_steps"):          # another engine factory (tests): nothing more to warm
            continue
        if (tab.gyro_arw > 0 or tab.accel_vrw > 0) and (id(eng), tab.gyro_arw, tab.accel_vrw) not in noise:
            noise.add((id(eng), tab.gyro_arw, tab.accel_vrw))
            eng._noise_steps(tab.gyro_arw, tab.accel_vrw)
            eng.noise(tab.gyro_arw, tab.accel_vrw)      # the covariance rows' (a compiled recursion)
        p = tab.processes()
        if p and (id(eng), p) not in procs:
            procs.add((id(eng), p))
            eng.process_model(p)._output_steps()
            eng.process_covariance(p)


def _warm_kernels(cases: Sequence[Case], output_step: float, factory, store=None) -> None:
    """Call the compiled kernels the cases' Monte Carlo needs once (numba's import and
    set-up, inherited by workers forked afterwards); the paths drawn are thrown away."""
    for c in cases:
        eng, tab = _engine(c.scenario, output_step, factory, store).engine, c.table
        if not hasattr(eng, "_noise_steps"):
            continue
        if (tab.gyro_arw > 0 or tab.accel_vrw > 0) and getattr(eng, "compiled_noise", True):
            eng._noise_paths(tab.gyro_arw, tab.accel_vrw, [np.random.default_rng(0)])
        if tab.processes():
            eng.process_model(tab.processes()).paths([np.random.default_rng(0)])


class _nullctx:
    def __init__(self, obj):
        self.obj = obj

    def __enter__(self):
        return self.obj

    def __exit__(self, *exc):
        return None


def _call(fn, args):
    if not _CLIENT_PROCESS:
        _limit_blas_in_worker()
    return fn(*args)


# BLAS runs single-threaded under the budget: the parallelism is the Dask tasks. On the
# project's 2-core machine OpenBLAS's own 2 threads per task oversubscribed the cores
# (the default budget took 6-10 s instead of 4-6 s, see docs/budget.md).
_CLIENT_PROCESS = False
_WORKER_LIMITED = False


def _blas_single_thread():
    """Context manager limiting BLAS to one thread in this process (restored on exit)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        return _nullctx(None)
    return threadpool_limits(limits=1, user_api="blas")


def _limit_blas_in_worker():
    """In a worker process (not the one that runs :func:`evaluate`), once and for good."""
    global _WORKER_LIMITED
    if not _WORKER_LIMITED:
        _WORKER_LIMITED = True
        try:
            from threadpoolctl import threadpool_limits
            threadpool_limits(limits=1, user_api="blas")
        except ImportError:  # pragma: no cover
            pass


def _reduce(results: list, elapsed: float) -> dict:
    parts = [r for r in results if isinstance(r, _MCPart)]
    cov = [r for r in results if not isinstance(r, _MCPart)]
    mc = _combine(parts)
    t_c, sn, se, trms_cov = cov[0]
    n = mc.count
    std_n = np.sqrt(mc.m2_n / max(n - 1, 1))
    std_e = np.sqrt(mc.m2_e / max(n - 1, 1))
    if len(t_c) != len(mc.t) or not np.allclose(t_c, mc.t):
        raise RuntimeError("the engine's Monte Carlo and covariance output times differ")
    return {"t": mc.t, "mean_n": mc.mean_n, "mean_e": mc.mean_e, "std_n": std_n, "std_e": std_e,
            "rms_h": np.sqrt(mc.mean_h2), "sigma_n": sn, "sigma_e": se, "trms_cov": np.array(trms_cov),
            "run_trms": mc.run_trms, "elapsed": np.array(elapsed)}


def _row_from_arrays(case: Case, d: dict, runs: int, seed: int, cached: bool) -> RowResult:
    tr, se = _mc_stats(d["run_trms"])
    curves = Curves(*(np.asarray(d[k]) for k in ("t", "mean_n", "mean_e", "std_n", "std_e", "rms_h",
                                                  "sigma_n", "sigma_e")))
    label = case.label or (SOURCE_INFO[case.name].label if case.name in SOURCE_INFO else "All sources together")
    return RowResult(case.name, case.section, label,
                     magnitude_text(case.table, case.name) if case.param_cov is None else "from covariance",
                     runs, seed, tr, se, float(d["trms_cov"]), np.asarray(d["run_trms"]), curves,
                     float(d["elapsed"]), cached, dict(case.params))


# ---------------------------------------------------------------- the budget
def _check_sources(sources) -> list[str]:
    out = []
    for s in sources:
        if s != ALL and s not in SOURCE_INFO:
            raise InputError(f"unknown error source {s!r}", key="--source",
                             fix=f"use one or more of: {', '.join(BUDGET_SOURCES)}, all")
        if s not in out:
            out.append(s)
    return out


def default_sources(table: ErrorTable) -> list[str]:
    """The rows of a budget of ``table``: the paper's ten, then every other source the
    table has (accelerometer noise, bias instability, quantisation, repeatability), then all."""
    return list(SOURCES) + [s.name for s in _src.REGISTRY if not s.paper and s.active(table)] + [ALL]


def budget_cases(scenario: Scenario, sources: Sequence[str] | None = None, *,
                 after_cov: np.ndarray | None = None) -> list[Case]:
    """The rows of a budget: each source alone and ``"all"`` (default
    :func:`default_sources`), then, if ``after_cov`` is given, the same rows again in
    section ``"after"``: the constant errors a calibration removes drawn from
    ``after_cov`` (45x45, e.g. a calibration's residual covariance), those it cannot
    remove (turn-on repeatability: the mission is another turn-on) from their prior, added
    to it; the noise processes unchanged. So "after" is no longer a lower bound."""
    table = scenario.errors
    if sources is None:
        sources = default_sources(table)
    sources = _check_sources(sources)
    cases = []
    for s in sources:
        cases.append(Case(s, scenario, table if s == ALL else table.only(s), "scenario"))
    if after_cov is not None:
        # the whole budget again (so that its weights add up), every source's constant
        # errors drawn from its block of after_cov; the white noise is unchanged
        rep = repeatability_covariance(table)
        for s in sources:
            tab = table if s == ALL else table.only(s)
            if s == ALL:
                cov = after_cov + rep
            elif SOURCE_INFO[s].calibrated:
                cov = restrict_to(after_cov, s)
            else:
                cov = second_moment(tab)
            cases.append(Case(s, scenario, tab, "after", cov))
    return cases


class _Written:
    """JSON and CSV of a result: one record per row (``_records``), with the scenario."""

    _format = _key = ""

    def to_dict(self) -> dict:
        return {"format": self._format, "version": 1, "scenario": self.summary, "method": METHOD_NOTES,
                "elapsed_s": round(self.elapsed, 3), self._key: self._records()}

    def to_json(self) -> str:
        return json_text(self.to_dict(), indent=2)  # strict JSON: a NaN (e.g. one run has no std error) is null

    def to_csv(self) -> str:
        return _rows_csv(self._records())


@dataclass
class Budget(_Written):
    """The budget rows with the scenario they belong to (see :func:`run_budget`)."""

    rows: list[RowResult]
    summary: dict
    elapsed: float = 0.0

    def __post_init__(self):
        for sec in {r.section for r in self.rows}:
            src = [r for r in self.rows if r.section == sec and r.name != ALL]
            w1, w2 = paper_weights([r.trms for r in src])
            for r, a, b in zip(src, w1, w2):
                r.weight_pct, r.variance_pct = float(a), float(b)
        s = self.summary
        paper_setup = s.get("scheme") in (None, "jo2023-16")
        for r in self.rows:  # the paper's column only beside the scheme the paper ran (16 positions)
            if paper_setup and r.section == "scenario" and r.name in PAPER_TABLE5:
                r.paper, r.paper_weight = PAPER_TABLE5[r.name][1], PAPER_TABLE5[r.name][2]

    def row(self, name: str, section: str = "scenario") -> RowResult:
        for r in self.rows:
            if r.name == name and r.section == section:
                return r
        raise KeyError(f"no row {name!r} in section {section!r}")

    _format, _key = "rins-cal budget", "rows"

    def _records(self) -> list[dict]:
        return [r.to_dict() for r in self.rows]

    def format_table(self) -> str:
        s = self.summary
        head = (f"{s['hours']:g} h error budget: scenario {s['name']}, scheme {s['scheme']}, "
                f"{s['latitude_deg']:.4g} deg N, {s['runs']} Monte Carlo runs (seed {s['seed']})")
        lines = [head, "TRMS of the horizontal position error, NM. MC +- its standard error; cov = exact covariance;",
                 "w% = share of the sum of the rows' TRMS (the paper's weight); var% = share of the sum of TRMS^2.", ""]
        cols = f"{'source':<44}{'MC':>10}{'+-':>9}{'cov':>10}{'w%':>7}{'var%':>7}{'paper':>10}{'paper w%':>9}"
        for sec in dict.fromkeys(r.section for r in self.rows):
            if sec != "scenario":
                lines += ["", s.get("after", "after")] + ([s["after_note"]] if s.get("after_note") else [])
            lines += [cols, "-" * len(cols)]
            for r in (r for r in self.rows if r.section == sec):
                nm = units.NM
                lab = r.label if len(r.label) <= 43 else r.label[:42] + "~"
                lines.append(f"{lab:<44}{_g(r.trms_mc / nm):>10} {_g(r.trms_mc_stderr / nm):>8}"
                             f"{_g(r.trms_cov / nm):>10} {_p(r.weight_pct):>6} {_p(r.variance_pct):>6}"
                             f"{_g(r.paper):>10}{_p(r.paper_weight):>9}")
        return "\n".join(lines) + "\n"


METHOD_NOTES = {
    "trms": "sqrt of the time mean of dN^2 + dE^2 over the run; Monte Carlo: sqrt of the mean over runs",
    "trms_mc_stderr": "delta method: std(run mean squares, ddof=1) / sqrt(runs) / (2 TRMS_MC)",
    "trms_cov": "exact: trace(E[theta theta^T] M) + white-noise mean square, M = (1/T) Int H^T H dt",
    "weight_pct": "100 TRMS_i / sum_j TRMS_j over the section's source rows (the paper's Table 5 definition)",
    "variance_pct": "100 TRMS_i^2 / sum_j TRMS_j^2 (mean squares of independent sources add)",
    "paper": "Jo & Park 2023, Table 5 (reference values, not fitted)",
}


def _g(x) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    return f"{x:.3g}" if 1e-3 <= abs(x) < 1e4 else f"{x:.2e}"


def _p(x) -> str:
    """A percentage for the terminal table (at most 6 characters)."""
    if x is None:
        return "-"
    if x == 0:
        return "0"
    return f"{x:.1f}" if x >= 10 else f"{x:.2f}" if x >= 0.01 else "<0.01"


def _rows_csv(dicts: list[dict]) -> str:
    keys: list[str] = []
    for d in dicts:
        keys += [k for k in d if k not in keys]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for d in dicts:
        w.writerow({k: ("" if d.get(k) is None else d.get(k)) for k in keys})
    return buf.getvalue()


def scenario_summary(sc: Scenario, runs: int, seed: int, output_step: float) -> dict:
    e = sc.errors
    try:
        b = sc.field_n() / units.NT
        field_n = {"E": round(float(b[0]), 1), "N": round(float(b[1]), 1), "U": round(float(b[2]), 1)}
    except Exception:  # pragma: no cover - IGRF unavailable for the date
        field_n = None
    return {"name": sc.name, "scheme": sc.scheme.name, "latitude_deg": math.degrees(sc.site.lat),
            "longitude_deg": math.degrees(sc.site.lon), "height_m": sc.site.alt, "date": sc.date.isoformat(),
            "hours": sc.duration / units.HOUR, "runs": runs, "seed": seed, "output_step_s": output_step,
            "field_n_nT": field_n,
            "errors": {s: magnitude_text(e, s) for s in BUDGET_SOURCES},
            "thermal_time_constant_h": e.thermal_tau / units.HOUR,
            "model": {"thermal_model": e.thermal_model, "cathode_axes": e.cathode,
                      "magnetic_model": e.magnetic_model, "draw": e.draw_mode,
                      "mil": "NATO, 2 pi / 6400 rad"}}


def run_budget(scenario: Scenario, *, sources: Sequence[str] | None = None, runs: int | None = None,
               seed: int | None = None, after_cov: np.ndarray | None = None, after_label: str = "after calibration",
               runner=None, runs_per_task: int = 10, output_step: float = 60.0, cache: ResultCache | None = None,
               resume: bool = False, progress=None, on_row=None, factory=None) -> Budget:
    """The error budget of a scenario (see the module docstring)."""
    runs = scenario.runs if runs is None else runs
    seed = scenario.seed if seed is None else seed
    t0 = time.perf_counter()
    cases = budget_cases(scenario, sources, after_cov=after_cov)
    rows = evaluate(cases, runs=runs, seed=seed, runner=runner, runs_per_task=runs_per_task,
                    output_step=output_step, cache=cache, resume=resume, progress=progress, on_row=on_row,
                    factory=factory)
    summary = scenario_summary(scenario, runs, seed, output_step)
    if after_cov is not None:
        summary["after"] = after_label
        summary["after_note"] = (
            "after = the calibration's residual covariance plus the turn-on repeatability (the mission is "
            "another turn-on): not a lower bound" if np.any(repeatability_covariance(scenario.errors)) else
            "after = the calibration's residual covariance alone: the scenario has no turn-on repeatability, "
            "so this is a lower bound for a later turn-on")
    return Budget(rows, summary, time.perf_counter() - t0)


# ---------------------------------------------------------------- sweeps
@dataclass
class SweepPoint:
    """One point of a sweep: the row and what was varied."""

    row: RowResult
    source: str
    scheme: str
    value: float | None       # magnitude in the source's display unit (None: the table's own)
    unit: str
    paper: float | None = None

    def to_dict(self) -> dict:
        r = self.row
        nm = units.NM
        return {"source": self.source, "scheme": self.scheme, "value": self.value, "unit": self.unit,
                "trms_mc_nm": r.trms_mc / nm, "trms_mc_stderr_nm": r.trms_mc_stderr / nm,
                "trms_cov_nm": _json_num(r.trms_cov / nm), "z_mc_vs_cov": _json_num(r.z),
                "paper_trms_nm": self.paper, "runs": r.runs, "seed": r.seed, "cached": r.cached}


@dataclass
class Sweep(_Written):
    points: list[SweepPoint]
    summary: dict
    elapsed: float = 0.0

    _format, _key = "rins-cal sweep", "points"

    def _records(self) -> list[dict]:
        return [p.to_dict() for p in self.points]

    def format_table(self) -> str:
        s = self.summary
        lines = [f"sweep: scenario {s['name']}, {s['latitude_deg']:.4g} deg N, {s['hours']:g} h, "
                 f"{s['runs']} Monte Carlo runs (seed {s['seed']})", "TRMS of the horizontal position error, NM", ""]
        cols = f"{'source':<22}{'scheme':<16}{'value':>16}{'MC':>10}{'+-':>9}{'cov':>10}{'paper':>9}"
        lines += [cols, "-" * len(cols)]
        for p in self.points:
            v = "table" if p.value is None else f"{p.value:.4g} {p.unit}"
            lines.append(f"{p.source:<22}{p.scheme:<16}{v:>16}{_g(p.row.trms_mc / units.NM):>10}"
                         f"{_g(p.row.trms_mc_stderr / units.NM):>9}{_g(p.row.trms_cov / units.NM):>10}"
                         f"{_g(p.paper):>9}")
        return "\n".join(lines) + "\n"


def set_magnitude(table: ErrorTable, source: str, value: float) -> ErrorTable:
    """The table with ``source``'s magnitude set to ``value`` (display unit); the other
    fields of the source (the heading of the initial attitude) keep their ratio to it."""
    info = SOURCE_INFO[source]
    base = getattr(table, info.fields[0])
    if not np.isfinite(value) or value < 0:
        raise InputError(f"a magnitude must be a non-negative number, got {value}", key="--values")
    if base > 0:
        return table.scaled(source, value * info.factor / base)
    if len(info.fields) > 1:
        raise InputError(f"the table's {source} magnitude is zero, so the ratio of its parts is unknown",
                         key="--values", fix="use a scenario with a non-zero value, or --factors")
    return replace(table, **{info.fields[0]: value * info.factor})


def sweep_cases(scenario: Scenario, sources: Sequence[str], *, values: Sequence[float] | None = None,
                factors: Sequence[float] | None = None, schemes: Sequence | None = None) -> list[Case]:
    """Cases for a sweep: each source alone (or "all") at each value (display unit) or
    factor of its magnitude, on each scheme (``Scheme`` objects; default the scenario's)."""
    if values is not None and factors is not None:
        raise InputError("give --values or --factors, not both", key="--values")
    sources = _check_sources(sources)
    if (values is not None or factors is not None) and ALL in sources:
        raise InputError("a magnitude sweep varies one source; 'all' has no single magnitude", key="--source")
    schemes = list(schemes) if schemes else [scenario.scheme]
    cases = []
    for sch in schemes:
        sc = scenario if sch is scenario.scheme else scenario.with_(scheme=sch)
        for s in sources:
            base = sc.errors if s == ALL else sc.errors.only(s)
            grid: list = [None] if values is None and factors is None else list(values if values is not None
                                                                               else factors)
            for v in grid:
                if v is None:
                    tab, val = base, None
                elif values is not None:
                    tab, val = set_magnitude(base, s, float(v)), float(v)
                else:
                    if not np.isfinite(v) or v < 0:
                        raise InputError(f"a factor must be a non-negative number, got {v}", key="--factors")
                    tab, val = base.scaled(s, float(v)), magnitude(base, s) * float(v)
                cases.append(Case(s, sc, tab, "sweep", params={"scheme": sch.name, "value": val}))
    return cases


def _paper_sweep_value(source: str, value: float | None, scheme_name: str) -> float | None:
    if value is None or scheme_name not in ("jo2023-16",):
        return None
    for v, tr in PAPER_SWEEPS.get(source, ()):
        if math.isclose(v, value, rel_tol=1e-9):
            return tr
    return None


def run_sweep(scenario: Scenario, sources: Sequence[str], *, values=None, factors=None, schemes=None,
              runs: int | None = None, seed: int | None = None, runner=None, runs_per_task: int = 10,
              output_step: float = 60.0, cache: ResultCache | None = None, resume: bool = False,
              progress=None, on_row=None, factory=None) -> Sweep:
    """TRMS of one source (or several) over magnitudes and/or rotation schemes."""
    runs = scenario.runs if runs is None else runs
    seed = scenario.seed if seed is None else seed
    t0 = time.perf_counter()
    cases = sweep_cases(scenario, sources, values=values, factors=factors, schemes=schemes)
    rows = evaluate(cases, runs=runs, seed=seed, runner=runner, runs_per_task=runs_per_task,
                    output_step=output_step, cache=cache, resume=resume, progress=progress, on_row=on_row,
                    factory=factory)
    pts = []
    for c, r in zip(cases, rows):
        unit = SOURCE_INFO[c.name].unit if c.name in SOURCE_INFO else ""
        val = c.params.get("value")
        r.params = {}
        pts.append(SweepPoint(r, c.name, c.params["scheme"], val, unit,
                              _paper_sweep_value(c.name, val, c.params["scheme"])))
    summary = scenario_summary(scenario, runs, seed, output_step)
    return Sweep(pts, summary, time.perf_counter() - t0)
