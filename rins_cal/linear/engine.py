"""The linear error engine: exact piecewise discretisation, sensitivities, runs, Monte
Carlo and covariance. See the package docstring and ``docs/linear-engine.md``."""
from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass

import numpy as np

from ..config import InputError
from ..rotation import axis_rotation
from ..scenario import Scenario
from ..scheme import Scheme, Timeline, load_scheme
from ..sensors import N_PARAMS, PARAM_BLOCKS, ErrorTable, SensorErrors, prior_covariance, run_rng, to_vector
from ..thermal_paper import crossing_times, reversed_axes
from ..sources import processes as _processes
from .discrete import noise_step, piece_dynamics
from .model import N_INPUT, N_STATE, ErrorModel
from .process import ProcessCovariance, ProcessModel
from .recursion import MAX_STRETCHES, noise_recursion, stretches

__all__ = ["LinearEngine", "Sensitivity", "ErrorHistory", "NoiseCovariance", "MonteCarloResult",
           "CovarianceResult", "trms", "second_moment", "periodic_timeline"]

_TOL = 1e-6          # s: boundaries closer than this are the same instant
_MC_CHUNK = 64       # Monte Carlo runs whose noise paths are held at once
_MAX_PIECE = 600.0   # s: longer stretches are split (keeps every exponential short and accurate)
_CHUNK = 4096        # pieces swept at once by the compiled recursion
_NZ = N_INPUT
#: the simulator's white-noise stream (``rins_cal.simulate.NOISE_STREAM``, equal: tested),
#: not imported from there so that the engine does not import the simulator's kernels
NOISE_STREAM = 100
#: random stream of the linear engine's process paths (bias instability, quantisation); apart
#: from the simulator's (rins_cal.simulate.STREAMS, 100-110) and the sources' (rins_cal.sources)
PROCESS_STREAM = 120


# ------------------------------------------------------------------------- results
@dataclass
class Sensitivity:
    """Position error per unit of each of the 45 parameters of ``sensors.PARAM_BLOCKS``.

    ``H`` (m, 2, 45): north, east in m per unit parameter (SI) at the output times ``t``;
    ``M`` (45, 45): the exact mean square (1/T) Int_0^T H^T H dt, m^2, so a run's
    TRMS^2 = theta^T M theta and a covariance's E[TRMS^2] = trace(M P);
    ``state`` (m, 7, 45): (phi_E, phi_N, phi_U [rad], dv_E, dv_N [m/s], dL, dlon [rad]).
    """

    t: np.ndarray
    H: np.ndarray
    M: np.ndarray
    state: np.ndarray
    thermal_tau: float

    @property
    def phi(self) -> np.ndarray:
        return self.state[:, 0:3]

    @property
    def vel(self) -> np.ndarray:
        return self.state[:, 3:5]

    def mean_square(self, theta) -> float:
        th = np.asarray(theta, dtype=float)
        return float(th @ self.M @ th)

    def trms(self, theta) -> float:
        return math.sqrt(max(self.mean_square(theta), 0.0))


@dataclass
class ErrorHistory:
    """One run: position (m), attitude (rad) and velocity (m/s) errors at the times ``t``.

    ``mean_square`` is (1/T) Int (dN^2 + dE^2) dt: exact for the deterministic part
    (``deterministic_mean_square`` = theta^T M theta); the terms with sampled white noise
    use the trapezoid rule on the output nodes (see docs/linear-engine.md)."""

    t: np.ndarray
    north: np.ndarray
    east: np.ndarray
    phi: np.ndarray
    vel: np.ndarray
    mean_square: float
    deterministic_mean_square: float

    @property
    def trms(self) -> float:
        return math.sqrt(max(self.mean_square, 0.0))


@dataclass
class NoiseCovariance:
    """Exact covariance of the errors driven by white gyro and accelerometer noise."""

    t: np.ndarray
    var_north: np.ndarray
    var_east: np.ndarray
    mean_square: float          # exact E[(1/T) Int (dN^2 + dE^2) dt], m^2
    cov: np.ndarray             # (m, 7, 7) of (phi, dv, dL, dlon)

    @property
    def trms(self) -> float:
        return math.sqrt(self.mean_square)


@dataclass
class MonteCarloResult:
    """Runs ``runs`` of a Monte Carlo; ``north``, ``east`` (runs, m) in m.

    ``trms_total`` = sqrt(mean over runs of the mean square); ``trms_stderr`` its standard
    error by the delta method on the mean of squares: se(mean ms) = std(ms, ddof=1)/sqrt(n),
    se(trms_total) = se(mean ms) / (2 trms_total)."""

    t: np.ndarray
    north: np.ndarray
    east: np.ndarray
    mean_squares: np.ndarray
    runs: np.ndarray
    seed: int

    @property
    def trms(self) -> np.ndarray:
        return np.sqrt(np.clip(self.mean_squares, 0.0, None))

    @property
    def trms_total(self) -> float:
        return math.sqrt(max(float(np.mean(self.mean_squares)), 0.0))

    @property
    def trms_stderr(self) -> float:
        n = len(self.mean_squares)
        if n < 2 or self.trms_total == 0.0:
            return float("nan") if n < 2 else 0.0
        se_ms = float(np.std(self.mean_squares, ddof=1)) / math.sqrt(n)
        return se_ms / (2.0 * self.trms_total)

    @staticmethod
    def concatenate(parts: list["MonteCarloResult"]) -> "MonteCarloResult":
        """Join chunks of runs (e.g. from Dask workers), in run order."""
        parts = sorted(parts, key=lambda p: int(p.runs[0]) if len(p.runs) else 0)
        return MonteCarloResult(parts[0].t, np.concatenate([p.north for p in parts]),
                                np.concatenate([p.east for p in parts]),
                                np.concatenate([p.mean_squares for p in parts]),
                                np.concatenate([p.runs for p in parts]), parts[0].seed)


@dataclass
class CovarianceResult:
    """Exact covariance analysis: sigma (root second moment) of the position errors and
    ``trms`` = sqrt(E[mean square]) = sqrt(trace(M P) + noise mean square)."""

    t: np.ndarray
    sigma_north: np.ndarray
    sigma_east: np.ndarray
    mean_square: float
    param_mean_square: float
    noise_mean_square: float

    @property
    def trms(self) -> float:
        return math.sqrt(max(self.mean_square, 0.0))


def trms(north, east, t) -> float:
    """SPEC TRMS of a sampled history: sqrt((1/T) Int (dN^2 + dE^2) dt), trapezoid rule."""
    t = np.asarray(t, dtype=float)
    n = np.asarray(north, dtype=float)
    e = np.asarray(east, dtype=float)
    if t.ndim != 1 or len(t) < 2 or n.shape != t.shape or e.shape != t.shape:
        raise ValueError("trms needs 1-d north, east and t of the same length (at least 2)")
    span = t[-1] - t[0]
    if not span > 0:
        raise ValueError("trms needs increasing times")
    return math.sqrt(float(np.trapezoid(n * n + e * e, t)) / span)


def second_moment(table: ErrorTable, turn_on: str = "mission") -> np.ndarray:
    """E[theta theta^T] (45, 45) under ``table.draw`` of the ``turn_on`` (default the
    mission's: with the turn-on repeatability): the prior covariance plus the outer
    product of the values the table fixes (``fixed``, or every value for draw = 'fixed')."""
    if table.draw_mode == "fixed":
        th = to_vector(table.draw(0, 0, turn_on=turn_on))
        return np.outer(th, th)
    p = prior_covariance(table, turn_on=turn_on)
    if table.fixed:
        e = SensorErrors()
        for name, value in table.fixed.items():
            setattr(e, name, np.array(value, dtype=float))
        mu = to_vector(e)
        p = p + np.outer(mu, mu)
    return p


def _sorted_unique(a: np.ndarray) -> np.ndarray:
    """``np.unique(a)`` of a float array without NaN (numpy 2's ``np.unique`` imports
    ``numpy.ma``, 30-70 ms of a fresh command)."""
    a = np.sort(a)
    return a[np.concatenate([[True], a[1:] != a[:-1]])]


@functools.lru_cache(maxsize=32)
def _one_cycle(scheme: Scheme) -> Timeline:
    return scheme.timeline(scheme.start_stop + scheme.period)


def periodic_timeline(scheme: Scheme, duration: float) -> Timeline:
    """``scheme.timeline(duration)`` built by tiling one cycle (closed schemes), which is
    exact because a closed cycle starts every repetition in the same attitude. Falls back
    to ``scheme.timeline`` for a scheme that does not close or has no turns."""
    if not scheme.turns:
        return scheme.timeline(duration)
    period = scheme.period
    one = _one_cycle(scheme)
    pre = 1 if scheme.start_stop > 0 else 0
    n_cyc = len(one) - pre
    start = one.mat_bs0[pre]
    if not np.allclose(scheme.end_attitude(start), start, atol=1e-9) or n_cyc <= 0:
        return scheme.timeline(duration)
    reps = max(1, int(math.ceil((duration - scheme.start_stop) / period - 1e-12)))
    k = np.repeat(np.arange(reps), n_cyc)

    def tile(a):
        return np.concatenate([a[:pre], np.tile(a[pre:], (reps,) + (1,) * (a.ndim - 1))])

    t0 = np.concatenate([one.t0[:pre], np.tile(one.t0[pre:], reps) + k * period])
    cycle = np.concatenate([one.cycle[:pre], k.astype(one.cycle.dtype)])
    keep = t0 < duration
    tl = Timeline(t0[keep], tile(one.duration)[keep], tile(one.axis_b)[keep], tile(one.rate)[keep],
                  tile(one.mat_bs0)[keep], tile(one.kind)[keep], tile(one.turn)[keep], cycle[keep],
                  float(duration))
    tl.label = tile(one.label)[keep]
    tl.stop_mats = one.stop_mats
    return tl


def _unique_rows(rows: np.ndarray):
    """(first index, inverse) of the distinct rows of an integer array, via a 1-d key
    (np.unique(axis=0) sorts structured rows, 30x slower); collisions are checked."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    weights = np.random.default_rng(12345).uniform(1.0, 2.0, rows.shape[1])
    key = rows.astype(float) @ weights
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    inv = inv.ravel()
    if not np.array_equal(rows[first][inv], rows):       # pragma: no cover - a key collision
        _, first, inv = np.unique(rows, axis=0, return_index=True, return_inverse=True)
        inv = inv.ravel()
    return first, inv


# ------------------------------------------------------------------------- plan
@dataclass
class _Plan:
    """Everything that depends on the scheme, the output grid and T_th, not on theta."""

    thermal_tau: float
    phi: np.ndarray          # (n_dyn, 7, 7)
    psi_t: np.ndarray        # (n_types, 7, 40)  of each type's dynamics
    wxg_t: np.ndarray        # (n_types, 7, 40)
    wgg_t: np.ndarray        # (n_types, 40, 40)
    wxx_sqrt: list           # per distinct piece length: L with L L^T = Wxx
    len_group: np.ndarray | None   # (N,) index into wxx_sqrt (None: one length)
    gamma: np.ndarray        # (n_types, 40, 45)
    exp_part: np.ndarray     # (n_types, 3, 40, 45)
    delta: np.ndarray        # (N, 3)
    x0: np.ndarray           # (7, 45)
    sums_delta: np.ndarray   # (n_types, 3)
    sums_dd: np.ndarray      # (n_types, 3, 3)
    counts: np.ndarray       # (n_types,)


class LinearEngine:
    """Linear phi-angle error engine of SPEC for the static vehicle with the turning IMU.

    The run ``[0, duration]`` is cut into pieces at the scheme's segment boundaries and
    the output times ``t`` (every ``output_step`` s, and the end). In each piece F is
    constant and the forcing is a known combination of 1, cos/sin(r s), cos/sin(2 r s),
    e^{-s/T} and e^{-s/T} cos/sin(r s), so each distinct (rate, length) is discretised
    exactly once by a matrix exponential (:mod:`.discrete`), and the mean square of the
    position error is integrated exactly with Van Loan Gramians.

    ``scheme`` (a :class:`Scheme` or a preset name, e.g. ``"none"``) or ``timeline``
    override the scenario's; ``field_n`` (ENU, tesla) overrides the IGRF field.
    """

    def __init__(self, scenario: Scenario, *, duration: float | None = None, scheme=None,
                 timeline: Timeline | None = None, output_step: float = 60.0,
                 field_n: np.ndarray | None = None):
        self.scenario = scenario
        step = float(output_step)
        if not (step > 0 and math.isfinite(step)):
            raise InputError(f"output_step must be positive, got {output_step!r}", key="output_step",
                             fix="give the output interval in seconds, e.g. 60")
        if timeline is not None:
            self.scheme = None
            self.timeline = timeline
            self.duration = float(timeline.end if duration is None else duration)
            if self.duration > timeline.end + _TOL:
                raise InputError(f"duration {self.duration:g} s is longer than the timeline "
                                 f"({timeline.end:g} s)", key="duration",
                                 fix="build the timeline for the whole duration")
        else:
            self.duration = float(scenario.duration if duration is None else duration)
            if not (self.duration > 0 and math.isfinite(self.duration)):
                raise InputError(f"duration must be positive, got {self.duration!r}", key="duration",
                                 fix="give a duration in seconds, e.g. 360000 for 100 h")
            if scheme is None:
                sch = scenario.scheme
            elif isinstance(scheme, Scheme):
                sch = scheme
            else:
                sch = load_scheme(scheme)
            self.scheme = sch
            self.timeline = periodic_timeline(sch, self.duration)
        self.output_step = step
        n_out = int(math.floor(self.duration / step + 1e-9))
        t = np.arange(n_out + 1) * step
        if self.duration - t[-1] > _TOL:
            t = np.append(t, self.duration)
        else:
            t[-1] = self.duration if abs(t[-1] - self.duration) <= _TOL else t[-1]
        self.t = t
        if field_n is None:
            field_n = scenario.field_n()
        self.model = ErrorModel(scenario.site, scenario.mat_nb, field_n)
        #: the thermal reading of the engine's scenario ("lag" or "paper", rins_cal.thermal_paper)
        self.thermal_reading = getattr(scenario.errors, "thermal_reading", "lag")
        self._build_pieces()
        self._plans: dict[float, _Plan] = {}
        self._sens: dict[float, Sensitivity] = {}
        self._noise: dict[tuple, dict] = {}
        self._noise_cov: dict[tuple, NoiseCovariance] = {}
        self._procs: dict[tuple, ProcessModel] = {}
        self._proc_cov: dict[tuple, ProcessCovariance] = {}

    #: where the engine keeps what depends on its inputs alone (sensitivities, noise steps
    #: and covariances, process models) between processes: an object with ``load(name) ->
    #: dict | None`` and ``save(name, arrays)``, e.g. :class:`rins_cal.budget.EngineStore`
    #: (the budget's cache). None: computed in every process. Never changes a number (the
    #: arrays are stored bit for bit; a stored entry of the wrong shape is recomputed).
    store = None

    def _stored(self, name: str, shapes: dict, compute) -> dict:
        """The arrays ``name`` from the store when it has them with ``shapes`` (None: any
        length on that axis), else ``compute()`` (a dict of arrays), saved to the store."""
        st = self.store
        if st is None:
            return {k: np.asarray(v) for k, v in compute().items()}
        with _STORE_LOCK:       # threads of one process never write the same entry at once
            got = st.load(name)
            if got is not None and all(
                    k in got and got[k].ndim == len(shp) and all(a is None or a == b for a, b in zip(shp, got[k].shape))
                    for k, shp in shapes.items()):
                return got
            arrays = {k: np.asarray(v) for k, v in compute().items()}
            st.save(name, arrays)
            return arrays

    # --------------------------------------------------------------------- pieces
    def _build_pieces(self):
        tl = self.timeline
        T = self.duration
        b = np.concatenate([tl.t0[tl.t0 < T - _TOL], self.t, [T]] + self._paper_cuts())
        b = _sorted_unique(b)
        b = b[np.concatenate([[True], np.diff(b) > _TOL])]
        b[-1] = T
        gaps = np.diff(b)
        split = np.ceil(gaps / _MAX_PIECE - 1e-9).astype(np.int64)
        if np.any(split > 1):
            extra = [b[i] + gaps[i] * np.arange(1, k) / k for i, k in enumerate(split) if k > 1]
            b = _sorted_unique(np.concatenate([b] + extra))
        ta, h = b[:-1], np.diff(b)
        seg = tl.segment_of(ta + _TOL)
        offset = np.clip(ta - tl.t0[seg], 0.0, None)
        offset = np.where(offset < _TOL, 0.0, offset)
        self._nodes = b
        out = np.searchsorted(b, self.t - _TOL)
        if np.any(np.abs(b[out] - self.t) > _TOL):  # pragma: no cover - construction guarantees it
            raise RuntimeError("output times are not piece boundaries")
        self._out = out
        rate = tl.rate
        sig_rows = np.round(np.column_stack([rate, tl.axis_b, tl.mat_bs0.reshape(-1, 9)]) * 1e12)
        _, seg_sig = _unique_rows(sig_rows)
        h_ns = np.round(h * 1e9).astype(np.int64)
        # in a stop the attitude is the same all through: the offset does not matter
        off_ns = np.where(rate[seg] != 0, np.round(offset * 1e9), 0).astype(np.int64)
        key = np.column_stack([seg_sig[seg], off_ns, h_ns])
        first, typ = _unique_rows(key)
        self._typ = typ.ravel().astype(np.int64)
        dkey = np.column_stack([np.round(rate[seg] * 1e12).astype(np.int64), h_ns])
        dfirst, dyn = _unique_rows(dkey)
        self._dyn = dyn.ravel().astype(np.int64)
        self._dyn_rate = rate[seg[dfirst]]
        self._dyn_h = h[dfirst]
        self._type_dyn = self._dyn[first]
        mat_nb = np.asarray(self.scenario.mat_nb, dtype=float)
        mats, axes, rates = [], [], []
        for p in first:
            i = seg[p]
            mat_bs = axis_rotation(tl.axis_b[i], rate[i] * offset[p]) @ tl.mat_bs0[i] if rate[i] else tl.mat_bs0[i]
            mats.append(mat_nb @ mat_bs)
            axes.append(mat_nb @ tl.axis_b[i] if rate[i] else np.zeros(3))
            rates.append(rate[i])
        self._type_mat = np.array(mats)
        self._type_axis = np.array(axes)
        self._type_rate = np.array(rates)
        self._type_h = h[first]
        self._h = h
        self._mat_ns0 = mat_nb @ tl.mat_bs0[0]
        # output intervals for the white noise (rotation does not enter: isotropic noise)
        dt_out = np.diff(self.t)
        dt_ns = np.round(dt_out * 1e9).astype(np.int64)
        u, inv = np.unique(dt_ns, return_inverse=True)
        self._out_dt = u / 1e9
        self._out_step = inv.ravel().astype(np.int64)

    def _paper_cuts(self) -> list:
        """For the paper's thermal reading: the instants in turns where an IMU axis passes
        the perpendicular to its start direction (its reversal flag changes there)."""
        if self.thermal_reading != "paper":
            return []
        tl = self.timeline
        mat_nb = np.asarray(self.scenario.mat_nb, dtype=float)
        u = mat_nb.T @ (mat_nb @ tl.mat_bs0[0])          # start directions of the axes, in b
        cuts = []
        for i in np.flatnonzero(tl.rate != 0):
            if tl.t0[i] >= self.duration:
                break
            a = tl.axis_b[i]
            for j in range(3):
                w = tl.mat_bs0[i][:, j]
                aw = a @ w
                c0, c1, c2 = u[:, j] @ a * aw, u[:, j] @ (w - a * aw), u[:, j] @ np.cross(a, w)
                cuts += [tl.t0[i] + x for x in crossing_times(c0, c1, c2, tl.rate[i], tl.duration[i])]
        return [np.array([c for c in cuts if c < self.duration - _TOL])]

    def _check_reading(self, reading: str):
        if reading != self.thermal_reading:
            raise ValueError(f"this engine was built for thermal_reading = {self.thermal_reading!r}, the errors "
                             f"use {reading!r}: build it from a scenario with the same reading")

    @property
    def n_pieces(self) -> int:
        return len(self._typ)

    # ----------------------------------------------------------------------- plan
    def _plan(self, thermal_tau: float) -> _Plan:
        key = float(thermal_tau)
        if key in self._plans:
            return self._plans[key]
        m = self.model
        lam = 1.0 / key if key > 0 else 0.0
        dyn = [piece_dynamics(m.F, m.C, r, h, lam) for r, h in zip(self._dyn_rate, self._dyn_h)]
        phi = np.array([d.phi for d in dyn])
        rho = np.array([d.rho if key > 0 else 0.0 for d in dyn])
        nt = len(self._type_rate)
        g, e, tp = m.piece_coefficients(self._type_mat, self._type_axis, self._type_rate, key)
        gamma = g.reshape(nt, _NZ, N_PARAMS)
        exp_part = e.reshape(nt, 3, _NZ, N_PARAMS)
        if self.thermal_reading == "paper":
            return self._paper_plan(key, dyn, phi, gamma, exp_part)
        taup0 = tp[:, 0] + tp[:, 1]
        rh = (self._type_rate * self._type_h)[:, None]
        tph = tp[:, 0] + tp[:, 1] * np.cos(rh) + tp[:, 2] * np.sin(rh)
        kappa = tph - rho[self._type_dyn][:, None] * taup0
        n = self.n_pieces
        delta = np.zeros((n, 3))
        sums_delta = np.zeros((nt, 3))
        sums_dd = np.zeros((nt, 3, 3))
        if key > 0:
            tau0 = self._mat_ns0.T @ m.u_n          # settled in the start attitude
            _kernels().thermal_deltas(tau0, rho, np.ascontiguousarray(kappa), np.ascontiguousarray(taup0),
                                      self._dyn, self._typ, delta, sums_delta, sums_dd)
        plan = self._finish_plan(key, dyn, phi, gamma, exp_part, delta, sums_delta, sums_dd)
        self._plans[key] = plan
        return plan

    def _paper_plan(self, key, dyn, phi, gamma, exp_part) -> "_Plan":
        """Paper reading (rins_cal.thermal_paper): no lag state; per piece and IMU axis j
        p_j(s) = A_j + B_j e^{-s/T}: (A, B) = (1, p_j(0) - 1) while axis j is reversed,
        (p_j(0), 0) otherwise. delta = [B, A] with the forcing per unit A on 1, cos, sin."""
        if not key > 0:
            raise ValueError("the paper's thermal reading needs a positive thermal time constant")
        m = self.model
        nt = len(self._type_rate)
        t0 = PARAM_BLOCKS["thermal"].start
        gamma = gamma.copy()
        gamma[:, :, t0:t0 + 9] = 0.0
        a_part = m.constant_part(self._type_mat, self._type_axis, self._type_rate).reshape(nt, 3, _NZ, N_PARAMS)
        exp6 = np.concatenate([exp_part, a_part], axis=1)
        mid = np.array([axis_rotation(ax, r * h / 2) @ mt if r else mt
                        for mt, ax, r, h in zip(self._type_mat, self._type_axis, self._type_rate, self._type_h)])
        flag = reversed_axes(mid, self._mat_ns0).astype(float)[self._typ]       # (N, 3)
        rt = np.concatenate([np.zeros((1, 3)), np.cumsum(flag * self._h[:, None], axis=0)[:-1]])
        p0 = 1.0 - np.exp(-rt / key)
        delta = np.concatenate([np.where(flag > 0, p0 - 1.0, 0.0), np.where(flag > 0, 1.0, p0)], axis=1)
        sums_delta = np.zeros((nt, 6))
        np.add.at(sums_delta, self._typ, delta)
        sums_dd = np.zeros((nt, 6, 6))
        np.add.at(sums_dd, self._typ, delta[:, :, None] * delta[:, None, :])
        plan = self._finish_plan(key, dyn, phi, gamma, exp6, delta, sums_delta, sums_dd)
        self._plans[key] = plan
        return plan

    def _finish_plan(self, key, dyn, phi, gamma, exp_part, delta, sums_delta, sums_dd) -> "_Plan":
        m = self.model
        nt = len(self._type_rate)
        td = self._type_dyn
        # output Gramian of the state part depends on the piece length only
        wxx_sqrt = []
        h_ns = np.round(self._h * 1e9).astype(np.int64)
        lengths, len_group = np.unique(h_ns, return_inverse=True)
        for hn in lengths:
            k = int(np.flatnonzero(np.round(self._dyn_h * 1e9).astype(np.int64) == hn)[0])
            val, vec = np.linalg.eigh(dyn[k].wxx)
            wxx_sqrt.append(vec * np.sqrt(np.clip(val, 0.0, None))[None, :])
        len_group = None if len(lengths) == 1 else len_group.ravel()
        counts = np.bincount(self._typ, minlength=nt).astype(float)
        plan = _Plan(key, phi, np.array([dyn[k].psi for k in td]), np.array([dyn[k].wxg for k in td]),
                     np.array([dyn[k].wgg for k in td]), wxx_sqrt, len_group, gamma, exp_part, delta,
                     m.initial_state(), sums_delta, sums_dd, counts)
        return plan

    def _solve(self, plan: _Plan, gq, eq, x0q):
        """Scaled states at the output times (m, 7, q) and Int |C x|^2 dt (q, q) in R0^2 s.

        The pieces are swept in chunks of ``_CHUNK`` so memory stays bounded however fine
        the output grid; the x^T Wxx x part of the mean square is summed chunk by chunk."""
        q = gq.shape[-1]
        nt = len(gq)
        d = np.ascontiguousarray(np.matmul(plan.psi_t, gq))
        v = np.ascontiguousarray(np.matmul(plan.psi_t[:, None], eq))
        n = self.n_pieces
        s0 = np.zeros((nt, N_STATE, q))
        sd = np.zeros((nt, eq.shape[1], N_STATE, q))
        x_out = np.empty((len(self._out), N_STATE, q))
        j = np.zeros((q, q))
        xc0 = np.ascontiguousarray(x0q, dtype=float)
        for n0 in range(0, n, _CHUNK):
            n1 = min(n, n0 + _CHUNK)
            x = np.empty((n1 - n0 + 1, N_STATE, q))
            _kernels().propagate(plan.phi, d, v, self._dyn[n0:n1], self._typ[n0:n1], plan.delta[n0:n1],
                                 xc0, x, s0, sd)
            lo, hi = np.searchsorted(self._out, [n0, n1 + 1])
            x_out[lo:hi] = x[self._out[lo:hi] - n0]
            starts = x[:-1]
            for g, sq in enumerate(plan.wxx_sqrt):
                xs = starts if plan.len_group is None else starts[plan.len_group[n0:n1] == g]
                y = np.matmul(sq.T, xs).reshape(-1, q)
                j += y.T @ y
            xc0 = x[-1].copy()
        # zeta_n^T W zeta_n summed over the pieces, zeta_n = [x_n; g_t + sum_j delta_j e_tj]:
        # x^T Wxx x above from the stacked sqrt(Wxx)^T x_n, the rest from per-type sums

        def dot(u, w):      # sum over every axis but the last: u^T w
            return u.reshape(-1, q).T @ w.reshape(-1, q)

        cross = dot(s0, np.matmul(plan.wxg_t, gq)) + dot(sd, np.matmul(plan.wxg_t[:, None], eq))
        wg = np.matmul(plan.wgg_t, gq)
        we = np.matmul(plan.wgg_t[:, None], eq)
        const = dot(gq * plan.counts[:, None, None], wg)
        mixed = dot(gq, np.einsum("tj,tjaq->taq", plan.sums_delta, we))
        const += mixed + mixed.T + dot(eq, np.einsum("tjk,tkaq->tjaq", plan.sums_dd, we))
        j += cross + cross.T + const
        return x_out, 0.5 * (j + j.T)

    # ------------------------------------------------------------------ public API
    def sensitivity(self, thermal_tau: float | None = None) -> Sensitivity:
        """H (m, 2, 45), the exact mean-square matrix M and the state sensitivities, for the
        thermal time constant ``thermal_tau`` (default: the scenario's)."""
        tau = float(self.scenario.errors.thermal_tau if thermal_tau is None else thermal_tau)
        if tau in self._sens:
            return self._sens[tau]

        def compute():
            plan = self._plan(tau)
            xo, j = self._solve(plan, plan.gamma, plan.exp_part, plan.x0)
            # H contiguous (as read back from a store): each Monte Carlo task reshapes it
            return {"H": np.ascontiguousarray(self.model.north_east(xo, axis=1)),
                    "M": j * (self.model.r0 ** 2 / self.duration),
                    "state": self.model.to_physical(xo, axis=1)}

        m = len(self.t)
        a = self._stored(f"sensitivity-{tau!r}", {"H": (m, 2, N_PARAMS), "M": (N_PARAMS, N_PARAMS),
                                                   "state": (m, N_STATE, N_PARAMS)}, compute)
        sens = Sensitivity(self.t, a["H"], a["M"], a["state"], tau)
        self._sens[tau] = sens
        return sens

    def _deterministic(self, errors: SensorErrors):
        """(state (m, 7) physical, north/east (2, m), mean square) of the constant errors."""
        self._check_reading(getattr(errors, "thermal_reading", "lag"))
        theta = to_vector(errors)
        tau = float(errors.thermal_tau)
        if tau in self._sens:
            s = self._sens[tau]
            state = s.state @ theta
            return state, np.stack([s.H[:, 0] @ theta, s.H[:, 1] @ theta]), s.mean_square(theta)
        plan = self._plan(tau)
        gq = plan.gamma @ theta
        eq = plan.exp_part @ theta
        xo, j = self._solve(plan, gq[..., None], eq[..., None], (plan.x0 @ theta)[:, None])
        xo = xo[:, :, 0]
        ms = float(j[0, 0]) * self.model.r0 ** 2 / self.duration
        return self.model.to_physical(xo, axis=1), self.model.north_east(xo, axis=1).T, ms

    def run(self, errors: SensorErrors, *, rng: np.random.Generator | None = None) -> ErrorHistory:
        """One run with the constant errors of ``errors``; white noise (ARW, VRW of
        ``errors``) is sampled from ``rng`` when given, otherwise left out."""
        state, ne, ms_det = self._deterministic(errors)
        ms = ms_det
        noisy = rng is not None and (errors.gyro_arw > 0 or errors.accel_vrw > 0)
        if noisy:
            xn = self._noise_paths(errors.gyro_arw, errors.accel_vrw, [rng])[0]
            nn = self.model.north_east(xn, axis=1).T
            state = state + self.model.to_physical(xn, axis=1)
            ms = ms_det + self._trap_extra(ne[None], nn[None])[0]
            ne = ne + nn
        procs = _processes(errors)
        if rng is not None and procs:
            # position only: the process states' attitude and velocity are not kept
            pn = self.process_model(procs).paths([rng])
            ms = ms + self._trap_extra(ne[None], pn)[0]
            ne = ne + pn[0]
        return ErrorHistory(self.t, ne[0], ne[1], state[:, 0:3], state[:, 3:5], ms, ms_det)

    def process_model(self, procs) -> ProcessModel:
        """The augmented model of the stochastic processes ``procs`` (built once)."""
        key = tuple(procs)
        if key not in self._procs:
            self._procs[key] = ProcessModel(self, key)
        return self._procs[key]

    def process_covariance(self, procs) -> ProcessCovariance:
        """Exact covariance and E[mean square] of the errors driven by the processes
        (bias instability, rate random walk, quantisation; :mod:`.process`)."""
        key = tuple(procs)
        if key not in self._proc_cov:
            self._proc_cov[key] = self.process_model(key).covariance()
        return self._proc_cov[key]

    def _trap_extra(self, det, noise):
        """(1/T) trapezoid of 2 y_det . y_noise + |y_noise|^2 per run; det, noise (r, 2, m)."""
        f = np.sum(2.0 * det * noise + noise * noise, axis=1)
        return np.trapezoid(f, self.t, axis=-1) / self.duration

    def _noise_steps(self, gyro_arw, accel_vrw) -> dict:
        """The exact white-noise steps of the distinct output intervals, stacked:
        ``phi``, ``sqrt_qd``, ``qd``, ``wxx`` (k, 7, 7) and ``c0`` (k,) (:func:`.discrete.noise_step`)."""
        key = (float(gyro_arw), float(accel_vrw))
        if key not in self._noise:
            def compute():
                q = self.model.noise_density(*key)
                steps = [noise_step(self.model.F, q, self.model.C, h) for h in self._out_dt]
                return {f: np.array([getattr(s, f) for s in steps]) for f in _STEP_FIELDS}

            k, n = len(self._out_dt), N_STATE
            self._noise[key] = self._stored(f"noise-steps-{key[0]!r}-{key[1]!r}",
                                            {f: (k,) if f == "c0" else (k, n, n) for f in _STEP_FIELDS}, compute)
        return self._noise[key]

    def _noise_paths(self, gyro_arw, accel_vrw, rngs) -> np.ndarray:
        """Sampled noise states (runs, m, 7), scaled, exact in distribution at the nodes."""
        steps = self._noise_steps(gyro_arw, accel_vrw)
        m = len(self.t)
        z = np.empty((len(rngs), m - 1, N_STATE))
        for i, r in enumerate(rngs):
            r.standard_normal(out=z[i])
        if self._few_stretches:      # numpy (.recursion): no compiled kernel to load
            return noise_recursion(steps["phi"], steps["sqrt_qd"], self._out_step, z)
        x = np.empty((len(rngs), m, N_STATE))
        _kernels().noise_paths(steps["phi"], steps["sqrt_qd"], self._out_step, z, x)
        return x

    @functools.cached_property
    def _few_stretches(self) -> bool:
        """Whether the output intervals come in few stretches of equal length (a uniform
        output grid: one), so that the noise paths are sampled by :mod:`.recursion`."""
        return len(stretches(self._out_step)) <= MAX_STRETCHES

    @property
    def compiled_noise(self) -> bool:
        """Whether sampling the white noise calls a compiled (numba) kernel: only on an
        irregular output grid (see :mod:`.recursion`)."""
        return not self._few_stretches

    def noise(self, gyro_arw: float, accel_vrw: float) -> NoiseCovariance:
        """Exact covariance of the white-noise errors and the exact E[mean square]."""
        if gyro_arw < 0 or accel_vrw < 0:
            raise ValueError("noise densities must be >= 0")
        key = (float(gyro_arw), float(accel_vrw))
        if key in self._noise_cov:
            return self._noise_cov[key]

        def compute():
            steps = self._noise_steps(gyro_arw, accel_vrw)
            p = np.empty((m, N_STATE, N_STATE))
            total = _kernels().noise_covariance(steps["phi"], steps["qd"], steps["wxx"], steps["c0"],
                                                self._out_step, p)
            return {"p": p, "total": np.array(total)}

        m = len(self.t)
        a = self._stored(f"noise-covariance-{key[0]!r}-{key[1]!r}", {"p": (m, N_STATE, N_STATE), "total": ()},
                         compute)
        p = a["p"]
        sc = self.model.scale
        cov = p * sc[None, :, None] * sc[None, None, :]
        mdl = self.model
        res = NoiseCovariance(self.t, mdl.rn ** 2 * p[:, 5, 5], mdl.re ** 2 * p[:, 6, 6],
                              float(a["total"]) * mdl.r0 ** 2 / self.duration, cov)
        self._noise_cov[key] = res
        return res

    def monte_carlo(self, table: ErrorTable, runs: int, seed: int, *, first_run: int = 0) -> MonteCarloResult:
        """Runs ``first_run .. first_run + runs - 1``: constants from ``table.draw(seed, run)``,
        white noise from ``run_rng(seed, run, NOISE_STREAM)``, so a run's numbers do not
        depend on how runs are grouped."""
        if runs < 1:
            raise ValueError(f"runs must be >= 1, got {runs}")
        idx = np.arange(first_run, first_run + runs)
        self._check_reading(table.thermal_reading)
        theta = np.array([to_vector(table.draw(seed, int(r), turn_on="mission")) for r in idx])   # (runs, 45)
        # the noise and process paths first: they do not need the sensitivity (a thread-pool
        # task that then waits for another's first sensitivity computation has done them)
        chunks = [slice(c0, min(runs, c0 + _MC_CHUNK)) for c0 in range(0, runs, _MC_CHUNK)]  # bounded memory
        noise = []
        if table.gyro_arw > 0 or table.accel_vrw > 0:
            for sel in chunks:
                rngs = [run_rng(seed, int(r), NOISE_STREAM) for r in idx[sel]]
                xn = self._noise_paths(table.gyro_arw, table.accel_vrw, rngs)
                noise.append(np.moveaxis(self.model.north_east(xn, axis=2), 2, 1))     # (chunk, 2, m)
        procs = table.processes()
        paths = []
        if procs:
            pm = self.process_model(procs)
            paths = [pm.paths([run_rng(seed, int(r), PROCESS_STREAM) for r in idx[sel]]) for sel in chunks]
        sens = self.sensitivity(table.thermal_tau)
        # one matrix-vector product per run: bit-identical in any chunking (a matrix product
        # over the runs could change BLAS's summation order with their number)
        # over the parameters the table can make non-zero (fixed by the table, not the chunk)
        support = np.flatnonzero(np.diag(second_moment(table)) > 0)
        h2 = np.ascontiguousarray(sens.H.reshape(-1, N_PARAMS)[:, support])
        det = np.stack([(h2 @ th[support]).reshape(-1, 2).T for th in theta])
        ms = np.einsum("rp,pq,rq->r", theta, sens.M, theta)
        for sel, nn in zip(chunks, noise):
            ms[sel] += self._trap_extra(det[sel], nn)
            det[sel] += nn
        for sel, pn in zip(chunks, paths):
            ms[sel] += self._trap_extra(det[sel], pn)
            det[sel] += pn
        return MonteCarloResult(self.t, det[:, 0], det[:, 1], ms, idx, int(seed))

    def covariance(self, table: ErrorTable | None = None, *, param_cov=None, gyro_arw=None,
                   accel_vrw=None, procs=None) -> CovarianceResult:
        """Exact covariance analysis. ``param_cov`` (45, 45) is the second moment of theta
        (default: :func:`second_moment` of ``table``; ``table`` defaults to the scenario's
        when neither is given); the noise densities and processes (``procs``) default to
        the table's (none without one)."""
        if table is None and param_cov is None:
            table = self.scenario.errors
        if param_cov is None:
            p = second_moment(table)
        else:
            p = np.asarray(param_cov, dtype=float)
            if p.shape != (N_PARAMS, N_PARAMS):
                raise ValueError(f"param_cov must be ({N_PARAMS}, {N_PARAMS}), got {p.shape}")
        arw = gyro_arw if gyro_arw is not None else (table.gyro_arw if table is not None else 0.0)
        vrw = accel_vrw if accel_vrw is not None else (table.accel_vrw if table is not None else 0.0)
        tau = table.thermal_tau if table is not None else self.scenario.errors.thermal_tau
        if table is not None:
            self._check_reading(table.thermal_reading)
        # the noise and process parts first: they do not need the sensitivity, so a task
        # that waits for another thread's first sensitivity computation has done them
        procs = (table.processes() if table is not None else ()) if procs is None else tuple(procs)
        nz = self.noise(arw, vrw) if arw > 0 or vrw > 0 else None
        pc = self.process_covariance(procs) if procs else None
        sens = self.sensitivity(tau)
        # only the parameters with a non-zero second moment contribute (a single source: a few)
        sup = np.flatnonzero(np.any(p != 0, axis=0) | np.any(p != 0, axis=1))
        ps = p[np.ix_(sup, sup)]
        var_n = _quad_diag(sens.H[:, 0, sup], ps)
        var_e = _quad_diag(sens.H[:, 1, sup], ps)
        ms_p = float(np.sum(sens.M[np.ix_(sup, sup)] * ps))
        ms_n = 0.0
        if nz is not None:
            var_n = var_n + nz.var_north
            var_e = var_e + nz.var_east
            ms_n = nz.mean_square
        if pc is not None:
            var_n = var_n + pc.var_north
            var_e = var_e + pc.var_east
            ms_n += pc.mean_square
        return CovarianceResult(self.t, np.sqrt(np.clip(var_n, 0, None)), np.sqrt(np.clip(var_e, 0, None)),
                                ms_p + ms_n, ms_p, ms_n)


_STEP_FIELDS = ("phi", "sqrt_qd", "qd", "wxx", "c0")


def _kernels():
    """The compiled recursions (:mod:`._kernels`), imported at their first use: importing
    numba and loading a cached kernel cost about a second of a fresh command, which a
    budget on a stored engine does not need."""
    from . import _kernels as k
    return k


#: held while an engine reads, computes and writes an entry of its store (re-entrant: an
#: entry's computation may need another entry)
_STORE_LOCK = threading.RLock()


def _quad_diag(h: np.ndarray, p: np.ndarray) -> np.ndarray:
    """diag(H P H^T) for H (m, k): ((H @ P) * H).sum(1), a fifteenth of the time of
    einsum("mp,pq,mq->m") (issue 13), equal to round-off."""
    return ((h @ p) * h).sum(axis=1)
