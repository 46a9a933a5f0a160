"""The realistic instrument as data: the [turntable], [base] and [timing] sections.

A scenario, scheme or procedure file may describe the table it runs on (a scenario's
sections apply to every run of it and win over the scheme's or procedure's)::

    [turntable]
    acceleration = "3 deg/s^2"         # angular-acceleration limit of every turn (0: instantaneous)
    jerk = "6 deg/s^3"                 # optional jerk limit (needs an acceleration)
    encoder = true                     # record the (outer, inner) encoder channel
    encoder_resolution = "0.36 arcsec" # one count (0: not quantised)
    encoder_noise = "0.2 arcsec"       # 1-sigma white noise
    encoder_offset = ["10 arcsec", "-4 arcsec"]   # zero offsets (outer, inner)
    nonorthogonality = "5 arcsec"      # inner axis out of the plane normal to the outer axis

    [base]                             # scenario only
    tilt_drift = ["0.5 arcsec/h", "-0.2 arcsec/h"]   # about the base x and y axes
    wobble_amplitude = ["1 arcsec", "0.5 arcsec", "0 arcsec"]   # about x, y, z
    wobble_frequency = ["0.2 Hz", "0.35 Hz", "0 Hz"]
    wobble_phase = ["0 deg", "90 deg", "0 deg"]      # optional
    lever_arm = ["0 m", "0 m", "0.15 m"]             # IMU centre from the wobble's axis, in b

    [timing]                           # scenario only
    jitter = "0.5 ms"                  # peak-to-peak time-stamp jitter (below the sample interval)
    drop_rate = 1e-5                   # probability that a record is lost, in [0, 1)

Values carry their units (``rins_cal.units``); a negative, infinite or not-a-number
value, a jerk without an acceleration, a jitter not below the sample interval or a drop
rate outside [0, 1) is an :class:`rins_cal.config.InputError` naming the file, the key and
the fix.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from typing import TYPE_CHECKING

from .config import InputError, Table

if TYPE_CHECKING:           # rins_cal.timing compiles kernels (numba): read only where a [timing] table is
    from .timing import Timing
# turntable (numba kernels) is imported where a table or base is built: reading a scheme needs it not

__all__ = ["Instrument", "read_instrument", "read_turntable"]

_SECTIONS = ("turntable", "base", "timing")


@dataclass(frozen=True)
class BaseSpec:
    """The [base] section: tilt drift (2,) rad/s, wobble amplitude / frequency / phase (3,), lever (3,) m."""

    tilt_drift: tuple = (0.0, 0.0)
    amplitude: tuple = (0.0, 0.0, 0.0)
    frequency: tuple = (0.0, 0.0, 0.0)
    phase: tuple = (0.0, 0.0, 0.0)
    lever: tuple = (0.0, 0.0, 0.0)

    def make(self, mat_nb0) -> TurntableBase:
        from .turntable import TurntableBase
        return TurntableBase(mat_nb0=np.asarray(mat_nb0, dtype=float), drift=[*self.tilt_drift, 0.0],
                             amp=list(self.amplitude), freq=list(self.frequency), phase=list(self.phase),
                             lever_b=list(self.lever))


@dataclass(frozen=True)
class Instrument:
    """What a scenario file says about the table, its base and the log's timing (None: absent)."""

    turntable: Turntable | None = None
    base: BaseSpec | None = None
    timing: Timing | None = None
    source: str = ""

    def make_base(self, scenario):
        """The base motion for ``scenario`` (its vehicle attitude as the mean), or None."""
        return None if self.base is None else self.base.make(scenario.mat_nb)

    @property
    def empty(self) -> bool:
        return self.turntable is None and self.base is None and self.timing is None


def _finite(tab: Table, key: str, value: float, *, positive=False) -> float:
    if not math.isfinite(value):
        raise tab.error(key, f"must be a finite number, got {tab.data[key]!r}", fix="give a finite value")
    if value < 0 or (positive and value == 0):
        raise tab.error(key, f"must be {'positive' if positive else 'zero or positive'}, got {tab.data[key]!r}",
                        fix="give a value greater than zero" if positive else "give zero or a positive value")
    return value


def _quantity(tab: Table, key: str, dim: str, default: float = 0.0, *, signed=False, positive=False) -> float:
    if not tab.has(key):
        return default
    v = tab.quantity(key, dim)
    if signed:
        if not math.isfinite(v):
            raise tab.error(key, f"must be a finite number, got {tab.data[key]!r}", fix="give a finite value")
        return v
    return _finite(tab, key, v, positive=positive)


def _vector(tab: Table, key: str, dim: str, n: int, *, signed=True, default=None) -> tuple:
    if not tab.has(key):
        return tuple([0.0] * n) if default is None else default
    raw = tab.raw(key)
    if not isinstance(raw, list) or len(raw) != n:
        example = ", ".join([f'"0 {_unit(dim)}"'] * n)
        raise tab.error(key, f"expected a list of {n} values with units, got {raw!r}",
                        fix=f"write e.g. {key} = [{example}]")
    out = []
    for i, v in enumerate(raw):
        sub = Table({f"{key}[{i}]": v}, tab.source, tab.prefix)
        out.append(_quantity(sub, f"{key}[{i}]", dim, signed=signed))
    return tuple(out)


def _unit(dim):
    from .units import units_of
    return units_of(dim)[0]


def read_turntable(root: Table) -> Turntable | None:
    """The [turntable] section of a scenario, scheme or procedure file (None if absent)."""
    if not root.has("turntable"):
        return None
    tab = root.table("turntable")
    accel = _quantity(tab, "acceleration", "angular acceleration")
    jerk = _quantity(tab, "jerk", "angular jerk")
    if jerk > 0 and accel <= 0:
        raise tab.error("jerk", "a jerk limit needs an acceleration limit",
                        fix="add acceleration = \"3 deg/s^2\" (or remove the jerk)")
    if tab.has("acceleration") and accel == 0:
        raise tab.error("acceleration", "an acceleration limit of zero cannot start a turn",
                        fix="give a positive value, or remove the key for instantaneous turns")
    if tab.has("jerk") and jerk == 0:
        raise tab.error("jerk", "a jerk limit of zero cannot change the acceleration",
                        fix="give a positive value, or remove the key")
    encoder = tab.boolean("encoder", False)
    res = _quantity(tab, "encoder_resolution", "angle")
    if tab.has("encoder_resolution") and res == 0:
        raise tab.error("encoder_resolution", "a resolution of zero", fix="give one count's angle, or remove the key")
    noise = _quantity(tab, "encoder_noise", "angle")
    offset = _vector(tab, "encoder_offset", "angle", 2)
    nonorth = _quantity(tab, "nonorthogonality", "angle", signed=True)
    if abs(nonorth) >= 0.1:
        raise tab.error("nonorthogonality", f"{tab.data['nonorthogonality']!r} is not a small angle",
                        fix="give the inner axis' departure from orthogonal, arcseconds to arcminutes")
    if (res > 0 or noise > 0 or tab.has("encoder_offset")) and not encoder:
        raise tab.error("encoder", "encoder readout parameters are given but the encoder channel is off",
                        fix="add encoder = true")
    tab.check_unknown()
    from .turntable import Turntable
    return Turntable(accel, jerk, encoder, res, noise, offset, nonorth)


def _read_base(root: Table) -> BaseSpec | None:
    if not root.has("base"):
        return None
    tab = root.table("base")
    drift = _vector(tab, "tilt_drift", "rate", 2)
    amp = _vector(tab, "wobble_amplitude", "angle", 3, signed=False)
    freq = _vector(tab, "wobble_frequency", "frequency", 3, signed=False)
    phase = _vector(tab, "wobble_phase", "angle", 3)
    lever = _vector(tab, "lever_arm", "length", 3)
    for i, (a, f) in enumerate(zip(amp, freq)):
        if a > 0 and f == 0:
            raise tab.error("wobble_frequency", f"axis {'xyz'[i]} has a wobble amplitude but a frequency of zero",
                            fix="give its frequency, or put a slow tilt in tilt_drift")
    tab.check_unknown()
    return BaseSpec(drift, amp, freq, phase, lever)


def _read_timing(root: Table, rate_hz: float | None) -> Timing | None:
    if not root.has("timing"):
        return None
    tab = root.table("timing")
    jitter = _quantity(tab, "jitter", "time")
    drop = 0.0
    if tab.has("drop_rate"):
        drop = tab.quantity("drop_rate", "ratio")
        if not (math.isfinite(drop) and 0 <= drop < 1):
            raise tab.error("drop_rate", f"must be in [0, 1), got {tab.data['drop_rate']!r}",
                            fix="give the probability that a record is lost, e.g. 1e-5")
    if rate_hz is not None and jitter >= 1.0 / rate_hz:
        raise tab.error("jitter", f"{tab.data['jitter']!r} is not below the sample interval {1.0 / rate_hz:g} s "
                        "(time stamps could run backwards)", fix=f"give a jitter below {1e3 / rate_hz:g} ms")
    tab.check_unknown()
    from .timing import Timing

    return Timing(jitter, drop)


def read_instrument(root: Table, source, rate_hz: float | None = None) -> Instrument | None:
    """The [turntable], [base] and [timing] sections of a scenario file (None if all absent);
    ``rate_hz`` checks the jitter against the sample interval."""
    if not any(root.has(s) for s in _SECTIONS):
        return None
    try:
        inst = Instrument(read_turntable(root), _read_base(root), _read_timing(root, rate_hz), str(source))
    except ValueError as exc:           # a model check the reader did not anticipate
        raise InputError(str(exc), source=source, fix="see docs/instrument.md") from None
    return inst
