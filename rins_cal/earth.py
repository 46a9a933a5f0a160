"""WGS-84 Earth: radii, normal gravity, Earth and transport rates, geomagnetic field.

Frames: n is local-level ENU (East, North, Up). Latitude ``lat`` and longitude
``lon`` in radians, height ``alt`` in metres. Functions accept scalars or arrays of
matching shape; vectors come back with a trailing axis of 3 (``(3,)`` or ``(n, 3)``).
"""
from __future__ import annotations

import datetime as _dt
import functools
import math

import numpy as np

from . import units

__all__ = [
    "A", "F", "E2", "B", "RATE", "GAMMA_E", "K_SOMIGLIANA",
    "principal_radii", "gravity", "gravity_n", "earth_rate_n", "transport_rate_n",
    "mean_radius", "schuler_frequency", "magnetic_field_n", "Site",
]

#: WGS-84 semi-major axis, m
A = 6378137.0
#: WGS-84 flattening
F = 1.0 / 298.257223563
#: first eccentricity squared (the SPEC value)
E2 = 0.00669437999013
#: semi-minor axis, m
B = A * (1.0 - F)
#: Earth rotation rate, rad/s
RATE = 7.292115e-5
#: normal gravity at the equator, m/s^2 (Somigliana)
GAMMA_E = 9.7803253359
#: Somigliana constant k
K_SOMIGLIANA = 0.00193185265241
# free-air gradient terms of the WGS-84 height correction (Titterton & Weston eq. 3.91 form)
_M = RATE ** 2 * A ** 2 * B / 3.986004418e14


def principal_radii(lat, alt=0.0):
    """Meridian (north) and prime-vertical (east) radii of curvature plus height, m.

    Returns ``(rn, re)`` with ``rn = M + alt`` and ``re = N + alt``.
    """
    s2 = np.sin(lat) ** 2
    w = 1.0 - E2 * s2
    re = A / np.sqrt(w)
    rn = re * (1.0 - E2) / w
    return rn + alt, re + alt


def mean_radius(lat, alt=0.0):
    """Gaussian mean radius sqrt(M N) + alt, the R of the closed-form Schuler results, m."""
    rn, re = principal_radii(lat, 0.0)
    return np.sqrt(rn * re) + alt


def gravity(lat, alt=0.0):
    """Magnitude of WGS-84 normal gravity (Somigliana, with the second-order height
    correction), m/s^2. gravity(36.35 deg, 0) = 9.79849."""
    s2 = np.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A * (1.0 + F + _M - 2.0 * F * s2) * alt + 3.0 / A ** 2 * alt ** 2)


def gravity_n(lat, alt=0.0):
    """Normal gravity vector in ENU, ``(..., 3)``: (0, 0, -g). (The small north
    component of the normal gravity above the ellipsoid is neglected.)"""
    g = np.asarray(gravity(lat, alt), dtype=float)
    out = np.zeros(g.shape + (3,))
    out[..., 2] = -g
    return out


def earth_rate_n(lat):
    """Earth rate seen in ENU, ``(..., 3)``: (0, W cos L, W sin L), rad/s."""
    lat = np.asarray(lat, dtype=float)
    out = np.zeros(lat.shape + (3,))
    out[..., 1] = RATE * np.cos(lat)
    out[..., 2] = RATE * np.sin(lat)
    return out


def transport_rate_n(lat, vel_n, alt=0.0):
    """Transport rate w_en in ENU for velocity ``vel_n`` (E, N, U), rad/s."""
    vel_n = np.asarray(vel_n, dtype=float)
    rn, re = principal_radii(lat, alt)
    out = np.empty(vel_n.shape)
    out[..., 0] = -vel_n[..., 1] / rn
    out[..., 1] = vel_n[..., 0] / re
    out[..., 2] = vel_n[..., 0] * np.tan(lat) / re
    return out


def schuler_frequency(lat, alt=0.0):
    """sqrt(g/R), rad/s (R the Gaussian mean radius)."""
    return np.sqrt(gravity(lat, alt) / mean_radius(lat, alt))


def magnetic_field_n(lat, lon, alt, date: _dt.date | _dt.datetime, model: str = "igrf"):
    """Main geomagnetic field in ENU at a site and date, tesla, shape (3,).

    Uses the maintained IGRF implementation of the ``ppigrf`` package (IGRF-14 coefficients).
    ``model`` is ``"igrf"``; kept as a keyword so other field models can be added.
    At Daejeon (36.35 N, 127.38 E, 100 m) on 2023-01-01 this gives
    E = -4500, N = 30108, U = -40346 nT.
    """
    if model != "igrf":
        raise ValueError(f"unknown geomagnetic model {model!r}; known: 'igrf'")
    if not isinstance(date, _dt.datetime):
        date = _dt.datetime(date.year, date.month, date.day)
    key = f"{_ppigrf_version()}|{float(lat)!r}|{float(lon)!r}|{float(alt)!r}|{date.isoformat()}"
    nt = _FIELD_CACHE.get(key) or _disk_cache().get(key)
    if nt is None:
        import ppigrf  # imported here, and only on a cache miss: it imports pandas (about 0.5 s)

        # ppigrf.igrf takes geodetic lon, lat in degrees and height in km, returns nT (E, N, U)
        be, bn, bu = ppigrf.igrf(math.degrees(lon), math.degrees(lat), alt / 1000.0, date)
        nt = [float(np.ravel(be)[0]), float(np.ravel(bn)[0]), float(np.ravel(bu)[0])]
        _store_field(key, nt)
    _FIELD_CACHE[key] = nt
    return np.array(nt) * units.NT


#: IGRF values (nT, E N U) by ppigrf version, site and date: in this process, and on disk
#: in ``$XDG_CACHE_HOME/rins-cal/igrf.json`` so a fresh command need not import pandas
#: (JSON keeps a float64 exactly, so a cached value is the computed one bit for bit).
_FIELD_CACHE: dict[str, list[float]] = {}


@functools.cache
def _ppigrf_version() -> str:
    """ppigrf's installed version, read from the name of its ``.dist-info`` folder beside
    the package (``importlib.metadata`` costs a fresh command 50-100 ms of imports and
    scanning), else from ``importlib.metadata``; once a process (the folder scan cost every
    simulation that takes its field from the scenario some 0.7 ms)."""
    import importlib.util
    import os
    try:
        spec = importlib.util.find_spec("ppigrf")
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        site = os.path.dirname(os.path.dirname(spec.origin))
        try:
            found = [n[7:-10] for n in os.listdir(site) if n.startswith("ppigrf-") and n.endswith(".dist-info")]
        except OSError:
            found = []
        if len(found) == 1:
            return found[0]
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("ppigrf")
    except PackageNotFoundError:  # pragma: no cover - a source checkout of ppigrf
        return "unknown"


def _field_cache_path():
    from .caches import cache_dir
    return cache_dir() / "igrf.json"


def _disk_cache() -> dict:
    import json
    try:
        doc = json.loads(_field_cache_path().read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict):
        return {}
    return {k: v for k, v in doc.items() if isinstance(v, list) and len(v) == 3
            and all(isinstance(x, float) and math.isfinite(x) for x in v)}


def _store_field(key: str, nt: list[float]) -> None:
    """Add one value to the disk cache; a cache that cannot be written is skipped silently."""
    import json
    from .outputs import atomic_write_text
    path = _field_cache_path()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        doc = _disk_cache()
        doc[key] = nt
        atomic_write_text(path, json.dumps(doc, indent=0))
    except OSError:
        pass


class Site:
    """A static site: latitude, longitude (rad), height (m), with its derived quantities."""

    __slots__ = ("lat", "lon", "alt")

    def __init__(self, lat: float, lon: float, alt: float = 0.0):
        if not -math.pi / 2 < lat < math.pi / 2:
            raise ValueError(f"latitude {math.degrees(lat):.6g} deg is outside (-90, 90) deg")
        self.lat = float(lat)
        self.lon = float(lon)
        self.alt = float(alt)

    @property
    def g(self) -> float:
        return float(gravity(self.lat, self.alt))

    @property
    def w_ie_n(self) -> np.ndarray:
        return earth_rate_n(self.lat)

    @property
    def g_n(self) -> np.ndarray:
        return gravity_n(self.lat, self.alt)

    @property
    def radius(self) -> float:
        return float(mean_radius(self.lat, self.alt))

    def __repr__(self) -> str:
        return (f"Site(lat={math.degrees(self.lat):.6f} deg, lon={math.degrees(self.lon):.6f} deg, "
                f"alt={self.alt:g} m)")
