"""Coarse alignment: levelling and gyrocompassing from mean specific force and angular rate.

The IMU turns on its gimbal with the known attitude ``mat_bs(t)``; the base (vehicle)
attitude ``mat_nb`` is the unknown. Each increment is rotated into the base frame with
the gimbal attitude at the middle of its interval, after removing the gimbal's own
rotation:

    f_b = (1/T) sum mat_bs(t_k) dv_k,      w_b = (1/T) sum mat_bs(t_k) (dtheta_k - dtheta_g,k)

On a static vehicle f_b = mat_bn (0, 0, g) and w_b = mat_bn (0, W cos L, W sin L), so
(up, east, north) of the base are f_b, w_b x f_b and up x east, normalised
(the analytic coarse alignment; Titterton and Weston ch. 10). The heading error of
this estimate is about -eps_E / (W cos L) (a 0.01 deg/h east drift gives 0.8 mrad at
36 N) plus the gyro noise over T; the tilt about the accelerometer bias over g.

**Under sway** (a moored ship) the mean angular rate is dominated by the rolling, not
the Earth rate, and the static method fails. :func:`coarse_align_inertial` is the
inertial-frame (apparent-gravity) method: the gyros give the IMU attitude relative to
its own start attitude frozen in inertial space, ``C_s0s(t)``; the velocity increments
summed in that frame, ``V_s0(t) = Int C_s0s f_s dt``, are the apparent gravity seen
from the inertial frame, and must equal ``C_s0n0 V_n0(t)`` with the known
``V_n0(t) = Int exp([w_ie t x]) (0, 0, g) dt`` (gravity turning with the Earth) plus the
change of the IMU's velocity, which the rolling keeps bounded. The attitude at the
start, ``C_n0s0``, follows from the coefficients of a least-squares fit of both sides to
``c + a t + b t^2`` (``a`` ~ g up, ``b`` ~ g W cos L / 2 east: the tilt of the Earth's
rotation) by TRIAD on (a, b). Its accuracy (:func:`inertial_accuracy`): the SPEC
gyrocompass terms of the sensor biases, plus the projection of the IMU's wave velocity
onto the fit, ``|P_b v| / (g W cos L / 2)`` in heading and ``|P_a v| / g`` in tilt
(``P`` the least-squares rows; for a sinusoid of amplitude A at w its worst phase gives
``A |P e^{i w t}|``), summed over the motion's components: a closed form in the motion
description and the window length.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rins_cal.jit import numba
from rins_cal.config import InputError
from rins_cal.earth import Site
from rins_cal.scheme import Timeline
from rins_cal.simulate import ImuData

from .attitude import hpr_from_mat
from .gimbal import gimbal_increments

__all__ = ["CoarseResult", "coarse_align", "coarse_align_inertial", "inertial_accuracy", "sway_detected"]


@dataclass
class CoarseResult:
    """Coarse base attitude ``mat_nb`` from the mean specific force ``f_b`` (m/s^2) and
    angular rate ``w_b`` (rad/s) in the base frame over ``duration`` s."""

    mat_nb: np.ndarray
    f_b: np.ndarray
    w_b: np.ndarray
    duration: float
    method: str = "static"
    mat_ns0: np.ndarray | None = None        # the IMU attitude at the start of the data
    diagnostics: dict = field(default_factory=dict)

    @property
    def hpr(self) -> np.ndarray:
        """(heading, pitch, roll) of the base, rad."""
        return hpr_from_mat(self.mat_nb)


def sway_detected(data: ImuData, timeline: Timeline, site: Site, duration: float = 60.0) -> bool:
    """True when the base moves: the dataset carries a non-static motion, or the base-frame
    angular rate over the window wanders by more than ten Earth rates."""
    mot = (data.meta or {}).get("motion")
    if mot:
        return any(np.any(np.asarray(c.get("amp", []))) for c in mot.get("channels", {}).values())
    n = min(data.n, int(round(duration * data.rate_hz)))
    if n < 2:
        return False
    dt = data.dt
    t_a = np.arange(n) * dt
    w = np.einsum("kij,kj->ki", timeline.mat_bs(t_a + 0.5 * dt), data.dtheta[:n] - gimbal_increments(
        timeline, t_a, t_a + dt)) / dt
    return bool(np.sqrt(((w - w.mean(0)) ** 2).sum(1).mean()) > 10.0 * np.linalg.norm(site.w_ie_n))


def coarse_align(data: ImuData, timeline: Timeline, site: Site, duration: float = 60.0,
                 source=None, method: str = "static") -> CoarseResult:
    """Coarse base attitude from the first ``duration`` seconds of ``data``: levelling and
    gyrocompassing (``method="static"``), the inertial-frame method under sway
    (``"inertial"``, :func:`coarse_align_inertial`), or ``"auto"`` (inertial when
    :func:`sway_detected`)."""
    if method not in ("static", "inertial", "auto"):
        raise InputError(f"unknown coarse alignment method {method!r}", source=source, key="coarse method",
                         fix="use static, inertial or auto")
    if method == "auto":
        method = "inertial" if sway_detected(data, timeline, site, duration) else "static"
    if method == "inertial":
        return coarse_align_inertial(data, timeline, site, duration, source)
    n = min(data.n, int(round(duration * data.rate_hz)))
    if n < 1:
        raise InputError(f"coarse alignment needs at least one sample (duration {duration} s)", source=source)
    dt = data.dt
    t_a = np.arange(n) * dt
    t_b = t_a + dt
    mat_bs = timeline.mat_bs(0.5 * (t_a + t_b))
    dth_g = gimbal_increments(timeline, t_a, t_b)
    f_b = np.einsum("kij,kj->i", mat_bs, data.dv[:n]) / (n * dt)
    w_b = np.einsum("kij,kj->i", mat_bs, data.dtheta[:n] - dth_g) / (n * dt)
    g = site.g
    if abs(np.linalg.norm(f_b) - g) > 0.01 * g:
        raise InputError(f"mean specific force {np.linalg.norm(f_b):.4f} m/s^2 differs from gravity "
                         f"{g:.4f} m/s^2 by more than 1%: the vehicle is not static", source=source,
                         fix="align on data of a static vehicle (or check the units of dv)")
    up = f_b / np.linalg.norm(f_b)
    east = np.cross(w_b, up)
    if np.linalg.norm(east) < 0.2 * np.linalg.norm(site.w_ie_n) * np.cos(site.lat) + 1e-30:
        raise InputError("the horizontal Earth rate is too small to gyrocompass (a pole, or the gyro data is "
                         "not the Earth rate)", source=source)
    east /= np.linalg.norm(east)
    north = np.cross(up, east)
    mat_nb = np.stack([east, north, up])
    return CoarseResult(mat_nb, f_b, w_b, n * dt, "static", mat_nb @ timeline.mat_bs(0.0))


# ------------------------------------------------------------------ inertial frame

@numba.njit(cache=True)
def _inertial_sums(dtheta, dv, n, out_v, out_q):
    """C_s0s by the increments (coning: dtheta_k + dtheta_(k-1) x dtheta_k / 12) and the
    velocity increments summed in s0 (rotation and sculling compensation) at each sample
    end; ``out_q`` (4,) the final q_s0s."""
    q0, q1, q2, q3 = 1.0, 0.0, 0.0, 0.0
    vx = vy = vz = 0.0
    px = py = pz = 0.0
    ux = uy = uz = 0.0
    for k in range(n):
        ax, ay, az = dtheta[k, 0], dtheta[k, 1], dtheta[k, 2]
        bx, by, bz = dv[k, 0], dv[k, 1], dv[k, 2]
        # velocity increment in the start-of-sample frame: dv + dth x dv / 2 + sculling
        sx = bx + 0.5 * (ay * bz - az * by) + ((py * bz - pz * by) + (uy * az - uz * ay)) / 12.0
        sy = by + 0.5 * (az * bx - ax * bz) + ((pz * bx - px * bz) + (uz * ax - ux * az)) / 12.0
        sz = bz + 0.5 * (ax * by - ay * bx) + ((px * by - py * bx) + (ux * ay - uy * ax)) / 12.0
        # rotate by q_s0s (start of the sample)
        tx = 2.0 * (q2 * sz - q3 * sy)
        ty = 2.0 * (q3 * sx - q1 * sz)
        tz = 2.0 * (q1 * sy - q2 * sx)
        vx += sx + q0 * tx + (q2 * tz - q3 * ty)
        vy += sy + q0 * ty + (q3 * tx - q1 * tz)
        vz += sz + q0 * tz + (q1 * ty - q2 * tx)
        out_v[k, 0] = vx
        out_v[k, 1] = vy
        out_v[k, 2] = vz
        # attitude
        rx = ax + (py * az - pz * ay) / 12.0
        ry = ay + (pz * ax - px * az) / 12.0
        rz = az + (px * ay - py * ax) / 12.0
        th = math.sqrt(rx * rx + ry * ry + rz * rz)
        if th < 1e-8:
            c = 1.0 - th * th / 8.0
            sn = 0.5 - th * th / 48.0
        else:
            c = math.cos(0.5 * th)
            sn = math.sin(0.5 * th) / th
        e0, e1, e2, e3 = c, sn * rx, sn * ry, sn * rz
        n0 = q0 * e0 - q1 * e1 - q2 * e2 - q3 * e3
        n1 = q0 * e1 + q1 * e0 + q2 * e3 - q3 * e2
        n2 = q0 * e2 - q1 * e3 + q2 * e0 + q3 * e1
        n3 = q0 * e3 + q1 * e2 - q2 * e1 + q3 * e0
        nn = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        q0, q1, q2, q3 = n0 * nn, n1 * nn, n2 * nn, n3 * nn
        px, py, pz = ax, ay, az
        ux, uy, uz = bx, by, bz
    out_q[0], out_q[1], out_q[2], out_q[3] = q0, q1, q2, q3


def _apparent_gravity_n0(site: Site, t: np.ndarray) -> np.ndarray:
    """V_n0(t) = Int_0^t exp([w_ie tau x]) (0, 0, g) dtau, exact (Rodrigues integrated)."""
    w = site.w_ie_n
    W = float(np.linalg.norm(w))
    u = w / W
    g = np.array([0.0, 0.0, site.g])
    par = u * (u @ g)
    perp = g - par
    cr = np.cross(u, g)
    # exp([w t x]) g = par + perp cos(W t) + (u x g) sin(W t)
    return (np.outer(t, par) + np.outer(np.sin(W * t) / W, perp) + np.outer((1.0 - np.cos(W * t)) / W, cr))


def _fit_rows(t: np.ndarray) -> np.ndarray:
    """Least-squares rows P (3, n) of the fit ``c + a t + b t^2`` (times scaled for conditioning)."""
    T = t[-1]
    x = np.stack([np.ones_like(t), t / T, (t / T) ** 2], 1)
    p = np.linalg.solve(x.T @ x, x.T)
    return p / np.array([1.0, T, T * T])[:, None]


def _triad(a1, b1, a2, b2) -> np.ndarray:
    """The rotation mapping frame-2 vectors into frame 1 that takes a2 exactly onto a1
    and b2 into the plane of (a1, b1)."""
    def frame(a, b):
        r1 = a / np.linalg.norm(a)
        r2 = np.cross(a, b)
        r2 /= np.linalg.norm(r2)
        return np.stack([r1, r2, np.cross(r1, r2)], 1)

    return frame(a1, b1) @ frame(a2, b2).T


def coarse_align_inertial(data: ImuData, timeline: Timeline, site: Site, duration: float = 300.0,
                          source=None) -> CoarseResult:
    """Inertial-frame coarse alignment (see the module docstring): the IMU attitude at the
    start of the data, ``mat_ns0``, and the base attitude there, from the first
    ``duration`` s. The gimbal's rotation is in the gyro data and needs no removal."""
    n = min(data.n, int(round(duration * data.rate_hz)))
    if n < 10:
        raise InputError(f"inertial coarse alignment needs at least 10 samples (duration {duration} s)",
                         source=source)
    dt = data.dt
    t = (np.arange(n) + 1.0) * dt
    v_s0 = np.empty((n, 3))
    q_end = np.empty(4)
    _inertial_sums(np.ascontiguousarray(data.dtheta[:n]), np.ascontiguousarray(data.dv[:n]), n, v_s0, q_end)
    v_n0 = _apparent_gravity_n0(site, t)
    p = _fit_rows(t)
    cs, as_, bs = p @ v_s0
    cn, an, bn = p @ v_n0
    if abs(np.linalg.norm(as_) - site.g) > 0.02 * site.g:
        raise InputError(f"the apparent gravity grows at {np.linalg.norm(as_):.4f} m/s^2, not g = {site.g:.4f} "
                         "m/s^2: the base is not moored (it travels) or dv is not in m/s", source=source,
                         fix="align on data of a static or moored vehicle")
    mat_n0s0 = _triad(an, bn, as_, bs)
    mat_sb0 = timeline.mat_bs(0.0).T
    mat_nb = mat_n0s0 @ mat_sb0
    w_b = np.zeros(3)
    resid = v_s0 - np.outer(np.ones(n), cs) - np.outer(t, as_) - np.outer(t * t, bs)
    diag = {"fit_a": as_.tolist(), "fit_b": bs.tolist(), "fit_b_model": bn.tolist(),
            "residual_rms_m_s": float(np.sqrt((resid ** 2).sum(1).mean()))}
    return CoarseResult(mat_nb, as_, w_b, n * dt, "inertial", mat_n0s0, diag)


def inertial_accuracy(site: Site, duration: float, rate_hz: float, motion=None, gyro_bias: float = 0.0,
                      accel_bias: float = 0.0) -> dict:
    """Analytic accuracy of :func:`coarse_align_inertial` over ``duration`` s (1-sigma for
    the sensor terms, a worst-phase bound for the motion): ``tilt`` and ``heading`` (rad)
    and their parts. Sensor part (SPEC gyrocompass): tilt ``accel_bias / g``, heading
    ``sqrt((gyro_bias / (W cos L))^2 + (tan L accel_bias / g)^2)``. Motion part
    (``motion`` a :class:`rins_cal.moored.MooredMotion`): each sinusoid of the IMU's
    horizontal velocity, amplitude A at w (surge and sway ``a w``; each angle component
    ``a w |lever|``), contributes ``A |P_a e^{iwt}| / g`` in tilt and
    ``A |P_b e^{iwt}| / (g W cos L / 2)`` in heading."""
    g = float(site.g)
    wcl = float(np.linalg.norm(site.w_ie_n)) * math.cos(site.lat)
    tilt_s = accel_bias / g
    head_s = math.hypot(gyro_bias / wcl, math.tan(site.lat) * accel_bias / g)
    tilt_m = head_m = 0.0
    if motion is not None:
        n = int(round(duration * rate_hz))
        t = (np.arange(n) + 1.0) / rate_hz
        p = _fit_rows(t)
        lev = float(np.linalg.norm(motion.lever_b))
        comps = []
        for name in ("surge", "sway"):
            w = motion.channels[name]
            comps += list(zip(np.abs(w.amp) * w.omega, w.omega))
        for name in ("roll", "pitch", "yaw"):
            w = motion.channels[name]
            comps += list(zip(np.abs(w.amp) * w.omega * lev, w.omega))
        for amp, om in comps:
            ea = math.hypot(p[1] @ np.sin(om * t), p[1] @ np.cos(om * t))
            eb = math.hypot(p[2] @ np.sin(om * t), p[2] @ np.cos(om * t))
            tilt_m += amp * ea / g
            head_m += amp * eb / (0.5 * g * wcl)
    return {"tilt": tilt_s + tilt_m, "heading": head_s + head_m, "tilt_sensor": tilt_s, "heading_sensor": head_s,
            "tilt_motion": tilt_m, "heading_motion": head_m}
