"""The linear phi-angle error model on a moving base (a moored, swaying ship).

The static engine (:mod:`rins_cal.linear.engine`) discretises a constant F exactly,
piece by piece; on a moving base F itself varies with the vehicle's motion, at wave
periods of seconds. Here the same error state and the same 45 constant parameters
(:data:`rins_cal.sensors.PARAM_BLOCKS`) are propagated through the time-varying model
of the true motion::

    phi'  = -w_in x phi + dw_in - mat_ns(t) eps_s(t)
    dv'   =  f_n(t) x phi - (2 w_ie + w_en) x dv - (2 dw_ie + dw_en) x v_n(t) + mat_ns(t) nab_s(t)
    dL'   =  dv_N / (R_M + h),     dlon' = dv_E / ((R_N + h) cos L) + v_E tan L / ((R_N + h) cos L) dL

(ENU, ``mat_ns_c = (I - [phi x]) mat_ns``, the state :data:`rins_cal.linear.STATE_NAMES`;
the vertical channel is held: ``dv_U = dh = 0``, the navigator's ``vertical="reference"``)
with the true latitude L(t), height h(t), velocity v_n(t) (the heave's v_U included),
specific force f_n(t) and body rate of the IMU from the exact kinematics
(:func:`rins_cal.moving_truth.kinematics`: the base motion, the lever arm and the gimbal),
``w_ie = W (0, cos L, sin L)``, ``w_en = (-v_N/R_M, v_E/R_N, v_E tan L/R_N)`` and their
error parts ``dw_ie = W (0, -sin L, cos L) dL``,
``dw_en = (-dv_N/R_M, dv_E/R_N, dv_E tan L/R_N + v_E dL/(R_N cos^2 L))``. The forcing is
the truth model of :mod:`rins_cal.sensors`: ``eps_s = b_g + (K_g + A_g) w_is_s + G_th tau
+ S_m mat_sn B_n``, ``nab_s = b_a + (K_a + A_a) f_s``, with the thermal state
``tau' = (u_g,s - tau) / T_th`` settled at the start (Simpson's rule on the gravity
direction's quadratic through each step's nodes).

The sensitivity to all 45 parameters (7 x 45 columns) is integrated at once by the
classical fourth-order Runge-Kutta rule with a fixed step (default 0.1 s: the 8 s
roll is sampled 80 times a period; with zero motion the result matches the exact
static engine to 1e-6 of the error, ``tests/test_moored_linear.py``), compiled (numba); the
kinematics are evaluated in chunks at the three nodes of each step (the step's ends
just inside it, so a gimbal turn that starts on a step boundary is seen from the right
side). White noise (ARW, VRW) is a covariance integrated the same way,
``P' = F P + P F^T + Q``; the sensor noises are isotropic, so ``Q`` does not depend on
the attitude. The mean square of the position error ``M`` uses the trapezoid rule on the
output times (the static engine's is exact).

With zero motion the model is the static engine's (``tests/test_moored_linear.py``
checks the two against each other), and with motion it is checked against the nonlinear
strapdown (:func:`rins_cal.navigate.navigate`) on the same errors.

    >>> eng = MovingLinearEngine(scenario, load_motion("moored-5deg-8s"), duration=3600.0)
    >>> hist = eng.run(errors)            # north, east, phi, vel at eng.t    # doctest: +SKIP
"""
from __future__ import annotations

import math

import numpy as np

from ..jit import numba
from .. import earth
from ..sensors import N_PARAMS, OFFDIAG, PARAM_BLOCKS, SensorErrors, to_vector
from .engine import ErrorHistory, NoiseCovariance, Sensitivity
from .model import N_STATE

__all__ = ["MovingLinearEngine"]

_EPS = 1e-9          # s: a step's end nodes sit this far inside it
_CHUNK_STEPS = 8192  # steps whose kinematics are held at once


def _node_arrays(motion, site, t, timeline, field_n):
    """Per node: the F inputs (lat, 1/(R_M+h), 1/(R_N+h), v_n, f_n) and the forcing inputs
    (mat_ns, w_is_s, f_s, B_s, u_g,s)."""
    from ..moving_truth import kinematics

    kin = kinematics(motion, site, t, timeline)
    lat, h = kin["lat"], kin["h"]
    rm, rn = earth.principal_radii(lat, h)          # M + h, N + h
    c = kin["mat_ns"]
    f_n = np.einsum("nij,nj->ni", c, kin["f_s"])
    b_s = np.einsum("nji,j->ni", c, field_n)
    gd = kin["g_n"] / np.linalg.norm(kin["g_n"], axis=-1, keepdims=True)
    u_s = np.einsum("nji,nj->ni", c, gd)
    cont = np.ascontiguousarray
    return (cont(lat), cont(1.0 / rm), cont(1.0 / rn), cont(kin["v_n"]), cont(f_n), cont(c),
            cont(kin["w_is_s"]), cont(kin["f_s"]), cont(b_s), cont(u_s))


@numba.njit(cache=True, inline="always")
def _f_matrix(lat, irm, irn, v, f, out):
    """F (7, 7) of the moving-base model at one node (physical units)."""
    for a in range(7):
        for b in range(7):
            out[a, b] = 0.0
    w = 7.292115e-5
    sl, cl = math.sin(lat), math.cos(lat)
    tl = sl / cl
    ve, vn, vu = v[0], v[1], v[2]
    wie_n, wie_u = w * cl, w * sl
    wen_e, wen_n, wen_u = -vn * irm, ve * irn, ve * tl * irn
    wx, wy, wz = wen_e, wie_n + wen_n, wie_u + wen_u
    # -[w_in x] phi
    out[0, 1] = wz
    out[0, 2] = -wy
    out[1, 0] = -wz
    out[1, 2] = wx
    out[2, 0] = wy
    out[2, 1] = -wx
    # dw_in = dw_ie + dw_en: columns dv_E (3), dv_N (4), dL (5)
    sec2 = 1.0 / (cl * cl)
    out[0, 4] = -irm
    out[1, 3] = irn
    out[2, 3] = tl * irn
    out[1, 5] = -w * sl
    out[2, 5] = w * cl + ve * sec2 * irn
    # f_n x phi (E, N rows): (f x phi)_E = f_N phi_U - f_U phi_N, (f x phi)_N = f_U phi_E - f_E phi_U
    out[3, 1] = -f[2]
    out[3, 2] = f[1]
    out[4, 0] = f[2]
    out[4, 2] = -f[0]
    # -(2 w_ie + w_en) x dv with dv_U = 0: E row -(Oy*0 - Oz dvN) = Oz dvN, N row -(Oz dvE - Ox*0)
    oz = 2.0 * wie_u + wen_u
    out[3, 4] = oz
    out[4, 3] = -oz
    # v x a, a = 2 dw_ie + dw_en = A x: a_E = -dvN irm, a_N = -2 W sL dL + dvE irn,
    # a_U = 2 W cL dL + dvE tL irn + vE sec2 irn dL
    # (v x a)_E = vN a_U - vU a_N,  (v x a)_N = vU a_E - vE a_U
    # a by state column: (col, aE, aN, aU)
    for col in range(7):
        a_e = 0.0
        a_n = 0.0
        a_u = 0.0
        if col == 3:
            a_n = irn
            a_u = tl * irn
        elif col == 4:
            a_e = -irm
        elif col == 5:
            a_n = -2.0 * w * sl
            a_u = 2.0 * w * cl + ve * sec2 * irn
        else:
            continue
        out[3, col] += vn * a_u - vu * a_n
        out[4, col] += vu * a_e - ve * a_u
    # position
    out[5, 4] = irm
    out[6, 3] = irn / cl
    out[6, 5] = ve * tl * irn / cl


@numba.njit(cache=True, inline="always")
def _forcing(c, w, fs, tau, bs, off_i, off_j, out):
    """Forcing (7, 45) per unit parameter at one node (sensors.PARAM_BLOCKS order)."""
    for a in range(7):
        for p in range(45):
            out[a, p] = 0.0
    for j in range(3):
        for a in range(3):
            out[a, j] = -c[a, j]                          # gyro bias
            out[a, 3 + j] = -c[a, j] * w[j]               # gyro scale
        for a in range(2):
            out[3 + a, 12 + j] = c[a, j]                  # accel bias
            out[3 + a, 15 + j] = c[a, j] * fs[j]          # accel scale
    for k in range(6):
        i = off_i[k]
        j = off_j[k]
        for a in range(3):
            out[a, 6 + k] = -c[a, i] * w[j]               # gyro misalignment (i, j)
        for a in range(2):
            out[3 + a, 18 + k] = c[a, i] * fs[j]          # accel misalignment
    for i in range(3):
        for j in range(3):
            for a in range(3):
                out[a, 24 + 3 * i + j] = -c[a, i] * tau[j]    # thermal G_th[i, j]
                out[a, 33 + 3 * i + j] = -c[a, i] * bs[j]     # magnetic S_m[i, j]


@numba.njit(cache=True)
def _thermal_nodes(u, tau, h, T, out):
    """The thermal state at the nodes of each step (start, middle, end: ``u`` (3 m, 3) the
    unit gravity direction there), ``tau`` (3,) at the first start, updated in place:
    ``tau(s) = e^{-s/T} tau(0) + (1/T) Int_0^s e^{-(s-r)/T} u(r) dr`` with u quadratic
    through the step's three nodes, by Simpson's rule (exact for the quadratic times the
    slowly varying kernel to O(h^5 / T^2))."""
    a_half = math.exp(-0.5 * h / T)
    a_q = math.exp(-0.25 * h / T)
    for s in range(u.shape[0] // 3):
        i0 = 3 * s
        for c in range(3):
            u0 = u[i0, c]
            um = u[i0 + 1, c]
            u1 = u[i0 + 2, c]
            uq = (3.0 * u0 + 6.0 * um - u1) / 8.0          # the quadratic at h/4
            t0 = tau[c]
            out[i0, c] = t0
            i_half = (0.5 * h / 6.0) * (a_half * u0 + 4.0 * a_q * uq + um) / T
            i_full = (h / 6.0) * (a_half * a_half * u0 + 4.0 * a_half * um + u1) / T
            out[i0 + 1, c] = a_half * t0 + i_half
            tau[c] = a_half * a_half * t0 + i_full
            out[i0 + 2, c] = tau[c]


@numba.njit(cache=True)
def _rk4_step(y, h, fm, forcing, cov, k1, k2, k3, k4, yt):
    """One classical Runge-Kutta step of length ``h`` in place on ``y`` (7, n): stage k at
    node 0 (start), 1 (middle: stages 2 and 3) or 2 (end) of ``fm`` (3, 7, 7) and
    ``forcing`` (3, 7, n). The right-hand side is ``F y + G`` (``cov`` False, the
    sensitivity: ``G`` the forcing) or ``F y + y F^T + Q`` (``cov`` True, the covariance,
    ``n`` = 7: ``Q`` the forcing). ``k1 .. k4`` and ``yt`` (7, n) are work arrays."""
    n = y.shape[1]
    for stage in range(4):
        m = 0 if stage == 0 else (1 if stage < 3 else 2)
        if stage == 0:
            for a in range(7):
                for b in range(n):
                    yt[a, b] = y[a, b]
        else:
            prev = k1 if stage == 1 else (k2 if stage == 2 else k3)
            fac = 0.5 * h if stage < 3 else h
            for a in range(7):
                for b in range(n):
                    yt[a, b] = y[a, b] + fac * prev[a, b]
        dst = k1 if stage == 0 else (k2 if stage == 1 else (k3 if stage == 2 else k4))
        if cov:
            for a in range(7):
                for b in range(n):
                    acc = 0.0
                    for e in range(7):
                        acc += fm[m, a, e] * yt[e, b] + yt[a, e] * fm[m, b, e]
                    dst[a, b] = acc + forcing[m, a, b]
        else:
            for a in range(7):
                for b in range(n):
                    acc = forcing[m, a, b]
                    for e in range(7):
                        acc += fm[m, a, e] * yt[e, b]
                    dst[a, b] = acc
    for a in range(7):
        for b in range(n):
            y[a, b] += h / 6.0 * (k1[a, b] + 2.0 * k2[a, b] + 2.0 * k3[a, b] + k4[a, b])


@numba.njit(cache=True)
def _rk4_chunk(x, p, h, n_steps, lat, irm, irn, v, f, c, w, fs, bs, tau, off_i, off_j, qdiag, noise,
               every, k0, out_x, out_p, row0):
    """RK4 steps 0 .. n_steps-1 of a chunk on the sensitivity ``x`` (7, 45) and (``noise``)
    the covariance ``p`` (7, 7), in place (:func:`_rk4_step`); node 3 k + (0, 1, 2) is step
    k's start, middle and end. Writes every ``every``-th global step (``k0`` steps done
    before) into the outputs from row ``row0``; returns the next row."""
    fm = np.empty((3, 7, 7))
    gm = np.empty((3, 7, 45))
    kx = np.empty((5, 7, 45))
    kp = np.empty((5, 7, 7))
    qm = np.zeros((3, 7, 7))          # Q at the three nodes: constant, diagonal
    for m in range(3):
        for a in range(7):
            qm[m, a, a] = qdiag[a]
    row = row0
    for s in range(n_steps):
        for m in range(3):
            nd = 3 * s + m
            _f_matrix(lat[nd], irm[nd], irn[nd], v[nd], f[nd], fm[m])
            _forcing(c[nd], w[nd], fs[nd], tau[nd], bs[nd], off_i, off_j, gm[m])
        _rk4_step(x, h, fm, gm, False, kx[0], kx[1], kx[2], kx[3], kx[4])          # x' = F x + G
        if noise:
            _rk4_step(p, h, fm, qm, True, kp[0], kp[1], kp[2], kp[3], kp[4])       # P' = F P + P F^T + Q
        if (k0 + s + 1) % every == 0:
            for a in range(7):
                for b in range(45):
                    out_x[row, a, b] = x[a, b]
                if noise:
                    for b in range(7):
                        out_p[row, a, b] = p[a, b]
            row += 1
    return row


class MovingLinearEngine:
    """Linear error engine of a moving base (see the module docstring).

    ``scenario`` gives the site (the mooring point), the scheme (the gimbal's timeline,
    unless ``timeline``), the mean heading (unless the motion has one) and the field;
    ``motion`` a :class:`rins_cal.moored.MooredMotion`. Outputs every ``output_step`` s
    (a whole number of ``step``); ``step`` is the Runge-Kutta step (s).
    """

    def __init__(self, scenario, motion, *, duration: float | None = None, timeline=None,
                 output_step: float = 1.0, step: float = 0.1, field_n=None, progress=None):
        self.scenario = scenario
        self.motion = motion.with_mean(scenario.mat_nb)
        self.duration = float(scenario.duration if duration is None else duration)
        self.timeline = scenario.scheme.timeline(self.duration) if timeline is None else timeline
        every = output_step / step
        if not (step > 0 and output_step > 0) or abs(every - round(every)) > 1e-9:
            raise ValueError(f"output_step {output_step} s must be a whole number of steps of {step} s")
        self.step = float(step)
        self.every = int(round(every))
        n = self.duration / step
        if abs(n - round(n)) > 1e-6:
            raise ValueError(f"duration {self.duration} s must be a whole number of steps of {step} s")
        self.n_steps = int(round(n))
        self.t = np.arange(self.n_steps // self.every + 1) * (self.every * step)
        self.field_n = np.asarray(scenario.field_n() if field_n is None else field_n, dtype=float)
        self.site = scenario.site
        self.progress = progress
        rm, rn = earth.principal_radii(self.site.lat, self.site.alt)
        self.scale_n, self.scale_e = float(rm), float(rn) * math.cos(self.site.lat)
        self._sens: dict = {}
        self._noise: dict = {}

    # ---------------------------------------------------------------- integration
    def _integrate(self, thermal_tau: float, gyro_arw: float = 0.0, accel_vrw: float = 0.0, noise: bool = False):
        h = self.step
        off_i = np.array([i for i, _ in OFFDIAG], dtype=np.int64)
        off_j = np.array([j for _, j in OFFDIAG], dtype=np.int64)
        x = np.zeros((N_STATE, N_PARAMS))
        x[0:3, PARAM_BLOCKS["init_att"]] = np.eye(3)
        p = np.zeros((N_STATE, N_STATE))
        qdiag = np.array([gyro_arw ** 2] * 3 + [accel_vrw ** 2] * 2 + [0.0, 0.0])
        n_out = len(self.t)
        out_x = np.empty((n_out, N_STATE, N_PARAMS))
        out_p = np.zeros((n_out, N_STATE, N_STATE)) if noise else np.zeros((1, N_STATE, N_STATE))
        out_x[0] = x
        row = 1
        tau = None
        for k0 in range(0, self.n_steps, _CHUNK_STEPS):
            m = min(_CHUNK_STEPS, self.n_steps - k0)
            ts = (k0 + np.arange(m)) * h
            tn = np.stack([ts + _EPS, ts + 0.5 * h, ts + h - _EPS], -1).ravel()
            lat, irm, irn, v, f, c, w, fs, bs, u = _node_arrays(self.motion, self.site, tn, self.timeline,
                                                                self.field_n)
            if tau is None:
                tau = u[0].copy()                      # settled in the start attitude
            tau_n = np.empty_like(u)
            if thermal_tau > 0:
                _thermal_nodes(u, tau, h, thermal_tau, tau_n)
            else:
                tau_n[:] = u
            row = _rk4_chunk(x, p, h, m, lat, irm, irn, v, f, c, w, fs, bs, tau_n, off_i, off_j, qdiag,
                             noise, self.every, k0, out_x, out_p, row)
            if self.progress is not None:
                self.progress(k0 + m, self.n_steps)
        return out_x, (out_p if noise else None)

    def _trapezoid(self) -> np.ndarray:
        """Weights of the trapezoid rule on the output times."""
        w = np.full(len(self.t), self.t[1] - self.t[0])
        w[0] = w[-1] = 0.5 * w[0]
        return w

    def _north_east(self, state):
        return np.stack([self.scale_n * state[:, 5], self.scale_e * state[:, 6]], axis=1)

    def sensitivity(self, thermal_tau: float | None = None) -> Sensitivity:
        """H (m, 2, 45) north and east per unit parameter at :attr:`t`, the state
        sensitivity (m, 7, 45) and M = (1/T) Int H^T H dt (trapezoid on :attr:`t`)."""
        tau = float(self.scenario.errors.thermal_tau if thermal_tau is None else thermal_tau)
        if tau not in self._sens:
            state, _ = self._integrate(tau)
            hh = self._north_east(state)
            mm = np.einsum("k,kap,kaq->pq", self._trapezoid(), hh, hh) / self.duration
            self._sens[tau] = Sensitivity(self.t.copy(), hh, mm, state, tau)
        return self._sens[tau]

    def run(self, errors: SensorErrors) -> ErrorHistory:
        """The errors of the constant parameters of ``errors`` (white noise left out:
        its covariance is :meth:`noise`)."""
        s = self.sensitivity(errors.thermal_tau)
        th = to_vector(errors)
        state = s.state @ th
        ms = s.mean_square(th)
        return ErrorHistory(self.t.copy(), s.H[:, 0] @ th, s.H[:, 1] @ th, state[:, 0:3], state[:, 3:5], ms, ms)

    def noise(self, gyro_arw: float, accel_vrw: float) -> NoiseCovariance:
        """Covariance of the errors driven by white gyro and accelerometer noise."""
        key = (float(gyro_arw), float(accel_vrw))
        if key not in self._noise:
            _, p = self._integrate(0.0, gyro_arw, accel_vrw, noise=True)
            vn = self.scale_n ** 2 * p[:, 5, 5]
            ve = self.scale_e ** 2 * p[:, 6, 6]
            ms = float(self._trapezoid() @ (vn + ve)) / self.duration
            self._noise[key] = NoiseCovariance(self.t.copy(), vn, ve, ms, p)
        return self._noise[key]
