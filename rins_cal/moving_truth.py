"""Independent truth kinematics of IMU data on a moving base (a moored ship).

Written apart from :mod:`rins_cal.simulate` to validate it, the navigator and the
alignment. Dense exact kinematics (plain numpy), then quadrature:

* the IMU point's displacement from the mooring point (north N, east E, up U, lever
  arm included, :meth:`rins_cal.moored.MooredMotion.imu_track`) defines its geodetic
  position ``lat = lat0 + N / (M0 + h0)``, ``lon = lon0 + E / ((N0 + h0) cos lat0)``,
  ``h = h0 + U`` (M0, N0 the radii at the mooring point), with exact first and second
  derivatives;
* the local-level velocity ``v_n = (lon' (N + h) cos lat, lat' (M + h), h')`` and its
  exact derivative (the radii's latitude derivatives included), the transport rate
  ``w_en = (-lat', lon' cos lat, lon' sin lat)``, the Earth rate at the current latitude;
* the attitude ``mat_ns = mat_nb(t) mat_bs(t)`` of the IMU relative to the local-level
  frame at its current position (the base motion times the known gimbal);
* the true rate and specific force in s:
  ``w_is_s = mat_sn (w_ie + w_en) + mat_sb w_nb_b + w_bs_s`` and
  ``f_s = mat_sn (v_n' + (2 w_ie + w_en) x v_n - g_n(lat, h))``;
* the increments ``dtheta_k = Int w_is_s``, ``dv_k = Int f_s`` over each sample by
  three-point Gauss-Legendre quadrature (exact to degree 5: for wave periods of
  seconds and the gimbal's 6 deg/s, the quadrature error is below round-off at 10 Hz
  and above; the gimbal's segment boundaries fall on sample boundaries, so every
  integrand is smooth inside a sample).

The simulator (:func:`rins_cal.simulate.simulate` with a base motion, and
:func:`simulate_moving` which calls it) computes the same physics compiled, in the same
frame; this module stays as its independent, plain-numpy check (``tests/test_moored.py``)
and gives the navigator its reference track.

The reference track (:func:`reference_track`) gives the IMU's true latitude and
longitude offsets, height and vertical velocity at the end of each sample: the truth
against which :func:`rins_cal.navigate.navigate` measures a moving-base run, and its
vertical-channel reference.
"""
from __future__ import annotations

import math

import numpy as np

from . import earth
from .moored import MooredMotion
from .rotation import mat_to_quat
from .scenario import Scenario
from .scheme import Timeline
from .sensors import SensorErrors

__all__ = ["imu_track", "kinematics", "reference_track", "ideal_increments", "simulate_moving", "GL3"]

#: three-point Gauss-Legendre nodes on [0, 1] and weights (sum 1)
GL3 = (np.array([0.5 - 0.5 * math.sqrt(0.6), 0.5, 0.5 + 0.5 * math.sqrt(0.6)]), np.array([5.0, 8.0, 5.0]) / 18.0)
_CHUNK = 1 << 15


def _radii_and_derivatives(lat, h):
    """Meridian M and prime-vertical N radii (without height) and dM/dlat, dN/dlat."""
    s = np.sin(lat)
    c = np.cos(lat)
    w = 1.0 - earth.E2 * s * s
    n = earth.A / np.sqrt(w)
    m = earth.A * (1.0 - earth.E2) / w ** 1.5
    dn = earth.A * earth.E2 * s * c / w ** 1.5
    dm = 3.0 * earth.A * (1.0 - earth.E2) * earth.E2 * s * c / w ** 2.5
    return m, n, dm, dn


def imu_track(motion, t) -> dict:
    """The IMU point of any base motion at times ``t``: ``MooredMotion.imu_track`` for a moored
    ship; for another :class:`rins_cal.motion.BaseMotion` the same lever-arm terms from its
    ``state`` (which must give ``dw_nb_b``): ``p + mat_nb l``, ``v + mat_nb (w x l)``,
    ``a + mat_nb (w' x l + w x (w x l))``."""
    if hasattr(motion, "imu_track"):
        return motion.imu_track(t)
    st = motion.state(t)
    if st.dw_nb_b is None:
        raise ValueError("the base motion gives no angular acceleration (BaseState.dw_nb_b)")
    lev = np.broadcast_to(np.asarray(motion.lever_b, dtype=float), st.w_nb_b.shape)
    wl = np.cross(st.w_nb_b, lev)
    acc = st.acc_n + np.einsum("nij,nj->ni", st.mat_nb, np.cross(st.dw_nb_b, lev) + np.cross(st.w_nb_b, wl))
    return {"mat_nb": st.mat_nb, "w_nb_b": st.w_nb_b, "dw_nb_b": st.dw_nb_b,
            "pos_n": st.pos_n + st.mat_nb @ np.asarray(motion.lever_b, dtype=float),
            "vel_n": st.vel_n + np.einsum("nij,nj->ni", st.mat_nb, wl), "acc_n": acc}


def kinematics(motion: MooredMotion, site, t, timeline: Timeline | None = None) -> dict:
    """Exact kinematics of the IMU at times ``t`` (n,): ``lat``, ``lon``, ``h``, ``v_n``,
    ``dv_n`` (local-level velocity and its derivative), ``w_in`` (n, 3), ``mat_ns``
    (n, 3, 3), ``w_is_s`` and ``f_s`` (n, 3). ``site`` is the mooring point; without a
    ``timeline`` the IMU is fixed to the base (mat_bs = I)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    tr = imu_track(motion, t)
    m0, n0 = (float(x) for x in earth.principal_radii(site.lat, site.alt))
    c0 = math.cos(site.lat)
    p, v, a = tr["pos_n"], tr["vel_n"], tr["acc_n"]
    lat = site.lat + p[:, 1] / m0
    lon = site.lon + p[:, 0] / (n0 * c0)
    h = site.alt + p[:, 2]
    lat_d, lat_dd = v[:, 1] / m0, a[:, 1] / m0
    lon_d, lon_dd = v[:, 0] / (n0 * c0), a[:, 0] / (n0 * c0)
    h_d, h_dd = v[:, 2], a[:, 2]
    m, n, dm, dn = _radii_and_derivatives(lat, h)
    sl, cl = np.sin(lat), np.cos(lat)
    vel = np.stack([lon_d * (n + h) * cl, lat_d * (m + h), h_d], -1)
    dvel = np.stack([lon_dd * (n + h) * cl + lon_d * (dn * lat_d + h_d) * cl - lon_d * (n + h) * sl * lat_d,
                     lat_dd * (m + h) + lat_d * (dm * lat_d + h_d), h_dd], -1)
    w_ie = earth.RATE * np.stack([np.zeros_like(lat), cl, sl], -1)
    w_en = np.stack([-lat_d, lon_d * cl, lon_d * sl], -1)
    g_n = earth.gravity_n(lat, h)
    f_n = dvel + np.cross(2.0 * w_ie + w_en, vel) - g_n
    mat_nb = tr["mat_nb"]
    if timeline is None:
        mat_bs = np.broadcast_to(np.eye(3), mat_nb.shape)
        w_bs_s = np.zeros_like(v)
    else:
        mat_bs = timeline.mat_bs(t)
        w_bs_s = timeline.w_bs_s(t)
    mat_ns = mat_nb @ mat_bs
    w_in = w_ie + w_en
    w_is_s = (np.einsum("nji,nj->ni", mat_ns, w_in) + np.einsum("nji,nj->ni", mat_bs, tr["w_nb_b"]) + w_bs_s)
    f_s = np.einsum("nji,nj->ni", mat_ns, f_n)
    return {"lat": lat, "lon": lon, "h": h, "v_n": vel, "dv_n": dvel, "w_in": w_in, "mat_ns": mat_ns,
            "w_is_s": w_is_s, "f_s": f_s, "g_n": g_n}


def reference_track(motion: MooredMotion, site, t) -> np.ndarray:
    """(n, 4): the IMU's latitude and longitude offsets from the mooring point (rad),
    its height (m) and vertical velocity (m/s) at times ``t``."""
    tr = motion.imu_track(np.atleast_1d(np.asarray(t, dtype=float)))
    m0, n0 = (float(x) for x in earth.principal_radii(site.lat, site.alt))
    p, v = tr["pos_n"], tr["vel_n"]
    return np.stack([p[:, 1] / m0, p[:, 0] / (n0 * math.cos(site.lat)), site.alt + p[:, 2], v[:, 2]], -1)


def ideal_increments(motion: MooredMotion, site, n: int, rate_hz: float, timeline: Timeline | None = None,
                     field_n=None, progress=None):
    """Error-free increments of samples 0..n-1 and what the sensor errors need.

    Returns ``(dtheta, dv, q_ns, u_mean, b_int)``: ``(n, 3)`` increments, the true
    attitude at the end of each sample ``(n, 4)``, the mean unit gravity direction in s
    over each sample ``(n, 3)`` (thermal lag) and ``Int mat_sn B_n`` ``(n, 3)`` (T s;
    zero without ``field_n``)."""
    dt = 1.0 / rate_hz
    x, wq = GL3
    dth = np.empty((n, 3))
    dvo = np.empty((n, 3))
    q = np.empty((n, 4))
    u = np.empty((n, 3))
    bint = np.zeros((n, 3))
    for c0 in range(0, n, _CHUNK):
        m = min(_CHUNK, n - c0)
        k = np.arange(c0, c0 + m, dtype=float)
        tn = ((k[:, None] + x[None, :]) * dt).ravel()
        kin = kinematics(motion, site, tn, timeline)
        wgt = wq * dt
        dth[c0:c0 + m] = np.einsum("kqi,q->ki", kin["w_is_s"].reshape(m, 3, 3), wgt)
        dvo[c0:c0 + m] = np.einsum("kqi,q->ki", kin["f_s"].reshape(m, 3, 3), wgt)
        gdir = kin["g_n"] / np.linalg.norm(kin["g_n"], axis=-1, keepdims=True)
        gs = np.einsum("nji,nj->ni", kin["mat_ns"], gdir).reshape(m, 3, 3)
        u[c0:c0 + m] = np.einsum("kqi,q->ki", gs, wq)
        if field_n is not None:
            bs = np.einsum("nji,j->ni", kin["mat_ns"], np.asarray(field_n, dtype=float)).reshape(m, 3, 3)
            bint[c0:c0 + m] = np.einsum("kqi,q->ki", bs, wgt)
        te = (k + 1.0) * dt
        end = kinematics(motion, site, te, timeline)
        q[c0:c0 + m] = mat_to_quat(end["mat_ns"])
        if progress is not None:
            progress(c0 + m, n)
    return dth, dvo, q, u, bint


_FIELDS: dict = {}


def _field(scenario: Scenario) -> np.ndarray:
    """The scenario's IGRF field, computed once per site and date."""
    key = (scenario.site.lat, scenario.site.lon, scenario.site.alt, str(scenario.date))
    if key not in _FIELDS:
        _FIELDS[key] = np.asarray(scenario.field_n(), dtype=float)
    return _FIELDS[key]


def simulate_moving(scenario: Scenario, motion: MooredMotion, errors: SensorErrors | None = None, *, run: int = 0,
                    duration: float | None = None, timeline: Timeline | None = None, progress=None,
                    threads: int | None = None):
    """The IMU of ``scenario`` on the moving base ``motion`` (an :class:`ImuData` with
    ``meta["motion"]``); the scenario's site is the mooring point, its vehicle heading the
    mean heading unless the motion gives one. Every error of
    :func:`rins_cal.simulate.simulate` applies (bias instability, random walk and
    quantisation included).

    One path: this is :func:`rins_cal.simulate.simulate` with ``base=motion`` (the compiled
    quadrature path of :mod:`rins_cal.kinematics`, truth in the local level at the IMU
    centre, transport rate included). This module's dense numpy kinematics
    (:func:`kinematics`, :func:`ideal_increments`) are its independent check."""
    from .simulate import _scheme_timeline, simulate

    if errors is None:
        errors = scenario.errors.draw(scenario.seed, run)
    if timeline is None:        # built once per scheme and duration (a Monte Carlo's runs share it)
        timeline = _scheme_timeline(scenario.scheme, scenario.duration if duration is None else float(duration),
                                    None)
    motion = motion.with_mean(scenario.mat_nb)
    d = simulate(scenario, errors, run=run, duration=duration, timeline=timeline, field_n=_field(scenario),
                 base=motion, progress=progress, threads=threads)
    d.meta["truth"]["mat_nb"] = motion.mean.tolist()
    d.meta["truth"]["generator"] = ("rins_cal.simulate general path (Gauss-Legendre 3 on exact kinematics, "
                                    "local level at the IMU centre)")
    return d
