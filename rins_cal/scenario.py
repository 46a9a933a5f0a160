"""Scenarios: site, date, duration, sample rate, rotation scheme and error table.

The paper's setup ships as the preset ``jo2023`` (Table 3 and Table 4 of Jo & Park 2023,
at Daejeon). A scenario file (TOML)::

    [scenario]
    name = "jo2023"
    duration = "100 h"
    rate = "100 Hz"
    scheme = "jo2023-16"      # a preset name or a path, relative to this file
    seed = 2023
    runs = 50

    [site]
    latitude = "36.35 deg"
    longitude = "127.38 deg"
    height = "100 m"
    date = 2023-01-01

    [errors]                  # 1-sigma per axis, see rins_cal.sensors.ErrorTable
    gyro_bias = "0.01 deg/h"
    ...

The ``[errors]`` keys, their units and checks come from the source declarations
(:data:`rins_cal.sources.REGISTRY`); the realistic instrument adds e.g.
``gyro_bias_instability`` / ``gyro_bias_correlation_time``, ``gyro_rate_random_walk``
(deg/h/sqrt(h)), ``gyro_quantum`` (arcsec), ``accel_quantum`` (mm/s), ``accel_random_walk``
(ug/sqrt(Hz)), ``*_repeatability`` (turn-on repeatability), ``thermal_reading``
(``"lag"`` or ``"paper"``) and ``gyro_quantiser`` / ``accel_quantiser`` (``"counter"``, the
default, or ``"dithered"``: rins_cal.processes). Sigmas must be finite and >= 0, time constants and quanta > 0
(leave a key out for its default: no quantisation, 1 h). The preset ``realistic-rlg`` has
them all.
"""
from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import earth
from .config import InputError, Table, find_file_or_preset, load_toml, preset_names
from .scheme import Scheme, load_scheme
from .instrument import read_instrument
from .sensors import QUANTISERS, THERMAL_READINGS, ErrorTable
from .sources import source_keys

__all__ = ["Scenario", "load_scenario", "scenario_preset_names", "ERROR_KEYS"]


@dataclass
class Scenario:
    """Everything a run needs except the random draw."""

    name: str
    site: earth.Site
    date: dt.date
    duration: float                 # s
    rate_hz: float                  # IMU sample rate
    scheme: Scheme
    errors: ErrorTable
    seed: int = 0
    runs: int = 1
    mat_nb: np.ndarray = field(default_factory=lambda: np.eye(3))   # vehicle attitude
    source: str = ""
    instrument: object = None       # rins_cal.instrument.Instrument: [turntable], [base], [timing]

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def n_samples(self) -> int:
        return int(round(self.duration * self.rate_hz))

    def field_n(self) -> np.ndarray:
        """Geomagnetic field at the site and date, ENU, tesla (IGRF)."""
        return earth.magnetic_field_n(self.site.lat, self.site.lon, self.site.alt, self.date)

    def timeline(self, duration: float | None = None):
        return self.scheme.timeline(self.duration if duration is None else duration)

    def with_(self, **kw) -> "Scenario":
        return replace(self, **kw)


#: [errors] keys: (ErrorTable field, dimension), from the source declarations
#: (:data:`rins_cal.sources.REGISTRY`: each key's unit, check and source live there)
ERROR_KEYS = {k: (d.field, d.dim) for k, d in source_keys().items()}
_FIXABLE = {k: 3 for k, d in source_keys().items() if d.fixable}
_CHECK_FIX = {"sigma": "give zero or a positive 1-sigma value",
              "time": "give a positive time, e.g. '1 h' (leave the key out to use the default)",
              "quantum": "give a positive quantum, or leave the key out for no quantisation"}

_PRESET_PKG = "rins_cal.presets.scenarios"


def scenario_preset_names() -> list[str]:
    return preset_names(_PRESET_PKG)


def load_scenario(name_or_path="jo2023") -> Scenario:
    """Load a scenario file or a shipped preset (``jo2023``); raises :class:`InputError`."""
    p = find_file_or_preset(name_or_path, _PRESET_PKG, "scenario")
    return scenario_from_dict(load_toml(p), p)


def scenario_from_dict(data: dict, source) -> Scenario:
    root = Table(data, source)
    sc = root.table("scenario")
    name = sc.string("name", Path(str(source)).stem)
    duration = sc.quantity("duration", "time", positive=True)
    rate_hz = sc.quantity("rate", "frequency", "100 Hz", positive=True)
    scheme_ref = sc.string("scheme", "jo2023-16")
    seed = sc.integer("seed", 0, minimum=0)
    runs = sc.integer("runs", 1, minimum=1)
    heading = sc.quantity("vehicle_heading", "angle", "0 deg")
    sc.check_unknown()
    ref = Path(scheme_ref)
    if ref.suffix == ".toml" and not ref.is_absolute():
        ref = Path(str(source)).parent / ref
    try:
        scheme = load_scheme(ref if ref.suffix == ".toml" else scheme_ref)
    except InputError as exc:
        if exc.source is None:
            exc = InputError(exc.message, source=source, key="scenario.scheme", fix=exc.fix)
        raise exc from None

    st = root.table("site")
    lat = st.quantity("latitude", "angle")
    if not -math.pi / 2 < lat < math.pi / 2:
        raise st.error("latitude", f"{math.degrees(lat):g} deg is outside (-90, 90) deg")
    lon = st.quantity("longitude", "angle")
    alt = st.quantity("height", "length", "0 m")
    date = st.raw("date", dt.date(2023, 1, 1))
    if isinstance(date, dt.datetime):
        date = date.date()
    if not isinstance(date, dt.date):
        raise st.error("date", f"expected a TOML date like 2023-01-01, got {date!r}", fix="write date = 2023-01-01")
    st.check_unknown()

    et = root.table("errors", {})
    kw: dict = {}
    fixed: dict = {}
    for key, decl in source_keys().items():
        fname, dim = decl.field, decl.dim
        if not et.has(key):
            continue
        value = et.raw(key)
        if isinstance(value, list):
            if key not in _FIXABLE or len(value) != _FIXABLE[key]:
                raise et.error(key, "a list of per-axis values is accepted only for "
                               + ", ".join(_FIXABLE) + " (three values)")
            vals = []
            for i, v in enumerate(value):
                sub = Table({key: v}, source, "errors")
                vals.append(_checked(sub, key, dim, "finite"))
            fixed[fname] = np.array(vals)
            kw[fname] = float(np.max(np.abs(vals)))
        else:
            kw[fname] = _checked(et, key, dim, decl.check)
    kw["thermal_model"] = et.string("thermal_model", "cathode", choices=("cathode", "full"))
    kw["cathode"] = et.string("cathode_axes", "yzx", choices=("yzx", "zxy", "zzz", "xyz"))
    kw["magnetic_model"] = et.string("magnetic_model", "per-axis", choices=("isotropic", "per-axis", "full"))
    kw["draw_mode"] = et.string("draw", "normal", choices=("normal", "fixed"))
    kw["thermal_reading"] = et.string("thermal_reading", "lag", choices=THERMAL_READINGS)
    for qkey in ("gyro_quantiser", "accel_quantiser"):
        kw[qkey] = et.string(qkey, "counter", choices=QUANTISERS)
    et.check_unknown()
    instrument = read_instrument(root, source, rate_hz)
    root.check_unknown()
    errors = ErrorTable(fixed=fixed, **kw)
    mat_nb = np.array([[math.cos(heading), math.sin(heading), 0.0],
                       [-math.sin(heading), math.cos(heading), 0.0], [0.0, 0.0, 1.0]])
    return Scenario(name, earth.Site(lat, lon, alt), date, duration, rate_hz, scheme, errors, seed, runs,
                    mat_nb, str(source), instrument)


def _checked(table: Table, key: str, dim: str, check: str) -> float:
    """A quantity of ``[errors]``: finite, and >= 0 (a sigma) or > 0 (a time, a quantum)."""
    value = table.raw(key)
    si = table.quantity(key, dim)
    if not math.isfinite(si):
        raise table.error(key, f"must be a finite number, got {value!r}", fix=_CHECK_FIX.get(check, "give a number"))
    if check == "sigma" and si < 0:
        raise table.error(key, f"must not be negative, got {value!r}", fix=_CHECK_FIX[check])
    if check in ("time", "quantum") and not si > 0:
        raise table.error(key, f"must be positive, got {value!r}", fix=_CHECK_FIX[check])
    return si
