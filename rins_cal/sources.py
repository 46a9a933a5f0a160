"""One declaration per error source: what the truth model, the scenario reader, the
linear engine, the budget and the reports read about it.

In the spirit of ``scipy.stats``: a source declares only what is specific to it, the
generic machinery does the rest.

* ``keys``: the scenario ``[errors]`` keys it owns, each with its :class:`ErrorTable`
  field, its dimension (:mod:`rins_cal.units`), its display unit and its check
  (``"sigma"``: >= 0; ``"time"``, ``"quantum"``: > 0). The first ``sigma`` (or quantum) key is the
  source's magnitude (what ``ErrorTable.only``/``scaled`` and the sweeps act on).
* ``kind``: how it enters the navigation error:

  - ``"constant"``: a random constant in the 45-parameter vector ``theta``
    (:data:`PARAM_BLOCKS`, ``blocks``); the default draw is per-axis normal on the
    ``truth`` field and the default second moment diagonal on ``blocks`` (``draw``,
    ``moment`` override them);
  - ``"white"``: white sensor noise (ARW, VRW), the engine's exact white-noise covariance;
  - ``"process"``: a linear stochastic process the linear engine carries as extra
    states (Gauss-Markov bias, rate random walk) or as an equivalent white forcing
    (quantisation); ``process(table)`` gives its :class:`Process` terms.

* ``stream``: the random stream of its draw (:func:`rins_cal.sensors.run_rng`), so one
  source's realisation never depends on another being on;
* ``calibrated``: whether a calibration can remove it (``False`` for turn-on
  repeatability and for the noise processes: an "after calibration" budget keeps their
  prior moment);
* ``mission_only``: drawn only for the mission turn-on (turn-on repeatability);
* ``label`` and the order of :data:`REGISTRY`: the budget row.

Adding a source: declare it here, add its term to the simulator kernel (truth) and its
tests; the scenario reader, ``ErrorTable``, the budget rows and the reports follow.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import units

__all__ = ["Key", "Process", "ErrorSource", "REGISTRY", "SOURCE", "PARAM_BLOCKS", "N_PARAMS", "OFFDIAG",
           "CATHODE_LAYOUTS", "PAPER_SOURCES", "source_keys", "magnitude_fields", "processes"]

#: index pairs of the six off-diagonal (misalignment) entries, row = sensor axis
OFFDIAG = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
#: cathode layouts: for each gyro (x, y, z), the IMU axis along which its cathode lies
CATHODE_LAYOUTS = {"yzx": (1, 2, 0), "zxy": (2, 0, 1), "zzz": (2, 2, 2), "xyz": (0, 1, 2)}
#: the quantiser models (``[errors] gyro_quantiser`` / ``accel_quantiser``; :mod:`rins_cal.processes`)
QUANTISERS = ("counter", "dithered")

#: Layout of the 45 constant error parameters stacked into one vector ``theta`` (SI).
#: Matrices are stacked row-major (``thermal[i, j]`` at ``start + 3 i + j``);
#: misalignments keep their six off-diagonal entries in :data:`OFFDIAG` order.
#: This is the common currency of the linear engine (sensitivities), the budget
#: (prior covariance) and the calibration (posterior covariance of the residual).
PARAM_BLOCKS: dict[str, slice] = {
    "gyro_bias": slice(0, 3),
    "gyro_scale": slice(3, 6),
    "gyro_misalign": slice(6, 12),
    "accel_bias": slice(12, 15),
    "accel_scale": slice(15, 18),
    "accel_misalign": slice(18, 24),
    "thermal": slice(24, 33),
    "magnetic": slice(33, 42),
    "init_att": slice(42, 45),
}
N_PARAMS = 45


@dataclass(frozen=True)
class Key:
    """One ``[errors]`` key of a scenario file."""

    key: str
    field: str            # ErrorTable field (SI)
    dim: str              # dimension for rins_cal.units.parse_quantity
    unit: str             # display unit (a key of units.UNITS)
    check: str = "sigma"  # "sigma" (>= 0), "time" / "quantum" (> 0)
    fixable: bool = False  # a list of three per-axis values fixes the realisation


@dataclass(frozen=True)
class Process:
    """A stochastic term the linear engine carries (SI, isotropic over the three axes).

    ``kind``: ``"gauss-markov"`` (b' = -b/tau + w, stationary sigma, starts stationary),
    ``"random-walk"`` (b' = w, density ``sigma``, starts at 0), ``"quantisation"``
    (increments counted in quanta ``sigma`` with the remainder carried at sample interval
    ``dt``: a bounded, uniform accumulated error of variance sigma^2/12, see
    :mod:`rins_cal.linear.process`). ``sensor``: ``"gyro"`` or ``"accel"``."""

    sensor: str
    kind: str
    sigma: float
    tau: float = 0.0


@dataclass(frozen=True)
class ErrorSource:
    name: str
    label: str
    kind: str
    keys: tuple[Key, ...] = ()
    blocks: tuple[str, ...] = ()
    truth: tuple[str, ...] = ()          # SensorErrors fields it sets
    stream: int | None = None
    calibrated: bool = True
    mission_only: bool = False
    paper: bool = False                  # a row of the paper's Table 5
    draw: Callable | None = None         # (table, rng) -> {SensorErrors field: value}
    moment: Callable | None = None       # table -> (45, 45) second-moment contribution
    process: Callable | None = None      # table -> tuple[Process, ...]
    extra_fields: tuple[str, ...] = field(default=())   # magnitude fields without a key

    @functools.cached_property       # a frozen declaration: computed once (each draw asks)
    def magnitude_keys(self) -> tuple[Key, ...]:
        return tuple(k for k in self.keys if k.check in ("sigma", "quantum"))

    @functools.cached_property
    def fields(self) -> tuple[str, ...]:
        """The ErrorTable magnitude fields (zeroed by ``only``, scaled by ``scaled``)."""
        return tuple(k.field for k in self.magnitude_keys) + self.extra_fields

    @property
    def unit(self) -> str:
        return self.magnitude_keys[0].unit

    @property
    def factor(self) -> float:
        return units.UNITS[self.unit]

    def active(self, table) -> bool:
        return any(getattr(table, f) != 0 for f in self.fields) or any(
            f in getattr(table, "fixed", {}) for f in self.truth)

    # generic parts ---------------------------------------------------------------
    def sample(self, table, rng) -> dict:
        """This source's part of a realisation: {SensorErrors field: value}."""
        if self.draw is not None:
            return self.draw(table, rng)
        if self.kind != "constant":
            return {}
        (f,) = self.truth
        sigma = getattr(table, self.fields[0])
        n = _block_size(self.blocks[0])
        return {f: _normal(table, rng, sigma, n)}

    def second_moment(self, table) -> np.ndarray:
        """E[theta theta^T] contribution (45, 45) of this source under ``draw = 'normal'``."""
        p = np.zeros((N_PARAMS, N_PARAMS))
        if self.kind != "constant":
            return p
        if self.moment is not None:
            return self.moment(table)
        s = PARAM_BLOCKS[self.blocks[0]]
        p[s, s] = np.eye(s.stop - s.start) * getattr(table, self.fields[0]) ** 2
        return p


def _block_size(block: str) -> int:
    s = PARAM_BLOCKS[block]
    return s.stop - s.start


def _normal(table, rng, sigma, shape):
    if table.draw_mode == "fixed":
        return np.full(shape, sigma)
    return rng.standard_normal(shape) * sigma


def _offdiag(six) -> np.ndarray:
    m = np.zeros((3, 3))
    for (i, j), v in zip(OFFDIAG, six):
        m[i, j] = v
    return m


# ------------------------------------------------------------------ specific draws
def _misalign(name):
    def draw(table, rng):
        return {name: _offdiag(_normal(table, rng, getattr(table, name), 6))}
    return draw


def _thermal_draw(table, rng):
    if table.thermal_model == "cathode":
        g = np.zeros((3, 3))
        g[np.arange(3), CATHODE_LAYOUTS[table.cathode]] = _normal(table, rng, table.thermal, 3)
    else:
        g = _normal(table, rng, table.thermal, (3, 3))
    return {"thermal": g}


def _thermal_moment(table):
    p = np.zeros((N_PARAMS, N_PARAMS))
    t0 = PARAM_BLOCKS["thermal"].start
    if table.thermal_model == "cathode":
        for i, j in enumerate(CATHODE_LAYOUTS[table.cathode]):
            p[t0 + 3 * i + j, t0 + 3 * i + j] = table.thermal ** 2
    else:
        s = PARAM_BLOCKS["thermal"]
        p[s, s] = np.eye(9) * table.thermal ** 2
    return p


def _magnetic_draw(table, rng):
    if table.magnetic_model == "isotropic":
        return {"magnetic": np.eye(3) * _normal(table, rng, table.magnetic, 1)[0]}
    if table.magnetic_model == "per-axis":
        return {"magnetic": np.diag(_normal(table, rng, table.magnetic, 3))}
    return {"magnetic": _normal(table, rng, table.magnetic, (3, 3))}


def _magnetic_moment(table):
    p = np.zeros((N_PARAMS, N_PARAMS))
    m0 = PARAM_BLOCKS["magnetic"].start
    dia = [m0, m0 + 4, m0 + 8]
    if table.magnetic_model == "isotropic":
        for i in dia:
            for j in dia:
                p[i, j] = table.magnetic ** 2
    elif table.magnetic_model == "per-axis":
        for i in dia:
            p[i, i] = table.magnetic ** 2
    else:
        s = PARAM_BLOCKS["magnetic"]
        p[s, s] = np.eye(9) * table.magnetic ** 2
    return p


def _init_draw(table, rng):
    phi = _normal(table, rng, 1.0, 3) if table.draw_mode == "normal" else np.ones(3)
    return {"init_att": phi * np.array([table.init_tilt, table.init_tilt, table.init_heading])}


def _init_moment(table):
    p = np.zeros((N_PARAMS, N_PARAMS))
    i0 = PARAM_BLOCKS["init_att"].start
    p[i0, i0] = p[i0 + 1, i0 + 1] = table.init_tilt ** 2
    p[i0 + 2, i0 + 2] = table.init_heading ** 2
    return p


def _repeat(sensor):
    """Turn-on repeatability: the mission turn-on's bias and scale factor differ from the
    calibration turn-on's by a zero-mean normal draw of the repeatability sigma (per axis)."""
    bias, scale = f"{sensor}_bias", f"{sensor}_scale"

    def draw(table, rng):
        db = _normal(table, rng, getattr(table, bias + "_repeat"), 3)
        ds = _normal(table, rng, getattr(table, scale + "_repeat"), 3)
        return {bias: db, scale: ds}

    def moment(table):
        p = np.zeros((N_PARAMS, N_PARAMS))
        for blk in (bias, scale):
            s = PARAM_BLOCKS[blk]
            p[s, s] = np.eye(3) * getattr(table, blk + "_repeat") ** 2
        return p
    return draw, moment


def _gm(sensor):
    def proc(table):
        sig, tau = getattr(table, f"{sensor}_bi_sigma"), getattr(table, f"{sensor}_bi_tau")
        return (Process(sensor, "gauss-markov", sig, tau),) if sig > 0 else ()
    return proc


def _rrw(sensor):
    def proc(table):
        k = getattr(table, f"{sensor}_rrw")
        return (Process(sensor, "random-walk", k),) if k > 0 else ()
    return proc


def _quantum(sensor):
    def proc(table):
        q = getattr(table, f"{sensor}_quantum")
        return (Process(sensor, "quantisation", q),) if q > 0 else ()
    return proc


_rg, _mg = _repeat("gyro"), _repeat("accel")

#: every error source, in budget-row order: the paper's Table 5 first (its order), then
#: the realistic instrument's.
REGISTRY: tuple[ErrorSource, ...] = (
    ErrorSource("gyro_bias", "Gyro constant bias", "constant",
                (Key("gyro_bias", "gyro_bias", "rate", "deg/h", fixable=True),),
                ("gyro_bias",), ("gyro_bias",), stream=0, paper=True),
    ErrorSource("gyro_scale_factor", "Gyro scale factor", "constant",
                (Key("gyro_scale_factor", "gyro_scale", "ratio", "ppm", fixable=True),),
                ("gyro_scale",), ("gyro_scale",), stream=1, paper=True),
    ErrorSource("gyro_misalignment", "Gyro installation (misalignment)", "constant",
                (Key("gyro_misalignment", "gyro_misalign", "angle", "arcsec"),),
                ("gyro_misalign",), ("gyro_misalign",), stream=2, paper=True, draw=_misalign("gyro_misalign")),
    ErrorSource("gyro_random_walk", "Gyro random walk", "white",
                (Key("gyro_random_walk", "gyro_arw", "angle random walk", "deg/sqrt(h)"),),
                (), ("gyro_arw",), calibrated=False, paper=True),
    ErrorSource("thermal_gradient", "Temperature gradient", "constant",
                (Key("thermal_gradient", "thermal", "thermal sensitivity", "deg/h/g"),
                 Key("thermal_time_constant", "thermal_tau", "time", "h", check="time")),
                ("thermal",), ("thermal",), stream=4, paper=True, draw=_thermal_draw, moment=_thermal_moment),
    ErrorSource("geomagnetic", "Geomagnetic field", "constant",
                (Key("magnetic_sensitivity", "magnetic", "magnetic sensitivity", "deg/h/G"),),
                ("magnetic",), ("magnetic",), stream=5, paper=True, draw=_magnetic_draw, moment=_magnetic_moment),
    ErrorSource("accel_bias", "Accelerometer bias", "constant",
                (Key("accel_bias", "accel_bias", "acceleration", "ug", fixable=True),),
                ("accel_bias",), ("accel_bias",), stream=6, paper=True),
    ErrorSource("accel_scale_factor", "Accelerometer scale factor", "constant",
                (Key("accel_scale_factor", "accel_scale", "ratio", "ppm", fixable=True),),
                ("accel_scale",), ("accel_scale",), stream=7, paper=True),
    ErrorSource("accel_misalignment", "Accelerometer installation (misalignment)", "constant",
                (Key("accel_misalignment", "accel_misalign", "angle", "arcsec"),),
                ("accel_misalign",), ("accel_misalign",), stream=8, paper=True, draw=_misalign("accel_misalign")),
    ErrorSource("initial_attitude", "Initial attitude", "constant",
                (Key("initial_tilt", "init_tilt", "angle", "mil"), Key("initial_heading", "init_heading", "angle", "mil")),
                ("init_att",), ("init_att",), stream=9, paper=True, draw=_init_draw, moment=_init_moment),
    # ---- realistic instrument (SPEC "Realistic instrument")
    ErrorSource("accel_random_walk", "Accelerometer white noise (VRW)", "white",
                (Key("accel_random_walk", "accel_vrw", "velocity random walk", "m/s/sqrt(h)"),),
                (), ("accel_vrw",), calibrated=False),
    ErrorSource("gyro_bias_instability", "Gyro bias instability (Gauss-Markov)", "process",
                (Key("gyro_bias_instability", "gyro_bi_sigma", "rate", "deg/h"),
                 Key("gyro_bias_correlation_time", "gyro_bi_tau", "time", "h", check="time")),
                (), ("gyro_bi_sigma",), calibrated=False, process=_gm("gyro")),
    ErrorSource("gyro_rate_random_walk", "Gyro rate random walk", "process",
                (Key("gyro_rate_random_walk", "gyro_rrw", "rate random walk", "deg/h/sqrt(h)"),),
                (), ("gyro_rrw",), calibrated=False, process=_rrw("gyro")),
    ErrorSource("accel_bias_instability", "Accelerometer bias instability (Gauss-Markov)", "process",
                (Key("accel_bias_instability", "accel_bi_sigma", "acceleration", "ug"),
                 Key("accel_bias_correlation_time", "accel_bi_tau", "time", "h", check="time")),
                (), ("accel_bi_sigma",), calibrated=False, process=_gm("accel")),
    ErrorSource("accel_rate_random_walk", "Accelerometer rate random walk", "process",
                (Key("accel_rate_random_walk", "accel_rrw", "acceleration random walk", "ug/sqrt(h)"),),
                (), ("accel_rrw",), calibrated=False, process=_rrw("accel")),
    ErrorSource("gyro_quantisation", "Gyro quantisation (angle increments)", "process",
                (Key("gyro_quantum", "gyro_quantum", "angle", "arcsec", check="quantum"),),
                (), ("gyro_quantum",), calibrated=False, process=_quantum("gyro")),
    ErrorSource("accel_quantisation", "Accelerometer quantisation (velocity increments)", "process",
                (Key("accel_quantum", "accel_quantum", "velocity", "mm/s", check="quantum"),),
                (), ("accel_quantum",), calibrated=False, process=_quantum("accel")),
    ErrorSource("gyro_turn_on", "Gyro turn-on repeatability (bias, scale factor)", "constant",
                (Key("gyro_bias_repeatability", "gyro_bias_repeat", "rate", "deg/h"),
                 Key("gyro_scale_factor_repeatability", "gyro_scale_repeat", "ratio", "ppm")),
                ("gyro_bias", "gyro_scale"), ("gyro_bias", "gyro_scale"), stream=20, calibrated=False,
                mission_only=True, draw=_rg[0], moment=_rg[1]),
    ErrorSource("accel_turn_on", "Accelerometer turn-on repeatability (bias, scale factor)", "constant",
                (Key("accel_bias_repeatability", "accel_bias_repeat", "acceleration", "ug"),
                 Key("accel_scale_factor_repeatability", "accel_scale_repeat", "ratio", "ppm")),
                ("accel_bias", "accel_scale"), ("accel_bias", "accel_scale"), stream=21, calibrated=False,
                mission_only=True, draw=_mg[0], moment=_mg[1]),
)
SOURCE: dict[str, ErrorSource] = {s.name: s for s in REGISTRY}
#: the ten error sources of the paper's Table 5, in its order
PAPER_SOURCES = tuple(s.name for s in REGISTRY if s.paper)


def source_keys() -> dict[str, Key]:
    """Every scenario ``[errors]`` key of every source."""
    return {k.key: k for s in REGISTRY for k in s.keys}


def magnitude_fields() -> tuple[str, ...]:
    return tuple(f for s in REGISTRY for f in s.fields)


def processes(table) -> tuple[Process, ...]:
    """The process terms (linear engine's extra states / forcing) of a table."""
    return tuple(p for s in REGISTRY if s.process is not None for p in s.process(table))
