"""The truth sensor error model (what the world does), SPEC section "Sensor error model".

    gyro:  w~_s = w_s + b_g + (K_g + A_g) w_s + n_g + G_th tau(t) + S_m B_s(t) + c_g(t)
    accel: f~_s = f_s + b_a + (K_a + A_a) f_s + n_a + c_a(t)
    tau' = (u_g,s(t) - tau) / T_th     (or the paper's reading, rins_cal.thermal_paper)

with the realistic instrument's processes c(t) (Gauss-Markov bias instability, rate
random walk; densities, realised by the simulator and the linear engine from their noise
streams) and quantisation of the increments. Each error source is declared once in
:mod:`rins_cal.sources` (its fields, scenario keys, draw and second moment); this module
holds the realisation (:class:`SensorErrors`), the table (:class:`ErrorTable`) and the
45-parameter vector of the constant errors.

:class:`ErrorTable` holds the 1-sigma magnitudes and the model choices (a scenario's
``[errors]`` table, e.g. the paper's Table 4); :meth:`ErrorTable.draw` makes one
:class:`SensorErrors` realisation (SI, IMU frame s; the initial attitude error in n).
Draws use one independent random stream per source, so switching a source on or off
never changes another source's realisation.

This is the simulator's truth. What an estimator believes is its own model
(``rins_cal.fit``, ``alignment``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from . import sources as _src
from .sources import QUANTISERS
from .sources import CATHODE_LAYOUTS, N_PARAMS, OFFDIAG, PARAM_BLOCKS, REGISTRY, SOURCE

__all__ = ["SOURCES", "SensorErrors", "ErrorTable", "OFFDIAG", "run_rng", "TURN_ONS"]

#: the ten error sources of the paper's Table 5, in its order (every source, with the
#: realistic instrument's: :data:`rins_cal.sources.REGISTRY`)
SOURCES = _src.PAPER_SOURCES
#: which turn-on a realisation is of: the calibration run's, or a later mission's (whose
#: bias and scale factor differ by the turn-on repeatability)
TURN_ONS = ("calibration", "mission")


def run_rng(seed: int, run: int, stream: int) -> np.random.Generator:
    """The generator of one run's one stream: independent of how runs are scheduled."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run, stream))))


@dataclass
class SensorErrors:
    """One realisation of every sensor error, SI units, IMU frame s (initial attitude in n)."""

    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))          # rad/s
    gyro_scale: np.ndarray = field(default_factory=lambda: np.zeros(3))         # diag of K_g
    gyro_misalign: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # A_g, zero diagonal
    gyro_arw: float = 0.0                                                        # rad/sqrt(s)
    accel_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))         # m/s^2
    accel_scale: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_misalign: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    accel_vrw: float = 0.0                                                       # m/s/sqrt(s)
    thermal: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))       # G_th, rad/s per g
    thermal_tau: float = 3.0 * 3600.0                                           # T_th, s
    magnetic: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))      # S_m, rad/s per T
    init_att: np.ndarray = field(default_factory=lambda: np.zeros(3))           # phi(0), ENU, rad
    # realistic-instrument processes (SPEC "Realistic instrument"); densities, not draws:
    # the realisation comes from the simulator's noise streams, like the white noise
    gyro_bi_sigma: float = 0.0      # Gauss-Markov bias instability, stationary 1-sigma, rad/s
    gyro_bi_tau: float = 3600.0     # its correlation time, s
    gyro_rrw: float = 0.0           # rate random walk K, rad/s/sqrt(s)
    accel_bi_sigma: float = 0.0     # m/s^2
    accel_bi_tau: float = 3600.0    # s
    accel_rrw: float = 0.0          # m/s^2/sqrt(s)
    gyro_quantum: float = 0.0       # angle increment quantum, rad (0: not quantised)
    accel_quantum: float = 0.0      # velocity increment quantum, m/s
    thermal_reading: str = "lag"    # "lag" (SPEC) or "paper" (eq. 9 read literally), see ErrorTable
    gyro_quantiser: str = "counter"   # "counter" (pulse counting) or "dithered" (rins_cal.processes)
    accel_quantiser: str = "counter"

    def __post_init__(self):
        for name in ("gyro_quantiser", "accel_quantiser"):
            if getattr(self, name) not in QUANTISERS:
                raise ValueError(f"{name} must be one of {', '.join(QUANTISERS)}, got {getattr(self, name)!r}")

    @property
    def gyro_matrix(self) -> np.ndarray:
        """I + K_g + A_g."""
        return np.eye(3) + np.diag(self.gyro_scale) + self.gyro_misalign

    @property
    def accel_matrix(self) -> np.ndarray:
        """I + K_a + A_a."""
        return np.eye(3) + np.diag(self.accel_scale) + self.accel_misalign

    def to_dict(self) -> dict:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v if isinstance(v, str) else np.asarray(v).tolist()
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "SensorErrors":
        kw = {}
        for f in fields(cls):
            if f.name in d:
                v = d[f.name]
                if f.name in _STRING_FIELDS:
                    kw[f.name] = str(v)
                else:
                    kw[f.name] = float(v) if f.name in _SCALAR_FIELDS else np.array(v, dtype=float)
        return cls(**kw)

    def only(self, source: str) -> "SensorErrors":
        """This realisation with every source but ``source`` set to zero (the model
        constants, e.g. time constants, are kept)."""
        zero = SensorErrors(**{f: getattr(self, f) for f in _SHAPE_FIELDS})
        for name in SOURCE[source].truth:
            setattr(zero, name, getattr(self, name))
        return zero


_STRING_FIELDS = ("thermal_reading", "gyro_quantiser", "accel_quantiser")
_SCALAR_FIELDS = ("gyro_arw", "accel_vrw", "thermal_tau", "gyro_bi_sigma", "gyro_bi_tau", "gyro_rrw",
                  "accel_bi_sigma", "accel_bi_tau", "accel_rrw", "gyro_quantum", "accel_quantum")
#: model constants of a realisation that are not magnitudes (kept by ``only``)
_SHAPE_FIELDS = ("thermal_tau", "gyro_bi_tau", "accel_bi_tau", "thermal_reading", "gyro_quantiser",
                 "accel_quantiser")
THERMAL_READINGS = ("lag", "paper")


@dataclass
class ErrorTable:
    """1-sigma magnitudes (SI) and model choices from which realisations are drawn.

    The magnitudes belong to the error sources of :data:`rins_cal.sources.REGISTRY`
    (each declares its fields, scenario keys, draw and moment). Each magnitude of a
    constant may instead be *fixed* to given per-axis values (``fixed`` maps a field name
    to an array, the realisation then uses it as is).

    Model choices the paper leaves open:
    ``thermal_model``: ``"cathode"`` — gyro i responds to gravity along its cathode axis
    ``cathode`` (default ``"yzx"``: x gyro's cathode along y, y's along z, z's along x,
    each in its laser plane), one N(0, sigma^2) draw per gyro; ``"full"`` — all nine
    entries of G_th drawn.
    ``thermal_reading``: ``"lag"`` (SPEC: tau' = (u_g,s - tau)/T_th, dT_g = G_th tau) or
    ``"paper"`` — the paper's eq. 9 read literally, see :mod:`rins_cal.thermal_paper`.
    ``gyro_quantiser``, ``accel_quantiser``: ``"counter"`` (pulse counting, remainder
    carried) or ``"dithered"`` (a dithered RLG, the dither subtracted after counting: the
    accumulated error white, the linear engine's quantisation row), see :mod:`rins_cal.processes`.
    ``magnetic_model``: ``"isotropic"`` (S_m = k I, one draw), ``"per-axis"`` (diagonal,
    one draw per gyro), ``"full"`` (nine draws).
    ``draw``: ``"normal"`` (zero-mean normal, the value as 1-sigma) or ``"fixed"`` (every
    axis takes the value itself, positive).

    Realistic instrument (SPEC): bias instability (Gauss-Markov sigma and correlation
    time), rate random walk, quantisation quanta (processes the simulator and the linear
    engine realise from their noise streams), and the turn-on repeatability sigmas of
    bias and scale factor (``*_repeat``): a ``"mission"`` turn-on draws them on top of the
    calibration turn-on's values (:meth:`draw`).
    """

    gyro_bias: float = 0.0
    gyro_scale: float = 0.0
    gyro_misalign: float = 0.0
    gyro_arw: float = 0.0
    accel_bias: float = 0.0
    accel_scale: float = 0.0
    accel_misalign: float = 0.0
    accel_vrw: float = 0.0
    thermal: float = 0.0
    thermal_tau: float = 3.0 * 3600.0
    thermal_model: str = "cathode"
    cathode: str = "yzx"
    thermal_reading: str = "lag"
    gyro_quantiser: str = "counter"
    accel_quantiser: str = "counter"
    magnetic: float = 0.0
    magnetic_model: str = "per-axis"
    init_tilt: float = 0.0
    init_heading: float = 0.0
    gyro_bi_sigma: float = 0.0
    gyro_bi_tau: float = 3600.0
    gyro_rrw: float = 0.0
    accel_bi_sigma: float = 0.0
    accel_bi_tau: float = 3600.0
    accel_rrw: float = 0.0
    gyro_quantum: float = 0.0
    accel_quantum: float = 0.0
    gyro_bias_repeat: float = 0.0
    gyro_scale_repeat: float = 0.0
    accel_bias_repeat: float = 0.0
    accel_scale_repeat: float = 0.0
    draw_mode: str = "normal"
    fixed: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.thermal_model not in ("cathode", "full"):
            raise ValueError(f"thermal_model must be 'cathode' or 'full', got {self.thermal_model!r}")
        if self.cathode not in CATHODE_LAYOUTS:
            raise ValueError(f"cathode layout must be one of {', '.join(CATHODE_LAYOUTS)}, got {self.cathode!r}")
        if self.magnetic_model not in ("isotropic", "per-axis", "full"):
            raise ValueError(f"magnetic_model must be isotropic, per-axis or full, got {self.magnetic_model!r}")
        if self.draw_mode not in ("normal", "fixed"):
            raise ValueError(f"draw must be 'normal' or 'fixed', got {self.draw_mode!r}")
        if self.thermal_reading not in THERMAL_READINGS:
            raise ValueError(f"thermal_reading must be 'lag' or 'paper', got {self.thermal_reading!r}")
        for name in ("gyro_quantiser", "accel_quantiser"):
            if getattr(self, name) not in QUANTISERS:
                raise ValueError(f"{name} must be one of {', '.join(QUANTISERS)}, got {getattr(self, name)!r}")
        for s in REGISTRY:
            for k in s.keys:
                v = getattr(self, k.field)
                if not math.isfinite(v) or v < 0 or (k.check == "time" and v <= 0):
                    raise ValueError(f"{k.field} must be {'positive' if k.check == 'time' else 'finite and >= 0'}, "
                                     f"got {v!r}")

    def only(self, *sources: str) -> "ErrorTable":
        """A copy keeping only the magnitudes of the named sources (see :data:`rins_cal.sources.REGISTRY`)."""
        for s in sources:
            if s not in SOURCE:
                raise ValueError(f"unknown error source {s!r}; sources: {', '.join(SOURCE)}")
        keep = {f for s in sources for f in SOURCE[s].fields}
        truth = {f for s in sources for f in SOURCE[s].truth if not SOURCE[s].mission_only}
        kw = {f: (getattr(self, f) if f in keep else 0.0) for f in _src.magnitude_fields()}
        fixed = {k: v for k, v in self.fixed.items() if k in truth}
        return replace(self, fixed=fixed, **kw)

    def scaled(self, source: str, factor: float) -> "ErrorTable":
        """A copy with one source's magnitude multiplied by ``factor``."""
        names = SOURCE[source].fields
        kw = {n: getattr(self, n) * factor for n in names}
        truth = SOURCE[source].truth
        fixed = {k: (np.asarray(v) * factor if k in truth else v) for k, v in self.fixed.items()}
        return replace(self, fixed=fixed, **kw)

    def processes(self):
        """The stochastic process terms of the table (:class:`rins_cal.sources.Process`)."""
        return _src.processes(self)

    def draw(self, seed: int, run: int = 0, *, turn_on: str = "calibration") -> SensorErrors:
        """One realisation for ``run`` of a Monte Carlo seeded with ``seed``.

        ``turn_on = "calibration"``: the calibration run's errors; ``"mission"``: a later
        turn-on, whose bias and scale factor add a draw of the turn-on repeatability
        (own streams, so the calibration turn-on's values are the same in both)."""
        if turn_on not in TURN_ONS:
            raise ValueError(f"turn_on must be 'calibration' or 'mission', got {turn_on!r}")
        e = SensorErrors(**{f: getattr(self, f) for f in _SHAPE_FIELDS},
                         **{f: getattr(self, f) for f in _PROCESS_FIELDS})
        later = []
        for s in REGISTRY:
            if s.kind != "constant":
                continue
            if s.mission_only:
                later.append(s)
                continue
            if not s.active(self):       # zero magnitude: its draw would be zeros
                for name in s.truth:
                    setattr(e, name, np.zeros_like(getattr(e, name)))
                continue
            for name, value in s.sample(self, run_rng(seed, run, s.stream)).items():
                setattr(e, name, value)
        for name, value in self.fixed.items():
            setattr(e, name, np.array(value, dtype=float))
        if turn_on == "mission":
            for s in later:
                if s.active(self):
                    for name, value in s.sample(self, run_rng(seed, run, s.stream)).items():
                        setattr(e, name, getattr(e, name) + value)
        return e


#: SensorErrors fields copied from the table as they are (densities, not draws)
_PROCESS_FIELDS = ("gyro_arw", "accel_vrw", "gyro_bi_sigma", "gyro_rrw", "accel_bi_sigma", "accel_rrw",
                   "gyro_quantum", "accel_quantum")


def _offdiag(six: np.ndarray) -> np.ndarray:
    return _src._offdiag(six)


# ----------------------------------------------------------------- parameter vector
#: ``PARAM_BLOCKS``, ``N_PARAMS``: the layout of the 45 constant error parameters
#: stacked into one vector ``theta`` (SI), see :data:`rins_cal.sources.PARAM_BLOCKS`.
#: which parameter blocks make up each error source (random walk: none)
SOURCE_BLOCKS = {s.name: s.blocks for s in REGISTRY}
__all__ += ["PARAM_BLOCKS", "N_PARAMS", "SOURCE_BLOCKS", "to_vector", "from_vector", "prior_covariance",
            "repeatability_covariance", "THERMAL_READINGS", "QUANTISERS"]


def to_vector(e: SensorErrors) -> np.ndarray:
    """Stack the constant errors of a realisation into ``theta`` (45,)."""
    th = np.zeros(N_PARAMS)
    th[PARAM_BLOCKS["gyro_bias"]] = e.gyro_bias
    th[PARAM_BLOCKS["gyro_scale"]] = e.gyro_scale
    th[PARAM_BLOCKS["gyro_misalign"]] = [e.gyro_misalign[i, j] for i, j in OFFDIAG]
    th[PARAM_BLOCKS["accel_bias"]] = e.accel_bias
    th[PARAM_BLOCKS["accel_scale"]] = e.accel_scale
    th[PARAM_BLOCKS["accel_misalign"]] = [e.accel_misalign[i, j] for i, j in OFFDIAG]
    th[PARAM_BLOCKS["thermal"]] = np.asarray(e.thermal).ravel()
    th[PARAM_BLOCKS["magnetic"]] = np.asarray(e.magnetic).ravel()
    th[PARAM_BLOCKS["init_att"]] = e.init_att
    return th


def from_vector(theta, *, gyro_arw: float = 0.0, accel_vrw: float = 0.0,
                thermal_tau: float = 3.0 * 3600.0) -> SensorErrors:
    """Inverse of :func:`to_vector`; the noise densities and T_th are not in ``theta``."""
    th = np.asarray(theta, dtype=float)
    b = PARAM_BLOCKS
    return SensorErrors(
        gyro_bias=th[b["gyro_bias"]].copy(), gyro_scale=th[b["gyro_scale"]].copy(),
        gyro_misalign=_offdiag(th[b["gyro_misalign"]]), gyro_arw=gyro_arw,
        accel_bias=th[b["accel_bias"]].copy(), accel_scale=th[b["accel_scale"]].copy(),
        accel_misalign=_offdiag(th[b["accel_misalign"]]), accel_vrw=accel_vrw,
        thermal=th[b["thermal"]].reshape(3, 3).copy(), thermal_tau=thermal_tau,
        magnetic=th[b["magnetic"]].reshape(3, 3).copy(), init_att=th[b["init_att"]].copy())


def prior_covariance(table: ErrorTable, *, turn_on: str = "calibration") -> np.ndarray:
    """Covariance (45, 45) of ``theta`` under :meth:`ErrorTable.draw` (``draw = "normal"``),
    with the model structure: the cathode layout places the thermal variances, an
    isotropic magnetic sensitivity correlates the three diagonal entries fully.
    Parameters fixed by the table (``fixed``) have zero variance. ``turn_on = "mission"``
    adds the turn-on repeatability (the calibration turn-on's prior does not have it)."""
    if table.draw_mode != "normal":
        raise ValueError("a prior covariance exists only for draw = 'normal'")
    p = np.zeros((N_PARAMS, N_PARAMS))
    for s in REGISTRY:
        if s.kind == "constant" and not s.mission_only:
            p += s.second_moment(table)
    for name in table.fixed:
        if name in PARAM_BLOCKS:
            blk = PARAM_BLOCKS[name]
            p[blk, :] = 0.0
            p[:, blk] = 0.0
    if turn_on == "mission":
        p += repeatability_covariance(table)
    return p


def repeatability_covariance(table: ErrorTable) -> np.ndarray:
    """Covariance (45, 45) of the turn-on repeatability (mission minus calibration turn-on)."""
    p = np.zeros((N_PARAMS, N_PARAMS))
    for s in REGISTRY:
        if s.mission_only:
            p += s.second_moment(table)
    return p
